// Inclusive prefix sum of f32 values in place (src/solve/centroids.rs: the cumulative
// surface area that centroid sampling inverts), in three passes over blocks of 4,096:
//   blocks_main: scan within each block (16 consecutive values per thread); block totals out;
//   sums_main:   one workgroup scans the block totals (exclusive);
//   add_main:    each value gets its block's offset.
// Summation order differs from a serial loop; tests compare with a tolerance.

#include "shared/dispatch.wgsl"

// Keep in sync with src/solve/centroids.rs `ScanParams`.
struct ScanParams {
    count: u32,
    num_blocks: u32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> params: ScanParams;
@group(0) @binding(1) var<storage, read_write> values: array<f32>;
@group(0) @binding(2) var<storage, read_write> block_sums: array<f32>;

const WG: u32 = 256u;
const KPT: u32 = 16u;
const BLOCK: u32 = 4096u;

var<workgroup> wg_sums: array<f32, 256>;

fn workgroup_scan(lid: u32) {
    for (var off = 1u; off < WG; off = off << 1u) {
        var v = wg_sums[lid];
        if lid >= off {
            v = v + wg_sums[lid - off];
        }
        workgroupBarrier();
        wg_sums[lid] = v;
        workgroupBarrier();
    }
}

@compute @workgroup_size(256)
fn blocks_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let g = linear_workgroup(wid, nwg);
    let first = g * BLOCK + lid * KPT;
    var mine = 0.0;
    for (var k = 0u; k < KPT; k = k + 1u) {
        if first + k < params.count {
            mine = mine + values[first + k];
        }
    }
    wg_sums[lid] = mine;
    workgroupBarrier();
    workgroup_scan(lid);
    if g >= params.num_blocks {
        return;
    }
    var run = wg_sums[lid] - mine;
    for (var k = 0u; k < KPT; k = k + 1u) {
        if first + k < params.count {
            run = run + values[first + k];
            values[first + k] = run;
        }
    }
    if lid == WG - 1u {
        block_sums[g] = wg_sums[lid];
    }
}

@compute @workgroup_size(256)
fn sums_main(@builtin(local_invocation_index) lid: u32) {
    let n = params.num_blocks;
    let chunk = (n + WG - 1u) / WG;
    let start = min(lid * chunk, n);
    let end = min(start + chunk, n);
    var s = 0.0;
    for (var k = start; k < end; k = k + 1u) {
        s = s + block_sums[k];
    }
    wg_sums[lid] = s;
    workgroupBarrier();
    workgroup_scan(lid);
    var run = wg_sums[lid] - s;
    for (var k = start; k < end; k = k + 1u) {
        let c = block_sums[k];
        block_sums[k] = run;
        run = run + c;
    }
}

@compute @workgroup_size(256)
fn add_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = linear_workgroup(wid, nwg) * WG + lid;
    if i >= params.count {
        return;
    }
    values[i] = values[i] + block_sums[i / BLOCK];
}
