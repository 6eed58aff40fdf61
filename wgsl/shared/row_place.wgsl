// Where a workgroup's rows go in a packed buffer (wgsl/compact_rows.wgsl `compact_main`,
// wgsl/repack_rows.wgsl): the workgroup's 64 rows are contiguous, in invocation order, and
// the workgroup takes its place with one atomic add on the including file's `placed[0]`
// (entries placed so far), so the workgroups' order in the buffer is whatever order they
// ran in. A row's entries and their order do not depend on it.

var<workgroup> place_offsets: array<u32, 64>;
var<workgroup> place_base: u32;

// The first slot of this invocation's `len` entries. Call from uniform control flow (an
// invocation without a row passes 0).
fn workgroup_place(lid: u32, len: u32) -> u32 {
    place_offsets[lid] = len;
    workgroupBarrier();
    if lid == 0u {
        // Exclusive prefix sum over the workgroup's 64 rows, then its place.
        var sum = 0u;
        for (var k = 0u; k < 64u; k = k + 1u) {
            let l = place_offsets[k];
            place_offsets[k] = sum;
            sum = sum + l;
        }
        place_base = atomicAdd(&placed[0], sum);
    }
    workgroupBarrier();
    return place_base + place_offsets[lid];
}
