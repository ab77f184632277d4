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
    // MSAA samples per pixel.
    samples: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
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
    // The pixel whose traced hit it shows: its own, or a fringe's
    // neighbour's (the deformation's motion is that hit's).
    source: u32,
    // The hit, world space, and its normal facing the eye.
    position: vec3<f32>,
    normal: vec3<f32>,
    // Reverse-Z depth, as the view's meshes write it.
    depth: f32,
    material: CompositeMaterial,
    // The debug view's colour; over a lit surface, how much of it (flags).
    debug_color: vec3<f32>,
    debug_mix: f32,
    // The MSAA samples it covers (all, but at silhouettes).
    mask: u32,
}

// The standard sample positions of 2, 4 and 8 samples (Vulkan's and
// Direct3D's), sample `i`'s, from the pixel's centre in pixels (y down).
fn sample_offset(count: u32, i: u32) -> vec2<f32> {
    var p = vec2<f32>(8.0);
    if (count == 2u) {
        p = select(vec2<f32>(4.0), vec2<f32>(12.0), i == 0u);
    } else if (count == 4u) {
        var four = array<vec2<f32>, 4>(vec2<f32>(6.0, 2.0), vec2<f32>(14.0, 6.0), vec2<f32>(2.0, 10.0), vec2<f32>(10.0, 14.0));
        p = four[i];
    } else if (count == 8u) {
        var eight = array<vec2<f32>, 8>(
            vec2<f32>(9.0, 5.0), vec2<f32>(7.0, 11.0), vec2<f32>(13.0, 9.0), vec2<f32>(5.0, 3.0),
            vec2<f32>(3.0, 13.0), vec2<f32>(1.0, 7.0), vec2<f32>(11.0, 15.0), vec2<f32>(15.0, 1.0),
        );
        p = eight[i];
    }
    return p / 16.0 - vec2<f32>(0.5);
}

// The samples inside a straight silhouette at signed distance `sigma` from
// the pixel's centre (pixels, positive outside), its outward normal `edge`
// in the image (docs/design.md, "Silhouettes").
fn silhouette_mask(sigma: f32, edge: vec2<f32>) -> u32 {
    var mask = 0u;
    for (var i = 0u; i < min(u.samples, 32u); i++) {
        if (dot(sample_offset(u.samples, i), edge) + sigma < 0.0) {
            mask |= 1u << i;
        }
    }
    return mask;
}

// A world normal as an outward direction in the image (pixels, y down);
// zero where it faces the camera (no silhouette).
fn image_edge(normal: vec3<f32>) -> vec2<f32> {
    let e = vec2<f32>(dot(normal, u.right), -dot(normal, u.up));
    return select(vec2<f32>(0.0), normalize(e), length(e) > 0.05);
}

// A neighbour of `px` in the view (`offset` one of the four), and whether
// this frame's trace stamped it.
struct Neighbour {
    index: u32,
    ok: bool,
}

fn neighbour(px: vec2<u32>, offset: vec2<i32>) -> Neighbour {
    let q = vec2<i32>(px) + offset;
    if (any(q < vec2<i32>(0)) || any(vec2<u32>(q) >= u.size)) {
        return Neighbour(0u, false);
    }
    let i = u32(q.y) * u.size.x + u32(q.x);
    return Neighbour(i, owners[i].x == u.stamp);
}

// The k-th of the four neighbours' offsets (right, left, down, up).
fn neighbour_offset(k: u32) -> vec2<i32> {
    let sign = select(1, -1, (k & 1u) != 0u);
    return select(vec2<i32>(0, sign), vec2<i32>(sign, 0), k < 2u);
}

// Pixel `px`'s ray in the world.
fn pixel_ray(px: vec2<u32>) -> ViewRay {
    return world_ray(px, u.size, u.view_from_clip, u.orthographic != 0u, u.eye, mat3x3<f32>(u.right, u.up, u.forward));
}

fn heat(x: f32) -> vec3<f32> {
    return clamp(vec3<f32>(4.0 * x - 2.0, 2.0 - abs(4.0 * x - 2.0), 2.0 - 4.0 * x), vec3<f32>(0.0), vec3<f32>(1.0));
}

// The traced pixel under the fragment at `frag_xy` (target pixels).
fn composite_pixel(frag_xy: vec2<f32>) -> CompositePixel {
    var out: CompositePixel;
    out.shows = SHOWS_NOTHING;
    out.hit = false;
    out.mask = 0xffffffffu;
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
    if (outcome == OUTCOME_MISS && (info.x & INFO_FRINGE_BIT) != 0u && u.samples > 1u && debug == 0u) {
        return fringe_pixel(px, i);
    }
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
    let ray = pixel_ray(px);
    out.position = ray.origin + ray.dir * hit.x;
    out.depth = clip_depth(u.clip_from_world, out.position);
    // Normals face the camera (a ray can end on a back-facing hit at silhouettes).
    out.normal = select(hit.yzw, -hit.yzw, dot(hit.yzw, ray.dir) > 0.0);
    out.material = materials[owner.y];
    out.slot = owner.y;
    out.source = i;
    out.hit = true;
    out.shows = SHOWS_SURFACE;
    if (u.samples > 1u && debug == 0u) {
        out.mask = inner_mask(px, out.normal, owner.y);
    }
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

// A hit beside a fringe: the silhouette lies between them, the fringe's
// distance from its own centre, so this one's is that less the step between
// them across the edge (its normal, `normal`, gives the edge's direction).
fn inner_mask(px: vec2<u32>, normal: vec3<f32>, slot: u32) -> u32 {
    let edge = image_edge(normal);
    if (all(edge == vec2<f32>(0.0))) {
        return 0xffffffffu;
    }
    var sigma = -3.4e38;
    for (var k = 0u; k < 4u; k++) {
        let o = neighbour_offset(k);
        let n = neighbour(px, o);
        // A fringe of the same object.
        if (n.ok && owners[n.index].y == slot
            && (infos[n.index].x & (0xffu | INFO_FRINGE_BIT)) == (OUTCOME_MISS | INFO_FRINGE_BIT)) {
            sigma = max(sigma, hits[n.index].y - abs(dot(vec2<f32>(o), edge)));
        }
    }
    if (sigma < -2.0) {
        return 0xffffffffu;
    }
    return silhouette_mask(min(sigma, 0.0), edge);
}

// A fringe (a miss within a pixel of the surface): the samples inside the
// silhouette, shaded with a neighbouring hit's normal and material at the
// ray's closest approach; nothing where no neighbour hit.
fn fringe_pixel(px: vec2<u32>, i: u32) -> CompositePixel {
    var out: CompositePixel;
    out.shows = SHOWS_NOTHING;
    out.hit = false;
    out.mask = 0u;
    for (var k = 0u; k < 4u; k++) {
        let n = neighbour(px, neighbour_offset(k));
        // A hit of the object that passed nearest.
        if (!n.ok || owners[n.index].y != owners[i].y || (infos[n.index].x & 0xffu) != OUTCOME_HIT) {
            continue;
        }
        let normal = hits[n.index].yzw;
        let edge = image_edge(normal);
        if (all(edge == vec2<f32>(0.0))) {
            continue;
        }
        out.mask = silhouette_mask(hits[i].y, edge);
        if (out.mask == 0u) {
            return out;
        }
        let ray = pixel_ray(px);
        out.position = ray.origin + ray.dir * hits[i].x;
        out.depth = clip_depth(u.clip_from_world, out.position);
        out.normal = normal;
        out.material = materials[owners[n.index].y];
        out.slot = owners[n.index].y;
        out.source = n.index;
        out.shows = SHOWS_SURFACE;
        return out;
    }
    return out;
}
