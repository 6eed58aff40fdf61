// Stable LSD radix sort of (key, value) u32 pairs, 4 bits per pass (src/bvh/sort.rs).
// Each pass runs three entry points:
//   histogram_main: per workgroup of 256 keys, how many keys have each digit;
//   scan_main:      one workgroup turns the digit-major table [digit][workgroup] into
//                   exclusive offsets (where each workgroup's keys of each digit start);
//   scatter_main:   each key goes to its offset plus its rank among the equal digits of
//                   its workgroup, so the pass is stable.
// The local rank uses 16 digit counters packed two per u32 (16 bits hold counts up to 256)
// and a Hillis-Steele scan over the workgroup.

#include "shared/dispatch.wgsl"

// Keep in sync with src/bvh/sort.rs `SortParams`.
struct SortParams {
    count: u32,
    shift: u32,
    num_groups: u32,
    pad: u32,
}

@group(0) @binding(0) var<uniform> params: SortParams;
@group(0) @binding(1) var<storage, read> keys_in: array<u32>;
@group(0) @binding(2) var<storage, read> values_in: array<u32>;
@group(0) @binding(3) var<storage, read_write> keys_out: array<u32>;
@group(0) @binding(4) var<storage, read_write> values_out: array<u32>;
@group(0) @binding(5) var<storage, read_write> table: array<u32>;

const WG: u32 = 256u;
const RADIX: u32 = 16u;

var<workgroup> counts: array<atomic<u32>, 16>;
var<workgroup> packed: array<u32, 2048>; // 256 threads x 8 words
var<workgroup> sums: array<u32, 256>;

@compute @workgroup_size(256)
fn histogram_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let g = linear_workgroup(wid, nwg);
    if lid < RADIX {
        atomicStore(&counts[lid], 0u);
    }
    workgroupBarrier();
    let i = g * WG + lid;
    if i < params.count {
        atomicAdd(&counts[(keys_in[i] >> params.shift) & 15u], 1u);
    }
    workgroupBarrier();
    if lid < RADIX && g < params.num_groups {
        table[lid * params.num_groups + g] = atomicLoad(&counts[lid]);
    }
}

// Exclusive scan of the whole table by one workgroup: each thread owns a contiguous chunk.
@compute @workgroup_size(256)
fn scan_main(@builtin(local_invocation_index) lid: u32) {
    let total = RADIX * params.num_groups;
    let chunk = (total + WG - 1u) / WG;
    let start = min(lid * chunk, total);
    let end = min(start + chunk, total);
    var s = 0u;
    for (var k = start; k < end; k = k + 1u) {
        s = s + table[k];
    }
    sums[lid] = s;
    workgroupBarrier();
    for (var off = 1u; off < WG; off = off << 1u) {
        var v = sums[lid];
        if lid >= off {
            v = v + sums[lid - off];
        }
        workgroupBarrier();
        sums[lid] = v;
        workgroupBarrier();
    }
    var run = sums[lid] - s; // exclusive prefix of this chunk
    for (var k = start; k < end; k = k + 1u) {
        let c = table[k];
        table[k] = run;
        run = run + c;
    }
}

@compute @workgroup_size(256)
fn scatter_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let g = linear_workgroup(wid, nwg);
    let i = g * WG + lid;
    let valid = i < params.count;
    var key = 0u;
    var digit = RADIX; // no digit: padding thread
    if valid {
        key = keys_in[i];
        digit = (key >> params.shift) & 15u;
    }
    for (var w = 0u; w < 8u; w = w + 1u) {
        var one = 0u;
        if valid && (digit >> 1u) == w {
            one = 1u << ((digit & 1u) * 16u);
        }
        packed[lid * 8u + w] = one;
    }
    workgroupBarrier();
    for (var off = 1u; off < WG; off = off << 1u) {
        var v: array<u32, 8>;
        for (var w = 0u; w < 8u; w = w + 1u) {
            v[w] = packed[lid * 8u + w];
            if lid >= off {
                v[w] = v[w] + packed[(lid - off) * 8u + w];
            }
        }
        workgroupBarrier();
        for (var w = 0u; w < 8u; w = w + 1u) {
            packed[lid * 8u + w] = v[w];
        }
        workgroupBarrier();
    }
    if valid && g < params.num_groups {
        let inclusive = (packed[lid * 8u + (digit >> 1u)] >> ((digit & 1u) * 16u)) & 0xffffu;
        let dst = table[digit * params.num_groups + g] + inclusive - 1u;
        keys_out[dst] = key;
        values_out[dst] = values_in[i];
    }
}
