// The geometric normal of the face a site lies on (its triangle's, turned for a site on
// the back face of a double-sided material): the stages that test whether two sites'
// faces see each other (wgsl/transfer_pairwise.wgsl, wgsl/transfer_near.wgsl), and those
// that cast rays from a site, offset along it and kept above it (wgsl/emission.wgsl,
// wgsl/gather.wgsl, wgsl/environment_sample.wgsl).

#include "shared/site.wgsl"
#include "shared/triangles.wgsl"

fn face_normal(s: Site) -> vec3<f32> {
    let v = tri_corners(s.tri);
    let n = normalize(cross(v[1] - v[0], v[2] - v[0]));
    return select(n, -n, s.face == 1u);
}
