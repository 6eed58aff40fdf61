// BVH build, pass 4 (src/bvh/build.rs): the binary radix tree over the sorted Morton codes,
// one thread per internal node, independently of each other (Karras, HPG 2012, section 4
// and figure 4). Equal codes are told apart by their positions (the "augmented" keys of
// section 4), so every split is well defined.
//
// Node numbering: internal nodes 0..n-2 (0 is the root), leaf j = sorted position j.
// parents[i] for internal i, parents[n - 1 + j] for leaf j.

#include "shared/dispatch.wgsl"
#include "shared/bvh_build.wgsl"
#include "shared/bvh_types.wgsl"

@group(0) @binding(0) var<uniform> params: BuildParams;
@group(0) @binding(1) var<storage, read> keys: array<u32>;
// (left, right) per internal node: an internal index or LEAF_BIT | leaf index.
@group(0) @binding(2) var<storage, read_write> children: array<vec2<u32>>;
@group(0) @binding(3) var<storage, read_write> parents: array<u32>;

// Length of the longest common prefix of the augmented keys at i and j; -1 out of range.
fn delta(i: i32, j: i32) -> i32 {
    let n = i32(params.num_tris);
    if j < 0 || j >= n {
        return -1;
    }
    let ki = keys[i];
    let kj = keys[j];
    if ki == kj {
        return 32 + i32(countLeadingZeros(u32(i) ^ u32(j)));
    }
    return i32(countLeadingZeros(ki ^ kj));
}

@compute @workgroup_size(256)
fn hierarchy_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let idx = linear_workgroup(wid, nwg) * 256u + lid;
    let n = params.num_tris;
    if n < 2u || idx >= n - 1u {
        return;
    }
    let i = i32(idx);
    // Direction of the range: towards the neighbour sharing the longer prefix.
    let d = select(-1, 1, delta(i, i + 1) > delta(i, i - 1));
    let delta_min = delta(i, i - d);
    // Upper bound on the range length, then binary search for the other end j.
    var lmax = 2;
    while delta(i, i + lmax * d) > delta_min {
        lmax = lmax * 2;
    }
    var l = 0;
    for (var t = lmax / 2; t >= 1; t = t / 2) {
        if delta(i, i + (l + t) * d) > delta_min {
            l = l + t;
        }
    }
    let j = i + l * d;
    // Split position: the last index sharing more than delta_node bits with i.
    let delta_node = delta(i, j);
    var s = 0;
    var t = l;
    loop {
        t = (t + 1) / 2;
        if delta(i, i + (s + t) * d) > delta_node {
            s = s + t;
        }
        if t <= 1 {
            break;
        }
    }
    let gamma = i + s * d + min(d, 0);
    let lo = min(i, j);
    let hi = max(i, j);
    var left = u32(gamma);
    var right = u32(gamma + 1);
    if lo == gamma {
        parents[n - 1u + left] = idx;
        left = left | LEAF_BIT;
    } else {
        parents[left] = idx;
    }
    if hi == gamma + 1 {
        parents[n - 1u + right] = idx;
        right = right | LEAF_BIT;
    } else {
        parents[right] = idx;
    }
    children[idx] = vec2<u32>(left, right);
    if idx == 0u {
        parents[0] = INVALID;
    }
}
