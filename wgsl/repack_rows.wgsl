// Move a chunk's merged gather rows (wgsl/compact_rows.wgsl `merge_main`) into a buffer of
// their own size (src/solve/transfer.rs `GatherTransfer::build`): merging shortens each row
// in place, inside the room its unmerged lists took, so the packed buffer is left with
// holes; here each row's entries move to `repacked`, one span after another, and `spans`
// is rewritten to say where. R keeps the merged rows' bytes alone (the unmerged buffer is
// dropped). Rows are placed as compact_main places them (wgsl/shared/row_place.wgsl); a
// row's entries and their order do not change, so the iteration's sums are the same bit
// for bit.

#include "shared/dispatch.wgsl"
#include "shared/row_place.wgsl"

// Keep in sync with src/solve/transfer.rs `RepackParams`.
struct RepackParams {
    rows: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<uniform> params: RepackParams;
@group(0) @binding(1) var<storage, read> packed: array<vec2<u32>>;
@group(0) @binding(2) var<storage, read_write> spans: array<vec2<u32>>;
@group(0) @binding(3) var<storage, read_write> repacked: array<vec2<u32>>;
// Entries placed so far in this chunk (starts at 0).
@group(0) @binding(4) var<storage, read_write> placed: array<atomic<u32>, 1>;

@compute @workgroup_size(64)
fn repack_main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let r = linear_workgroup(wid, nwg) * 64u + lid;
    var span = vec2<u32>(0u);
    if r < params.rows {
        span = spans[r];
    }
    let start = workgroup_place(lid, span.y);
    if r >= params.rows {
        return;
    }
    for (var e = 0u; e < span.y; e = e + 1u) {
        repacked[start + e] = packed[span.x + e];
    }
    spans[r] = vec2<u32>(start, span.y);
}
