#!/usr/bin/env node
// Validate glTF files with the Khronos glTF validator (npm package gltf-validator).
//
//   node tools/gltf-validator/validate.js [--strict] FILE...
//
// Prints each file's issue counts and every error and warning; exits 1 when a file has an
// error (or, with --strict, a warning), 2 when a file cannot be read or validated.
'use strict';

const fs = require('fs');
const path = require('path');
const validator = require('gltf-validator');

const SEVERITY = ['error', 'warning', 'info', 'hint'];

async function check(file, strict) {
  const bytes = new Uint8Array(fs.readFileSync(file));
  const dir = path.dirname(file);
  const report = await validator.validateBytes(bytes, {
    uri: path.basename(file),
    maxIssues: 0,
    externalResourceFunction: (uri) =>
      new Promise((resolve, reject) => {
        fs.readFile(path.resolve(dir, decodeURIComponent(uri)), (err, data) =>
          err ? reject(err.toString()) : resolve(new Uint8Array(data)));
      }),
  });
  const i = report.issues;
  console.log(`${file}: ${i.numErrors} errors, ${i.numWarnings} warnings, ` +
    `${i.numInfos} infos, ${i.numHints} hints`);
  for (const m of i.messages) {
    if (m.severity <= 1 || process.env.GLTF_VALIDATOR_VERBOSE) {
      console.log(`  ${SEVERITY[m.severity]} ${m.code} at ${m.pointer || '/'}: ${m.message}`);
    }
  }
  return i.numErrors > 0 || (strict && i.numWarnings > 0);
}

async function main() {
  const args = process.argv.slice(2);
  const strict = args.includes('--strict');
  const files = args.filter((a) => a !== '--strict');
  if (files.length === 0) {
    console.error('usage: node validate.js [--strict] FILE...');
    process.exit(2);
  }
  let failed = false;
  for (const f of files) {
    try {
      failed = (await check(f, strict)) || failed;
    } catch (e) {
      console.error(`${f}: cannot validate: ${e}`);
      process.exit(2);
    }
  }
  process.exit(failed ? 1 : 0);
}

main();
