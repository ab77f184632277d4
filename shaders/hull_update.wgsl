// The per-frame hull update of an animated object, on the GPU: the deformer
// stack applied to the hull's rest vertices, then every BVH node's box refit
// over its run of triangles, by way of boxes of REFIT_CHUNK triangles. Mirrors DeformedHull::redeform and HullBvh::refit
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

// The box of triangles `prims[start..end)`, widened onto `lo`, `hi`
// (triangles with a non-finite vertex are skipped, as the tracer skips them).
struct Box {
    lo: vec3<f32>,
    hi: vec3<f32>,
}

fn empty_box() -> Box {
    return Box(vec3<f32>(3.4e38), vec3<f32>(-3.4e38));
}

fn add_triangles(b: Box, start: u32, end: u32) -> Box {
    var out = b;
    for (var k = start; k < end; k++) {
        let tri = object_layout.hull_triangles + 3u * words[object_layout.bvh_prims + k];
        let a = deformed[words[tri]];
        let v = deformed[words[tri + 1u]];
        let c = deformed[words[tri + 2u]];
        if (a.w * v.w * c.w == 0.0) {
            continue;
        }
        out.lo = min(out.lo, min(a.xyz, min(v.xyz, c.xyz)));
        out.hi = max(out.hi, max(a.xyz, max(v.xyz, c.xyz)));
    }
    return out;
}

// Where chunk boxes start in `deformed`: after the vertices and node boxes.
fn chunk_base() -> u32 {
    return object_layout.hull_vertex_count + 2u * object_layout.bvh_node_count;
}

// First pass: the box of each chunk of REFIT_CHUNK primitives in BVH order.
@compute @workgroup_size(64, 1, 1)
fn refit_chunks(@builtin(global_invocation_id) id: vec3<u32>) {
    let start = id.x * REFIT_CHUNK;
    if (start >= object_layout.bvh_prim_count) {
        return;
    }
    let b = add_triangles(empty_box(), start, min(start + REFIT_CHUNK, object_layout.bvh_prim_count));
    deformed[chunk_base() + 2u * id.x] = vec4<f32>(b.lo, 0.0);
    deformed[chunk_base() + 2u * id.x + 1u] = vec4<f32>(b.hi, 0.0);
}

// Second pass: the box of node id.x, the union over its run of primitives:
// the whole chunks inside it, and the triangles of the partial chunks at
// either end (HullBvh::refit computes the same box from the children).
@compute @workgroup_size(64, 1, 1)
fn refit_nodes(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= object_layout.bvh_node_count) {
        return;
    }
    let start = words[object_layout.bvh_ranges + 2u * id.x];
    let end = words[object_layout.bvh_ranges + 2u * id.x + 1u];
    let first_chunk = (start + REFIT_CHUNK - 1u) / REFIT_CHUNK;
    let last_chunk = end / REFIT_CHUNK;
    var b = empty_box();
    if (first_chunk >= last_chunk) {
        b = add_triangles(b, start, end);
    } else {
        b = add_triangles(b, start, first_chunk * REFIT_CHUNK);
        for (var k = first_chunk; k < last_chunk; k++) {
            b.lo = min(b.lo, deformed[chunk_base() + 2u * k].xyz);
            b.hi = max(b.hi, deformed[chunk_base() + 2u * k + 1u].xyz);
        }
        b = add_triangles(b, last_chunk * REFIT_CHUNK, end);
    }
    // The walk's links ride in the corners' spare w, so the tracer's walk
    // (hull.wgsl `nearest_crossings`) reads a node in two loads instead of
    // five: the escape link in the lower corner's, and in the upper's a
    // leaf's first primitive or, as −1 − child, an inner node's first child
    // (node and primitive indices stay below 2^24, exact in f32:
    // nlst::gpu::BVH_LINKS_EXACT_BELOW).
    let prims = words[object_layout.bvh_nodes + 2u * id.x];
    let first = words[object_layout.bvh_nodes + 2u * id.x + 1u];
    let escape = words[object_layout.bvh_escape + id.x];
    let link = select(-1.0 - f32(first), f32(first), prims > 0u);
    let v = object_layout.hull_vertex_count;
    deformed[v + 2u * id.x] = vec4<f32>(b.lo, f32(escape));
    deformed[v + 2u * id.x + 1u] = vec4<f32>(b.hi, link);
}
