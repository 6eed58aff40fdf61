// Stable LSD radix sort of (key, value) u32 pairs, 4 bits per pass (src/bvh/sort.rs), in
// the shape of AMD FidelityFX Parallel Sort: a workgroup owns a block of 256 threads x 16
// keys, so the costly workgroup-wide steps (barriers, scans) are paid once per 4,096 keys.
// Each pass runs three entry points:
//   histogram_main: per block, how many keys have each digit;
//   scan_main:      one workgroup turns the digit-major table [digit][block] into exclusive
//                   offsets (where each block's keys of each digit start);
//   scatter_main:   each thread counts the digits of its 16 consecutive keys, a workgroup
//                   scan of those counts gives every thread its offset per digit, and the
//                   thread writes its keys in order, so equal digits keep their order.
// The per-thread digit counts travel packed two per u32 (16 bits hold up to 4,096).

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
const KPT: u32 = 16u; // keys per thread; keep BLOCK in sync with src/bvh/sort.rs
const BLOCK: u32 = 4096u;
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
    var mine: array<u32, 16>;
    for (var k = 0u; k < KPT; k = k + 1u) {
        // Strided, so neighbouring threads read neighbouring keys (order is irrelevant here).
        let i = g * BLOCK + k * WG + lid;
        if i < params.count {
            let d = (keys_in[i] >> params.shift) & 15u;
            mine[d] = mine[d] + 1u;
        }
    }
    for (var d = 0u; d < RADIX; d = d + 1u) {
        if mine[d] != 0u {
            atomicAdd(&counts[d], mine[d]);
        }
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
    let first = g * BLOCK + lid * KPT; // this thread's consecutive keys
    var mine: array<u32, 8>;
    for (var k = 0u; k < KPT; k = k + 1u) {
        let i = first + k;
        if i < params.count {
            let d = (keys_in[i] >> params.shift) & 15u;
            mine[d >> 1u] = mine[d >> 1u] + (1u << ((d & 1u) * 16u));
        }
    }
    for (var w = 0u; w < 8u; w = w + 1u) {
        packed[lid * 8u + w] = mine[w];
    }
    workgroupBarrier();
    // Inclusive Hillis-Steele scan of the packed counts over the workgroup's threads.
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
    if g >= params.num_groups {
        return;
    }
    // Where this thread's keys of each digit go: the block's offset, plus the keys of that
    // digit in earlier threads (inclusive scan minus this thread's own count).
    var next: array<u32, 16>;
    for (var d = 0u; d < RADIX; d = d + 1u) {
        let sh = (d & 1u) * 16u;
        let before = ((packed[lid * 8u + (d >> 1u)] >> sh) & 0xffffu) - ((mine[d >> 1u] >> sh) & 0xffffu);
        next[d] = table[d * params.num_groups + g] + before;
    }
    for (var k = 0u; k < KPT; k = k + 1u) {
        let i = first + k;
        if i < params.count {
            let key = keys_in[i];
            let d = (key >> params.shift) & 15u;
            let dst = next[d];
            next[d] = dst + 1u;
            keys_out[dst] = key;
            values_out[dst] = values_in[i];
        }
    }
}
