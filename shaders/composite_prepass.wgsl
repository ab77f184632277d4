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
// Per entry of the view, where its object's points were a frame ago: as a
// map of this frame's world positions (its rigid motion), and for a deformed
// object whose deformation's motion was found (`deformed.x` 1), its previous
// placement, world from object.
struct ObjectMotion {
    rigid: mat4x4<f32>,
    previous_world_from_object: mat4x4<f32>,
    deformed: vec4<u32>,
}

@group(3) @binding(1) var<storage, read> object_motions: array<ObjectMotion>;
// Per pixel of a deformed entry's hit: where its point was a frame ago,
// object space (w 1; w 0 where not found), by deformation_motion.wgsl.
@group(3) @binding(2) var<storage, read> previous_points: array<vec4<f32>>;

// Where the surface point `pixel` shows was a frame ago, world space: the
// deformation's motion of the hit it shows (a fringe moves with its
// neighbour's hit), else its object's rigid motion.
fn previous_position(pixel: CompositePixel) -> vec3<f32> {
    let object = object_motions[pixel.slot];
    let rigid = (object.rigid * vec4<f32>(pixel.position, 1.0)).xyz;
    if (object.deformed.x == 0u) {
        return rigid;
    }
    let before = previous_points[pixel.source];
    if (before.w != 1.0) {
        return rigid;
    }
    let source_px = vec2<u32>(pixel.source % u.size.x, pixel.source / u.size.x);
    let ray = pixel_ray(source_px);
    let source_now = ray.origin + ray.dir * hits[pixel.source].x;
    let source_before = (object.previous_world_from_object * before).xyz;
    return pixel.position + (source_before - source_now);
}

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
    let before = motion.previous_clip_from_world * vec4<f32>(previous_position(pixel), 1.0);
    out.motion_vector = (now.xy / now.w - before.xy / before.w) * vec2<f32>(0.5, -0.5);
#endif
    return out;
}
