// Minimum-separation centroids (method.md M3, the paper's validation setting;
// src/solve/poisson.rs): dart throwing over a pool of area-uniform candidates, in parallel.
// Candidate c is kept exactly when sequential dart throwing in index order would keep it:
// no kept candidate with a lower index lies within the separation. Each round decides the
// candidates whose lower-index neighbours are all decided (kept ones reject it, rejected
// ones do not count), reading the previous round's states and writing new ones, so the
// result does not depend on timing. Neighbours: a radius query over the BVH of the
// candidates (bindings 0-4). Sites on opposite faces (normals 90 degrees or more apart)
// never conflict: they lie on different surfaces.

#include "shared/dispatch.wgsl"
#include "shared/bvh_walk.wgsl"
#include "shared/site.wgsl"
#include "shared/boxes.wgsl"

const UNDECIDED: u32 = 0u;
const KEPT: u32 = 1u;
const REJECTED: u32 = 2u;

// Keep in sync with src/solve/poisson.rs `PoissonParams`.
struct PoissonParams {
    count: u32,
    pad0: u32,
    separation: f32,
    pad1: u32,
}

@group(0) @binding(5) var<uniform> params: PoissonParams;
@group(0) @binding(6) var<storage, read> candidates: array<Site>;
@group(0) @binding(7) var<storage, read> state_in: array<u32>;
@group(0) @binding(8) var<storage, read_write> state_out: array<u32>;
// Candidates still undecided after this round (the host stops at 0).
@group(0) @binding(9) var<storage, read_write> undecided: atomic<u32>;

@compute @workgroup_size(64)
fn round_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let c = linear_workgroup(wid, nwg) * 64u + lid;
    if c >= params.count {
        return;
    }
    let old = state_in[c];
    if old != UNDECIDED {
        state_out[c] = old;
        return;
    }
    let me = candidates[c];
    let r2 = params.separation * params.separation;
    var blocked = false; // a lower undecided neighbour: wait
    var rejected = false; // a lower kept neighbour: out
    var sp = 0u;
    var node = 0u;
    loop {
        let nd = load_node(node);
        var next = array<u32, 2>(INVALID, INVALID);
        let kids = array<u32, 2>(nd.left, nd.right);
        let lo = array<vec3<f32>, 2>(nd.lmin, nd.rmin);
        let hi = array<vec3<f32>, 2>(nd.lmax, nd.rmax);
        for (var k = 0u; k < 2u; k = k + 1u) {
            if kids[k] == INVALID || box_dist2(lo[k], hi[k], me.position) >= r2 {
                continue;
            }
            if (kids[k] & LEAF_BIT) == 0u {
                next[k] = kids[k];
                continue;
            }
            let j = load_tri(kids[k] & ~LEAF_BIT).id;
            if j >= c {
                continue;
            }
            let o = candidates[j];
            let d = me.position - o.position;
            if dot(d, d) >= r2 || dot(me.normal, o.normal) <= 0.0 {
                continue;
            }
            let s = state_in[j];
            if s == KEPT {
                rejected = true;
            } else if s == UNDECIDED {
                blocked = true;
            }
        }
        if rejected {
            break;
        }
        if !advance(next[0], next[1], &walk_stack, &sp, &node) {
            break;
        }
    }
    var s = KEPT;
    if rejected {
        s = REJECTED;
    } else if blocked {
        s = UNDECIDED;
        atomicAdd(&undecided, 1u);
    }
    state_out[c] = s;
}
