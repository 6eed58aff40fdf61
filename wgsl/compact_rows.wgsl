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
// smaller (9.3x on the Cornell box, 9.8x on the 1M-triangle room, BENCHMARKS.md, against
// full lists before merge_main merged their rows). The
// pick draws number 2 of the ray's stream (wgsl/gather.wgsl draws 0 and 1).
//
// Rows take their spans in workgroups of 64 (wgsl/shared/row_place.wgsl): a row's entries
// and their order do not depend on where its workgroup lands, so every sum over a row (the
// iteration) is the same bit for bit from run to run.

#include "shared/dispatch.wgsl"
#include "shared/rng.wgsl"
#include "shared/row_place.wgsl"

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
    // dense_main: the batch's first row in its chunk (its rows' rays are the batch's).
    row_offset: u32,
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
    let start = workgroup_place(lid, len);
    if r >= params.rows {
        return;
    }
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

// Merge each packed row's repeated elements in place (after compact_main, same bindings):
// R_ik is (rho_i / M) times the sum of row i's phi for element k, so entries of one element
// add up into one. A row's rays land near each other's hits often enough that their basis
// lists share elements (a receiver's 160 rays on the Cornell box at 2,000 elements hold
// 1,229 entries of about 490 elements on average): fewer entries read less in every
// iteration (wgsl/jacobi_sparse.wgsl). A direct-mapped table of MERGE_SLOTS (element, sum)
// slots per row catches the repeats that come close together (not all: an element evicted
// and met again is written twice; 1.9x fewer entries there, BENCHMARKS.md "Merged gather
// rows"): an entry whose element is in
// its slot adds to it; otherwise the slot's entry is written out and the new one takes it.
// Writes stay behind the reads (each written entry was read before, so the write cursor
// stays below the read cursor), the table is flushed at the end, and the span's length
// becomes the merged one. The sums, and so R, are those of the unmerged row up to rounding.
const MERGE_SLOTS: u32 = 64u;
const MERGE_EMPTY: u32 = 0xffffffffu;

@compute @workgroup_size(64)
fn merge_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let r = linear_workgroup(wid, nwg) * 64u + lid;
    if r >= params.rows {
        return;
    }
    let span = spans[r];
    var keys: array<u32, MERGE_SLOTS>;
    var sums: array<f32, MERGE_SLOTS>;
    for (var s = 0u; s < MERGE_SLOTS; s = s + 1u) {
        keys[s] = MERGE_EMPTY;
    }
    var w = span.x;
    for (var e = span.x; e < span.x + span.y; e = e + 1u) {
        let en = packed[e];
        // Fibonacci hashing: the top bits of the element times 2^32 / golden ratio.
        let s = (en.x * 2654435769u) >> 26u;
        if keys[s] == en.x {
            sums[s] = sums[s] + bitcast<f32>(en.y);
            continue;
        }
        if keys[s] != MERGE_EMPTY {
            packed[w] = vec2<u32>(keys[s], bitcast<u32>(sums[s]));
            w = w + 1u;
        }
        keys[s] = en.x;
        sums[s] = bitcast<f32>(en.y);
    }
    for (var s = 0u; s < MERGE_SLOTS; s = s + 1u) {
        if keys[s] != MERGE_EMPTY {
            packed[w] = vec2<u32>(keys[s], bitcast<u32>(sums[s]));
            w = w + 1u;
        }
    }
    spans[r] = vec2<u32>(span.x, w - span.x);
}

// phi_S's rows dense (after wgsl/basis_eval.wgsl `shepard_dense_main`, same bindings as
// compact_main with `capacity` = n, the number of elements; `rows` the batch's receivers,
// whose rays' slots `padded` holds, rows row_offset .. of the chunk): entry k of row r is
// element k with the sum of phi_k over the row's M rays, so a row holds n entries where compact_main
// would copy M lists of about n each (merge_main's table of MERGE_SLOTS cannot fold n
// distinct elements). One invocation per (row, element): M iterations each, where
// compact_main's M x n per row passed the 65,535 loop iterations after which llvmpipe
// (lavapipe) ends every loop of an invocation (src/gpu/mod.rs `Gpu::loop_limit`), and the
// rows it left cut short lost up to half the light on the validation's sphere.
@compute @workgroup_size(64)
fn dense_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let t = linear_workgroup(wid, nwg) * 64u + lid;
    let n = params.capacity;
    if t >= params.rows * n {
        return;
    }
    let r = t / n;
    let k = t % n;
    let m = params.rays_per_receiver;
    var sum = 0.0;
    for (var ray = 0u; ray < m; ray = ray + 1u) {
        let q = r * m + ray;
        // A ray with no surface at its hit left its slots as they were.
        if counts[q] > 0u {
            sum = sum + bitcast<f32>(padded[q * n + k].y);
        }
    }
    let row = params.row_offset + r;
    packed[row * n + k] = vec2<u32>(k, bitcast<u32>(sum));
    if k == 0u {
        spans[row] = vec2<u32>(row * n, n);
    }
}
