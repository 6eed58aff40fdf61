// Radiosity at probe points from the basis (`gpurad validate` and `gpurad bake`,
// src/solve/probe.rs): the seed paper's figures 11-13 read the solution off the basis,
// B(p) = sum_k lambda_k phi_k(p) (method.md M4: the represented function for every basis;
// phi_G's lumping is already in lambda, src/solve/integrals.rs). The (element, phi) lists
// come from wgsl/basis_eval.wgsl. The same fold of epsilon gives the direct component as
// the basis represents it (paper figure 8, top). A point no element covers (count 0) is a
// coverage gap: its values are 0 and the host reports it, never averages it in.

#include "shared/dispatch.wgsl"

// Keep in sync with src/solve/probe.rs `ProbeParams`.
struct ProbeParams {
    num_queries: u32,
    capacity: u32,
    num_elements: u32,
    pad: u32,
}

@group(0) @binding(0) var<uniform> params: ProbeParams;
// capacity entries per query: (element, bitcast<u32>(phi)), from wgsl/basis_eval.wgsl.
@group(0) @binding(1) var<storage, read> entries: array<vec2<u32>>;
// Elements with phi > 0 at each query (more than capacity: the list was cut).
@group(0) @binding(2) var<storage, read> counts: array<u32>;
// The solution's coefficients, rgb + unused.
@group(0) @binding(3) var<storage, read> lambda: array<vec4<f32>>;
// epsilon as coefficients (the once-scattered light, method.md M5), rgb + unused.
@group(0) @binding(4) var<storage, read> epsilon: array<vec4<f32>>;
// Two per query: (sum_k lambda_k phi_k, sum_k phi_k), (sum_k epsilon_k phi_k, count).
@group(0) @binding(5) var<storage, read_write> values: array<vec4<f32>>;

@compute @workgroup_size(64)
fn probe_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let q = linear_workgroup(wid, nwg) * 64u + lid;
    if q >= params.num_queries {
        return;
    }
    let count = counts[q];
    let stored = min(count, params.capacity);
    let base = q * params.capacity;
    var b = vec3<f32>(0.0);
    var e = vec3<f32>(0.0);
    var sum = 0.0;
    for (var j = 0u; j < stored; j = j + 1u) {
        let en = entries[base + j];
        if en.x >= params.num_elements {
            continue;
        }
        let phi = bitcast<f32>(en.y);
        b = b + phi * lambda[en.x].xyz;
        e = e + phi * epsilon[en.x].xyz;
        sum = sum + phi;
    }
    values[2u * q] = vec4<f32>(b, sum);
    values[2u * q + 1u] = vec4<f32>(e, f32(count));
}
