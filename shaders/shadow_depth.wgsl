// Shadow depth: the SDF objects traced from one of Bevy's shadow views (a
// directional light's cascade, a point light's cube face, a spot light) into
// its shadow map, in one fullscreen draw, depth-tested against the meshes'
// depth there (reverse Z, GreaterEqual). Receivers then sample the map as they
// sample any mesh's shadow (docs/design.md, "Shadows").

struct ShadowDepthUniform {
    clip_from_world: mat4x4<f32>,
    // The inverse projection: rays as the trace formed them (view_ray.wgsl).
    view_from_clip: mat4x4<f32>,
    // Where the trace's rays start: the view's eye; for an orthographic view
    // moved back behind the objects nearest the light.
    eye: vec3<f32>,
    orthographic: u32,
    forward: vec3<f32>,
    stamp: u32,
    right: vec3<f32>,
    _pad0: u32,
    up: vec3<f32>,
    _pad1: u32,
    size: vec2<u32>,
    _pad2: vec2<u32>,
}

@group(0) @binding(0) var<uniform> u: ShadowDepthUniform;
@group(0) @binding(1) var<storage, read> hits: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> infos: array<vec4<u32>>;
@group(0) @binding(3) var<storage, read> owners: array<vec2<u32>>;

@vertex
fn shadow_depth_vertex(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    let uv = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    return vec4<f32>(uv * 2.0 - 1.0, 0.0, 1.0);
}

@fragment
fn shadow_depth_fragment(@builtin(position) position: vec4<f32>) -> @builtin(frag_depth) f32 {
    let px = vec2<u32>(position.xy);
    if (any(px >= u.size)) {
        discard;
    }
    let i = px.y * u.size.x + px.x;
    // Traced this frame from this view, and a hit.
    if (owners[i].x != u.stamp || (infos[i].x & 0xffu) != OUTCOME_HIT) {
        discard;
    }
    let t = hits[i].x;
    if (!(t >= 0.0 && t < 3.0e38)) {
        discard;
    }
    let ray = world_ray(px, u.size, u.view_from_clip, u.orthographic != 0u, u.eye, mat3x3<f32>(u.right, u.up, u.forward));
    // Nearer than the near plane (a directional light's casters between it
    // and the light): on the near plane, as Bevy clamps the meshes' depth there.
    return clip_depth(u.clip_from_world, ray.origin + ray.dir * t);
}
