// Composite, the prepass: where a view has Bevy's depth, normal or motion
// vector prepass, each traced hit's depth, world normal and motion written
// into them as a mesh's prepass writes them, before SSAO, contact shadows
// and TAA read them (shader defs DEPTH_PREPASS, NORMAL_PREPASS,
// MOTION_VECTOR_PREPASS, as Bevy sets them for the view).

struct PrepassMotion {
    // This frame's projection without TAA's jitter, and the previous frame's
    // (Bevy's `PreviousViewData`), world to clip.
    unjittered_clip_from_world: mat4x4<f32>,
    previous_clip_from_world: mat4x4<f32>,
}

@group(3) @binding(0) var<uniform> motion: PrepassMotion;
// Per entry of the view: where its object's points were a frame ago, as a
// map of this frame's world positions (its rigid motion; a deformation's own
// motion is not in it).
@group(3) @binding(1) var<storage, read> object_motions: array<mat4x4<f32>>;

struct PrepassOut {
#ifdef NORMAL_PREPASS
    @location(0) normal: vec4<f32>,
#endif
#ifdef MOTION_VECTOR_PREPASS
    @location(1) motion_vector: vec2<f32>,
#endif
    @builtin(frag_depth) depth: f32,
}

@fragment
fn composite_prepass_fragment(@builtin(position) position: vec4<f32>) -> PrepassOut {
    let pixel = composite_pixel(position.xy);
    if (!pixel.hit) {
        discard;
    }
    var out: PrepassOut;
    out.depth = pixel.depth;
#ifdef NORMAL_PREPASS
    out.normal = vec4<f32>(pixel.normal * 0.5 + vec3<f32>(0.5), 1.0);
#endif
#ifdef MOTION_VECTOR_PREPASS
    // In UV units, as Bevy's: this frame's clip position less the previous one's.
    let now = motion.unjittered_clip_from_world * vec4<f32>(pixel.position, 1.0);
    let before = motion.previous_clip_from_world * (object_motions[pixel.slot] * vec4<f32>(pixel.position, 1.0));
    out.motion_vector = (now.xy / now.w - before.xy / before.w) * vec2<f32>(0.5, -0.5);
#endif
    return out;
}
