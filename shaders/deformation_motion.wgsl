// A deformation's own motion, for the motion-vector prepass: per pixel a
// deformed object hit this frame, where its hit's rest point (written by the
// tracer into `out_rest`) was a frame ago, the stack applied with the
// previous frame's floats (shader def NLST_LAYERS_PREVIOUS, object.wgsl),
// object space. composite_prepass.wgsl places it with the object's previous
// placement (docs/design.md, "Prepasses"). Over the object's screen
// rectangle, by the trace's indirect dispatch.

// The view's trace bindings (trace.wgsl's group 1), those this pass reads.
@group(1) @binding(0) var<uniform> params: TraceParams;
@group(1) @binding(2) var<storage, read_write> out_info: array<vec4<u32>>;
@group(1) @binding(3) var<storage, read_write> out_owner: array<vec2<u32>>;
@group(1) @binding(4) var<storage, read> rects: array<vec4<u32>>;
@group(1) @binding(5) var<storage, read_write> out_rest: array<vec4<f32>>;

@compute @workgroup_size(8, 8, 1)
fn previous_points(@builtin(global_invocation_id) id: vec3<u32>) {
    let rect = rects[params.slot];
    if (id.x >= rect.z || id.y >= rect.w) {
        return;
    }
    let pixel = id.xy + rect.xy;
    if (pixel.x >= params.size.x || pixel.y >= params.size.y) {
        return;
    }
    let i = pixel.y * params.size.x + pixel.x;
    // This object's hit, this frame (the nearest of the view's objects).
    let owner = out_owner[i];
    if (owner.x != params.stamp || owner.y != params.slot || (out_info[i].x & 0xffu) != OUTCOME_HIT) {
        return;
    }
    unknown_encoding = false;
    let p = deform(out_rest[i].xyz).p;
    // Not finite (a layer overflowed) or not known: w = 0, the prepass falls
    // back to the rigid motion.
    let found = all(abs(p) < vec3<f32>(3.0e38)) && !unknown_encoding;
    out_rest[i] = select(vec4<f32>(0.0), vec4<f32>(p, 1.0), found);
}
