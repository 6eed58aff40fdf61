// Dispatch helpers shared by every stage.
//
// Large dispatches are folded into a 2-D grid on the host (src/gpu/kernel.rs, `grid`), because
// one dimension is limited to 65,535 workgroups; this undoes the fold. Callers must still
// guard `index >= count`: the grid may hold a few padding workgroups.

fn linear_workgroup(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.y * nwg.x + wid.x;
}
