// BVH build by Parallel Locally-Ordered Clustering (Meister and Bittner, "Parallel
// Locally-Ordered Clustering for Bounding Volume Hierarchy Construction", IEEE TVCG 2018),
// the default builder (src/bvh/ploc.rs). Starting from one cluster per triangle in Morton
// order, every iteration:
//   nn_main:      each cluster finds, within `radius` positions either side, the cluster
//                 whose merged box has the smallest surface area;
//   flags_main:   mutual nearest neighbours merge: the left one keeps its slot for the new
//                 node, the right one's slot is dropped; (keep, merge) flags per slot;
//   scan_blocks_main, scan_sums_main: exclusive prefix sums of the flags (blocks of 4,096,
//                 then the block totals), and the totals for the state;
//   compact_main: clusters move to their compacted slots; each merge writes its BvhNode.
// wgsl/bvh_ploc_state.wgsl then sets the next iteration's count and indirect dispatch size.
// Once 256 clusters or fewer are left, tail_main runs the remaining iterations in one
// workgroup (the same steps, in workgroup memory).
// Node indices count down from n-2 in merge order, so the last merge, the root, is node 0,
// and the result is the same on every run (no atomics decide anything).

#include "shared/dispatch.wgsl"
#include "shared/triangles.wgsl"
#include "shared/store_node.wgsl"
#include "shared/bvh_types.wgsl"
#include "shared/ploc_types.wgsl"

@group(0) @binding(0) var<uniform> params: PlocParams;
@group(0) @binding(1) var<storage, read> positions: array<f32>;
@group(0) @binding(2) var<storage, read> values: array<u32>;
@group(0) @binding(3) var<storage, read> clusters_in: array<Cluster>;
@group(0) @binding(4) var<storage, read_write> clusters_out: array<Cluster>;
@group(0) @binding(5) var<storage, read_write> nn: array<u32>;
@group(0) @binding(6) var<storage, read_write> flags: array<vec2<u32>>;
@group(0) @binding(7) var<storage, read_write> block_sums: array<vec2<u32>>;
@group(0) @binding(8) var<storage, read_write> state: PlocState;
@group(0) @binding(9) var<storage, read_write> nodes0: array<BvhNode>;
@group(0) @binding(10) var<storage, read_write> nodes1: array<BvhNode>;

const WG: u32 = 256u;
const KPT: u32 = 16u;
const BLOCK: u32 = 4096u;

var<workgroup> wg_sums: array<vec2<u32>, 256>;

fn half_area(lo: vec3<f32>, hi: vec3<f32>) -> f32 {
    let d = max(hi - lo, vec3<f32>(0.0));
    return d.x * d.y + d.y * d.z + d.z * d.x;
}

// Initial clusters: one per triangle, in the sorted (Morton) order of `values`.
@compute @workgroup_size(256)
fn init_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let j = linear_workgroup(wid, nwg) * WG + lid;
    if j >= params.num_tris {
        return;
    }
    let v = tri_corners(values[j]);
    let v0 = v[0];
    let v1 = v[1];
    let v2 = v[2];
    clusters_out[j] = Cluster(min(v0, min(v1, v2)), LEAF_BIT | j, max(v0, max(v1, v2)), 0u);
}

// Among equal areas (identical triangles), prefer the nearer partner, then pairs starting at
// an even position, then the lower position: a strict order on pairs that is the same from
// both ends (so the globally best pair is always mutual and every iteration merges), and
// that pairs runs of equal clusters as (0,1), (2,3), ... so they form balanced subtrees
// instead of a chain.
fn pair_rank(i: u32, j: u32) -> vec3<u32> {
    let a = min(i, j);
    return vec3<u32>(max(i, j) - a, a & 1u, a);
}

fn rank_less(x: vec3<u32>, y: vec3<u32>) -> bool {
    return x.x < y.x || (x.x == y.x && (x.y < y.y || (x.y == y.y && x.z < y.z)));
}

// The best partner of cluster i found so far, by merged half-area, then pair_rank.
struct Nearest {
    index: u32,
    area: f32,
    rank: vec3<u32>,
}

fn no_nearest() -> Nearest {
    return Nearest(INVALID, 3.402823e38, vec3<u32>(0xffffffffu));
}

// Cluster j, whose box merged with cluster i's is lo..hi, as i's partner if it is better.
fn consider_partner(n: ptr<function, Nearest>, i: u32, j: u32, lo: vec3<f32>, hi: vec3<f32>) {
    let a = half_area(lo, hi);
    let r = pair_rank(i, j);
    if a < (*n).area || (a == (*n).area && rank_less(r, (*n).rank)) {
        *n = Nearest(j, a, r);
    }
}

// The positions cluster i's search reads: `radius` either side, within the `count` clusters.
fn search_window(i: u32, count: u32) -> vec2<u32> {
    return vec2<u32>(select(0u, i - params.radius, i > params.radius),
                     min(count - 1u, i + params.radius));
}

@compute @workgroup_size(256)
fn nn_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = params.first + linear_workgroup(wid, nwg) * WG + lid;
    let count = state.count;
    if i >= count {
        return;
    }
    let c = clusters_in[i];
    let w = search_window(i, count);
    var near = no_nearest();
    for (var j = w.x; j <= w.y; j = j + 1u) {
        if j == i {
            continue;
        }
        let o = clusters_in[j];
        consider_partner(&near, i, j, min(c.lo, o.lo), max(c.hi, o.hi));
    }
    nn[i] = near.index;
}

@compute @workgroup_size(256)
fn flags_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = params.first + linear_workgroup(wid, nwg) * WG + lid;
    if i >= state.count {
        return;
    }
    let j = nn[i];
    let mutual = j != INVALID && nn[j] == i;
    // (keep this slot, a new node is made here)
    flags[i] = vec2<u32>(select(1u, select(0u, 1u, i < j), mutual), select(0u, 1u, mutual && i < j));
}

// Hillis-Steele inclusive scan of wg_sums over the workgroup.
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

// Exclusive scan within each block of BLOCK flags (each thread 16 consecutive ones), in
// place; the block's total goes to block_sums.
@compute @workgroup_size(256)
fn scan_blocks_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let g = params.first / BLOCK + linear_workgroup(wid, nwg);
    let count = state.count;
    let first = g * BLOCK + lid * KPT;
    var mine = vec2<u32>(0u);
    for (var k = 0u; k < KPT; k = k + 1u) {
        if first + k < count {
            mine = mine + flags[first + k];
        }
    }
    wg_sums[lid] = mine;
    workgroupBarrier();
    workgroup_scan(lid);
    if g * BLOCK >= count {
        return;
    }
    var run = wg_sums[lid] - mine;
    for (var k = 0u; k < KPT; k = k + 1u) {
        if first + k < count {
            let f = flags[first + k];
            flags[first + k] = run;
            run = run + f;
        }
    }
    if lid == WG - 1u {
        block_sums[g] = wg_sums[lid];
    }
}

// Exclusive scan of the block totals by one workgroup; the grand total is the next count
// (kept slots) and the number of nodes made this iteration.
@compute @workgroup_size(256)
fn scan_sums_main(@builtin(local_invocation_index) lid: u32) {
    let count = state.count;
    let blocks = (count + BLOCK - 1u) / BLOCK;
    let chunk = (blocks + WG - 1u) / WG;
    let start = min(lid * chunk, blocks);
    let end = min(start + chunk, blocks);
    var s = vec2<u32>(0u);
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
    if lid == WG - 1u && count > 1u {
        state.next_count = wg_sums[lid].x;
        state.new_nodes = wg_sums[lid].y;
    }
}

fn store_node(i: u32, nd: BvhNode) {
    store_node_split(i, params.node_split, nd);
}

@compute @workgroup_size(256)
fn compact_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = params.first + linear_workgroup(wid, nwg) * WG + lid;
    if i >= state.count {
        return;
    }
    let f = flags[i] + block_sums[i / BLOCK];
    let j = nn[i];
    let mutual = j != INVALID && nn[j] == i;
    if mutual && i > j {
        return; // merged into the left partner's slot
    }
    let c = clusters_in[i];
    if mutual {
        let o = clusters_in[j];
        let node = params.num_tris - 2u - (state.merged + f.y);
        store_node(node, BvhNode(c.lo, c.node, c.hi, o.node, o.lo, 0u, o.hi, 0u));
        let height = max(c.height, o.height) + 1u;
        clusters_out[f.x] = Cluster(min(c.lo, o.lo), node, max(c.hi, o.hi), height);
        if node == 0u {
            state.root_height = height; // the traversal stack must hold this many levels
        }
    } else {
        clusters_out[f.x] = c;
    }
}

// The last iterations in one workgroup: once the clusters fit its 256 invocations (one
// each), every remaining iteration of the passes above runs here, in workgroup memory, until
// one cluster is left, so a small tree (the Cornell box's 32 triangles, the tail of every
// tree) costs one dispatch instead of six per iteration. The same window, ranks, flags,
// scans and node numbers as nn_main .. compact_main and wgsl/bvh_ploc_state.wgsl, so the
// tree is the same node for node. With more clusters than TAIL, or one, it does nothing
// (src/bvh/ploc.rs records it after each batch of iterations).
const TAIL: u32 = 256u;
var<workgroup> tail_lo: array<vec3<f32>, 256>;
var<workgroup> tail_hi: array<vec3<f32>, 256>;
var<workgroup> tail_node: array<u32, 256>;
var<workgroup> tail_height: array<u32, 256>;
var<workgroup> tail_nn: array<u32, 256>;
var<workgroup> tail_count: u32;

@compute @workgroup_size(256)
fn tail_main(@builtin(local_invocation_index) lid: u32) {
    if lid == 0u {
        tail_count = state.count;
    }
    var count = workgroupUniformLoad(&tail_count);
    if count <= 1u || count > TAIL {
        return;
    }
    if lid < count {
        let c = clusters_in[lid];
        tail_lo[lid] = c.lo;
        tail_hi[lid] = c.hi;
        tail_node[lid] = c.node;
        tail_height[lid] = c.height;
    }
    workgroupBarrier();
    var merged = state.merged;
    var worked = 0u;
    loop {
        // Every iteration merges at least the best pair (pair_rank's strict order makes it
        // mutual), so TAIL - 1 iterations finish any tree; the bound keeps a tree that stops
        // merging (which src/bvh/ploc.rs then refuses) from spinning.
        if count <= 1u || worked >= TAIL {
            break;
        }
        // nn_main
        var near = no_nearest();
        if lid < count {
            let w = search_window(lid, count);
            for (var j = w.x; j <= w.y; j = j + 1u) {
                if j == lid {
                    continue;
                }
                consider_partner(&near, lid, j, min(tail_lo[lid], tail_lo[j]),
                                 max(tail_hi[lid], tail_hi[j]));
            }
        }
        let best = near.index;
        tail_nn[lid] = best;
        workgroupBarrier();
        // flags_main, and the scans as one workgroup scan
        var flag = vec2<u32>(0u);
        var mutual = false;
        if lid < count {
            mutual = best != INVALID && tail_nn[best] == lid;
            flag = vec2<u32>(select(1u, select(0u, 1u, lid < best), mutual),
                             select(0u, 1u, mutual && lid < best));
        }
        wg_sums[lid] = flag;
        workgroupBarrier();
        workgroup_scan(lid);
        let f = wg_sums[lid] - flag;
        // compact_main: read this slot's cluster and its partner's before any is moved
        let keep = lid < count && flag.x == 1u;
        var lo = vec3<f32>(0.0);
        var hi = vec3<f32>(0.0);
        var node = 0u;
        var height = 0u;
        if keep {
            lo = tail_lo[lid];
            hi = tail_hi[lid];
            node = tail_node[lid];
            height = tail_height[lid];
            if mutual {
                let olo = tail_lo[best];
                let ohi = tail_hi[best];
                let onode = tail_node[best];
                let made = params.num_tris - 2u - (merged + f.y);
                store_node(made, BvhNode(lo, node, hi, onode, olo, 0u, ohi, 0u));
                height = max(height, tail_height[best]) + 1u;
                lo = min(lo, olo);
                hi = max(hi, ohi);
                node = made;
                if made == 0u {
                    state.root_height = height;
                }
            }
        }
        let total = workgroupUniformLoad(&wg_sums[TAIL - 1u]);
        if keep {
            tail_lo[f.x] = lo;
            tail_hi[f.x] = hi;
            tail_node[f.x] = node;
            tail_height[f.x] = height;
        }
        workgroupBarrier();
        // wgsl/bvh_ploc_state.wgsl
        merged = merged + total.y;
        count = total.x;
        worked = worked + 1u;
    }
    if lid == 0u {
        state.merged = merged;
        state.count = count;
        state.next_count = count;
        state.new_nodes = 0u;
        state.worked = state.worked + worked;
    }
}
