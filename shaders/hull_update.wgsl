// The per-frame hull update of an animated object, on the GPU: the deformer
// stack applied to the hull's rest vertices, then every BVH node's box refit
// over its run of triangles. Mirrors DeformedHull::redeform and HullBvh::refit
// (crates/nlst/src/hull/); the CPU uploads only the stack's parameters.

// deformed[i] = (D(rest[i]), 1), or w = 0 where D is not finite there.
@compute @workgroup_size(64, 1, 1)
fn deform_vertices(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= object_layout.hull_vertex_count) {
        return;
    }
    let p = deform(load_vec3(object_layout.hull_rest + 3u * id.x)).p;
    // NaN fails every comparison; an overflow to infinity fails the bound.
    let finite = all(abs(p) < vec3<f32>(3.0e38));
    deformed[id.x] = select(vec4<f32>(0.0), vec4<f32>(p, 1.0), finite);
}

// The box of node id.x: the union of its triangles' boxes (triangles with a
// non-finite vertex are skipped, as the tracer skips them).
@compute @workgroup_size(64, 1, 1)
fn refit_nodes(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= object_layout.bvh_node_count) {
        return;
    }
    let start = words[object_layout.bvh_ranges + 2u * id.x];
    let end = words[object_layout.bvh_ranges + 2u * id.x + 1u];
    var lo = vec3<f32>(3.4e38);
    var hi = vec3<f32>(-3.4e38);
    for (var k = start; k < end; k++) {
        let tri = object_layout.hull_triangles + 3u * words[object_layout.bvh_prims + k];
        let a = deformed[words[tri]];
        let b = deformed[words[tri + 1u]];
        let c = deformed[words[tri + 2u]];
        if (a.w * b.w * c.w == 0.0) {
            continue;
        }
        lo = min(lo, min(a.xyz, min(b.xyz, c.xyz)));
        hi = max(hi, max(a.xyz, max(b.xyz, c.xyz)));
    }
    let v = object_layout.hull_vertex_count;
    deformed[v + 2u * id.x] = vec4<f32>(lo, 0.0);
    deformed[v + 2u * id.x + 1u] = vec4<f32>(hi, 0.0);
}
