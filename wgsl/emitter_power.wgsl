// The emitters' power per triangle (src/solve/nee.rs), for next-event estimation: area x
// luminance of the material's emitted radiance (emissive factor x strength; a texture only
// modulates it, so the pdf stays positive wherever light can come from). wgsl/scan_f32.wgsl
// turns it into the cumulative distribution that wgsl/nee.wgsl samples. The same pass lists
// the emitting triangles (up to EMITTER_LIST_MAX, `list_sort_main` puts them in triangle
// order), and whether any has an emissive texture or cut-outs, for wgsl/nee.wgsl's analytic
// term.

#include "shared/dispatch.wgsl"
#include "shared/color.wgsl"
#include "shared/triangles.wgsl"
#include "shared/material.wgsl"

@group(0) @binding(0) var<storage, read> positions: array<f32>;
@group(0) @binding(1) var<storage, read> material_ids: array<u32>;
@group(0) @binding(2) var<storage, read> materials: array<GpuMaterial>;
@group(0) @binding(3) var<storage, read> corner_attrs0: array<f32>;
// The rest of the corner attributes, past the first binding (wgsl/shared/material.wgsl).
@group(0) @binding(4) var<storage, read> corner_attrs1: array<f32>;
@group(0) @binding(5) var<storage, read> texels: array<u32>;
@group(0) @binding(6) var<storage, read_write> cdf: array<f32>;

// Keep in sync with wgsl/nee.wgsl `EmitterList` and src/solve/nee.rs `EMITTER_LIST_BYTES`.
const EMITTER_LIST_MAX: u32 = 64u;
struct EmitterListBuild {
    // Every emitting triangle counts, past EMITTER_LIST_MAX too (then the list is not used).
    count: atomic<u32>,
    // Bit 0: some emitting triangle's material has an emissive texture or cut-outs
    // (alphaMode MASK): its light is not the closed form's uniform triangle.
    flags: atomic<u32>,
    pad0: u32,
    pad1: u32,
    tris: array<u32, 64>,
}
@group(0) @binding(7) var<storage, read_write> list: EmitterListBuild;

@compute @workgroup_size(256)
fn power_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let t = linear_workgroup(wid, nwg) * 256u + lid;
    if t >= arrayLength(&cdf) {
        return;
    }
    let v = tri_corners(t);
    let area = 0.5 * length(cross(v[1] - v[0], v[2] - v[0]));
    let m = materials[material_ids[t]];
    let power = area * luminance(m.emissive);
    cdf[t] = power;
    if power > 0.0 {
        let k = atomicAdd(&list.count, 1u);
        if k < EMITTER_LIST_MAX {
            list.tris[k] = t;
        }
        if m.emissive_texture != NO_TEXTURE || (m.flags & MATERIAL_ALPHA_TESTED) != 0u {
            atomicOr(&list.flags, 1u);
        }
    }
}

// The listed triangles in increasing order (the appends above come in any order), so the
// analytic sum is the same in every run. One invocation: at most EMITTER_LIST_MAX entries.
@compute @workgroup_size(1)
fn list_sort_main() {
    let n = min(atomicLoad(&list.count), EMITTER_LIST_MAX);
    for (var i = 1u; i < n; i = i + 1u) {
        let v = list.tris[i];
        var j = i;
        while j > 0u && list.tris[j - 1u] > v {
            list.tris[j] = list.tris[j - 1u];
            j = j - 1u;
        }
        list.tris[j] = v;
    }
}
