// Pack a chunk of the gather estimator's rows (src/solve/transfer.rs `GatherTransfer::build`):
// wgsl/basis_eval.wgsl leaves `capacity` entry slots per ray, of which a hit uses its count
// (about 8 of 50 for phi_L with m = 10), so the padded lists are mostly empty. Each row's
// entries, ray after ray in ray order, move to one contiguous span of `packed`, and
// `spans[r]` = (start, length) says where; wgsl/jacobi_sparse.wgsl reads the spans.
//
// `--gather-lists sampled` keeps one entry per ray instead of the whole list: element K
// drawn with probability phi_K / w, w the sum of the list's phi, stored with weight w
// (1 for the partitions of unity). Its expectation given the hit is sum_k phi_k lambda_k,
// the full list's, so R stays unbiased; the pick's own variance is small beside the
// direction's wherever lambda varies little across one support, and R is about 9x
// smaller (9.3x on the Cornell box, 9.8x on the 1M-triangle room, BENCHMARKS.md). The
// pick draws number 2 of the ray's stream (wgsl/gather.wgsl draws 0 and 1).
//
// Rows take their spans in workgroups of 64: a workgroup's rows are contiguous, and the
// workgroup takes its place with one atomic add, so the workgroups' order in `packed` is
// whatever order they ran in. A row's entries and their order do not depend on it, so
// every sum over a row (the iteration) is the same bit for bit from run to run.

#include "shared/dispatch.wgsl"
#include "shared/rng.wgsl"

// Keep in sync with src/solve/transfer.rs `CompactParams`.
struct CompactParams {
    rows: u32,
    rays_per_receiver: u32,
    capacity: u32,
    // 1: one sampled entry per ray (`--gather-lists sampled`), 0: every entry.
    sampled: u32,
    // Global ray slot of this chunk's first slot, and the rays' (salted) seed.
    first_slot: u32,
    seed: u32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> params: CompactParams;
// Elements at each ray's hit, slot q = row * M + ray (more than capacity: the list was cut).
@group(0) @binding(1) var<storage, read> counts: array<u32>;
// `capacity` (element, phi) slots per ray.
@group(0) @binding(2) var<storage, read> padded: array<vec2<u32>>;
@group(0) @binding(3) var<storage, read_write> packed: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read_write> spans: array<vec2<u32>>;
// Entries placed so far in this chunk (starts at 0).
@group(0) @binding(5) var<storage, read_write> placed: array<atomic<u32>, 1>;

var<workgroup> offsets: array<u32, 64>;
var<workgroup> base: u32;

@compute @workgroup_size(64)
fn compact_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let r = linear_workgroup(wid, nwg) * 64u + lid;
    let m = params.rays_per_receiver;
    var len = 0u;
    if r < params.rows {
        for (var ray = 0u; ray < m; ray = ray + 1u) {
            len = len + kept(counts[r * m + ray]);
        }
    }
    offsets[lid] = len;
    workgroupBarrier();
    if lid == 0u {
        // Exclusive prefix sum over the workgroup's 64 rows, then its place in `packed`.
        var sum = 0u;
        for (var k = 0u; k < 64u; k = k + 1u) {
            let l = offsets[k];
            offsets[k] = sum;
            sum = sum + l;
        }
        base = atomicAdd(&placed[0], sum);
    }
    workgroupBarrier();
    if r >= params.rows {
        return;
    }
    let start = base + offsets[lid];
    spans[r] = vec2<u32>(start, len);
    var at = start;
    for (var ray = 0u; ray < m; ray = ray + 1u) {
        let q = r * m + ray;
        let c = min(counts[q], params.capacity);
        let list = q * params.capacity;
        if params.sampled == 0u {
            for (var e = 0u; e < c; e = e + 1u) {
                packed[at] = padded[list + e];
                at = at + 1u;
            }
        } else if c > 0u {
            var w = 0.0;
            for (var e = 0u; e < c; e = e + 1u) {
                w = w + bitcast<f32>(padded[list + e].y);
            }
            let u = rand01(params.seed, params.first_slot + q, 2u) * w;
            // The last entry unless the running sum passes u before it (rounding).
            var pick = c - 1u;
            var sum = 0.0;
            for (var e = 0u; e + 1u < c; e = e + 1u) {
                sum = sum + bitcast<f32>(padded[list + e].y);
                if u < sum {
                    pick = e;
                    break;
                }
            }
            packed[at] = vec2<u32>(padded[list + pick].x, bitcast<u32>(w));
            at = at + 1u;
        }
    }
}

// Entries a ray with `count` elements at its hit keeps.
fn kept(count: u32) -> u32 {
    return min(count, select(params.capacity, 1u, params.sampled != 0u));
}
