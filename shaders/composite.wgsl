// Composite, the part of our own: which traced pixel a fragment of the view's
// fullscreen draw shows (every SDF object's, nearest first), where it lies,
// its normal, depth and material, and the debug views' colours. The lighting
// is Bevy's own (composite_lighting.wgsl), as StandardMaterial's.

struct CompositeUniform {
    clip_from_world: mat4x4<f32>,
    // The inverse projection: rays as the trace formed them (view_ray.wgsl).
    view_from_clip: mat4x4<f32>,
    eye: vec3<f32>,
    orthographic: u32,
    forward: vec3<f32>,
    max_steps: f32,
    right: vec3<f32>,
    flags: u32,
    up: vec3<f32>,
    stamp: u32,
    // The view's size, and its viewport's origin in the target.
    size: vec2<u32>,
    origin: vec2<u32>,
}

// An object's material (SdfMaterial), by its slot in the view.
struct CompositeMaterial {
    base_color: vec4<f32>,
    emissive: vec4<f32>,
    // roughness, metallic, unlit (1 or 0), receives shadows (1 or 0).
    params: vec4<f32>,
}

const DEBUG_SHIFT: u32 = 8u;
const DEBUG_NORMALS: u32 = 1u;
const DEBUG_STEPS: u32 = 2u;
const DEBUG_FLAGS: u32 = 3u;

// Groups 0 and 1 are Bevy's mesh view bindings (the lights, shadow maps,
// environment maps, the view uniform).
@group(2) @binding(0) var<uniform> u: CompositeUniform;
@group(2) @binding(1) var<storage, read> hits: array<vec4<f32>>;
@group(2) @binding(2) var<storage, read> infos: array<vec4<u32>>;
@group(2) @binding(3) var<storage, read> owners: array<vec2<u32>>;
@group(2) @binding(4) var<storage, read> materials: array<CompositeMaterial>;

@vertex
fn composite_vertex(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    let uv = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    return vec4<f32>(uv * 2.0 - 1.0, 0.0, 1.0);
}

// What a fragment shows.
const SHOWS_NOTHING: u32 = 0u;
// A hit, lit (or unlit) by its material.
const SHOWS_SURFACE: u32 = 1u;
// A debug view's colour at the hit's depth (or, flags, at the near plane).
const SHOWS_DEBUG: u32 = 2u;

struct CompositePixel {
    shows: u32,
    // A traced hit (SHOWS_SURFACE, or a debug view's colour over one), and
    // its object's entry in the view.
    hit: bool,
    slot: u32,
    // The hit, world space, and its normal facing the eye.
    position: vec3<f32>,
    normal: vec3<f32>,
    // Reverse-Z depth, as the view's meshes write it.
    depth: f32,
    material: CompositeMaterial,
    // The debug view's colour; over a lit surface, how much of it (flags).
    debug_color: vec3<f32>,
    debug_mix: f32,
}

fn heat(x: f32) -> vec3<f32> {
    return clamp(vec3<f32>(4.0 * x - 2.0, 2.0 - abs(4.0 * x - 2.0), 2.0 - 4.0 * x), vec3<f32>(0.0), vec3<f32>(1.0));
}

// The traced pixel under the fragment at `frag_xy` (target pixels).
fn composite_pixel(frag_xy: vec2<f32>) -> CompositePixel {
    var out: CompositePixel;
    out.shows = SHOWS_NOTHING;
    out.hit = false;
    // The draw covers the target; the view's pixels are its viewport's.
    let target_px = vec2<i32>(frag_xy) - vec2<i32>(u.origin);
    if (any(target_px < vec2<i32>(0)) || any(vec2<u32>(target_px) >= u.size)) {
        return out;
    }
    let px = vec2<u32>(target_px);
    let i = px.y * u.size.x + px.x;
    let owner = owners[i];
    // No object traced this pixel this frame.
    if (owner.x != u.stamp) {
        return out;
    }
    let info = infos[i];
    let outcome = info.x & 0xffu;
    let debug = u.flags >> DEBUG_SHIFT;
    if (outcome != OUTCOME_HIT) {
        // Flagged pixels show in the Flags view, at the near plane.
        if (debug == DEBUG_FLAGS && (outcome == OUTCOME_FOLD_OVER || outcome == OUTCOME_BUDGET_EXHAUSTED)) {
            out.shows = SHOWS_DEBUG;
            out.debug_color = select(vec3<f32>(0.1, 0.2, 1.0), vec3<f32>(1.0, 0.1, 0.1), outcome == OUTCOME_FOLD_OVER);
            out.debug_mix = 1.0;
            out.depth = 1.0;
        }
        return out;
    }
    let hit = hits[i];
    if (!(hit.x >= 0.0 && hit.x < 3.0e38)) {
        return out;
    }
    let view = view_space_ray(px, u.size, u.view_from_clip, u.orthographic != 0u);
    let dir = view_to_world(view.dir, u.right, u.up, u.forward);
    out.position = u.eye + view_to_world(view.origin, u.right, u.up, u.forward) + dir * hit.x;
    let clip = u.clip_from_world * vec4<f32>(out.position, 1.0);
    out.depth = clamp(clip.z / clip.w, 0.0, 1.0);
    // Normals face the camera (a ray can end on a back-facing hit at silhouettes).
    out.normal = select(hit.yzw, -hit.yzw, dot(hit.yzw, dir) > 0.0);
    out.material = materials[owner.y];
    out.slot = owner.y;
    out.hit = true;
    out.shows = SHOWS_SURFACE;
    if (debug == DEBUG_NORMALS) {
        out.shows = SHOWS_DEBUG;
        out.debug_color = hit.yzw * 0.5 + vec3<f32>(0.5);
        out.debug_mix = 1.0;
    } else if (debug == DEBUG_STEPS) {
        out.shows = SHOWS_DEBUG;
        out.debug_color = heat(f32(info.y) / max(u.max_steps, 1.0));
        out.debug_mix = 1.0;
    } else if (debug == DEBUG_FLAGS && (info.x & INFO_FORCED_BIT) != 0u) {
        // NLST stepped across a jump in J here: orange over the lit colour.
        out.debug_color = vec3<f32>(1.0, 0.55, 0.0);
        out.debug_mix = 0.75;
    }
    return out;
}
