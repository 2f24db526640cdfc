"""The Warp kernel of the peers table: closest hit of every ray through wp.mesh_query_ray.
Kept in its own module, imported only once warp is, and without `from __future__ import
annotations` (Warp reads the kernel's annotations as live types)."""

import warp as wp


@wp.kernel
def bt_bench_mesh_rays(mesh: wp.uint64, orig: wp.array(dtype=wp.vec3), dirs: wp.array(dtype=wp.vec3),
                       out_t: wp.array(dtype=float), out_face: wp.array(dtype=int)):
    i = wp.tid()
    q = wp.mesh_query_ray(mesh, orig[i], dirs[i], 1.0e30)
    if q.result:
        out_t[i] = q.t
        out_face[i] = q.face
    else:
        out_t[i] = -1.0
        out_face[i] = -1
