// Composite: turns the view's traced pixels (every SDF object's, nearest
// first) into colour and depth in the view's main pass, in one fullscreen draw, depth-tested against Bevy's meshes (reverse-Z, GreaterEqual),
// lit by the scene's lights the way StandardMaterial is (GGX specular, Lambert
// diffuse, exposure).

struct CompositeLight {
    // xyz: direction towards the light (w = 0) or position (w = 1).
    vector: vec4<f32>,
    // rgb: colour × illuminance (lux) or × intensity / 4π (candela); w: range.
    color: vec4<f32>,
}

struct CompositeUniform {
    clip_from_world: mat4x4<f32>,
    // The inverse projection: rays as the trace formed them (view_ray.wgsl).
    view_from_clip: mat4x4<f32>,
    eye: vec3<f32>,
    exposure: f32,
    forward: vec3<f32>,
    orthographic: u32,
    right: vec3<f32>,
    max_steps: f32,
    up: vec3<f32>,
    _pad0: u32,
    ambient: vec4<f32>,
    // The view's size, and its viewport's origin in the target.
    size: vec2<u32>,
    origin: vec2<u32>,
    light_count: u32,
    flags: u32,
    stamp: u32,
    _pad1: u32,
    lights: array<CompositeLight, 8>,
}

// An object's material (SdfMaterial), by its slot in the view.
struct CompositeMaterial {
    base_color: vec4<f32>,
    emissive: vec4<f32>,
    // roughness, metallic, unlit (1 or 0), unused.
    params: vec4<f32>,
}

const DEBUG_SHIFT: u32 = 8u;
const DEBUG_NORMALS: u32 = 1u;
const DEBUG_STEPS: u32 = 2u;
const DEBUG_FLAGS: u32 = 3u;

@group(0) @binding(0) var<uniform> u: CompositeUniform;
@group(0) @binding(1) var<storage, read> hits: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> infos: array<vec4<u32>>;
@group(0) @binding(3) var<storage, read> owners: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read> materials: array<CompositeMaterial>;
// Bindings 5 and 6 (Bevy's tonemapping LUT and its sampler) and 7 (Bevy's view
// uniform) are read in LDR views only: composite_output.wgsl.

@vertex
fn composite_vertex(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    let uv = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    return vec4<f32>(uv * 2.0 - 1.0, 0.0, 1.0);
}

struct FragmentOut {
    @location(0) color: vec4<f32>,
    @builtin(frag_depth) depth: f32,
}

const PI: f32 = 3.14159265;

fn ggx_specular(n: vec3<f32>, v: vec3<f32>, l: vec3<f32>, roughness: f32, f0: vec3<f32>) -> vec3<f32> {
    let h = normalize(l + v);
    let a = roughness * roughness;
    let a2 = a * a;
    let nh = max(dot(n, h), 0.0);
    let nv = max(dot(n, v), 1e-4);
    let nl = max(dot(n, l), 0.0);
    let d = a2 / (PI * (nh * nh * (a2 - 1.0) + 1.0) * (nh * nh * (a2 - 1.0) + 1.0));
    let vis = 0.5 / (nl * sqrt(nv * nv * (1.0 - a2) + a2) + nv * sqrt(nl * nl * (1.0 - a2) + a2) + 1e-5);
    let f = f0 + (vec3<f32>(1.0) - f0) * pow(1.0 - max(dot(v, h), 0.0), 5.0);
    return d * vis * f;
}

// Karis' analytic fit of the split-sum environment BRDF, as StandardMaterial
// uses for ambient light: the (scale, bias) applied to a reflectance at
// perceptual roughness `r` and view angle cosine `nv`.
fn env_brdf_scale_bias(r: f32, nv: f32) -> vec2<f32> {
    let c = vec4<f32>(-1.0, -0.0275, -0.572, 0.022) * r + vec4<f32>(1.0, 0.0425, 1.04, -0.04);
    let a = min(c.x * c.x, exp2(-9.28 * nv)) * c.x + c.y;
    return vec2<f32>(-1.04, 1.04) * a + c.zw;
}

// Ambient light reflected by the diffuse and specular lobes (StandardMaterial's
// `ambient_light`, no occlusion): reflectances below 0.02 get no specular.
fn ambient(nv: f32, diffuse_color: vec3<f32>, f0: vec3<f32>, r: f32) -> vec3<f32> {
    let d = env_brdf_scale_bias(1.0, nv);
    let s = env_brdf_scale_bias(r, nv);
    let specular_occlusion = clamp(dot(f0, vec3<f32>(50.0 * 0.33)), 0.0, 1.0);
    return (diffuse_color * d.x + d.y + (f0 * s.x + s.y) * specular_occlusion) * u.ambient.rgb;
}

// `v`: the unit direction from the surface back along the ray.
fn shade(p: vec3<f32>, v: vec3<f32>, n_in: vec3<f32>, m: CompositeMaterial) -> vec3<f32> {
    let base = m.base_color.rgb;
    if (m.params.z > 0.5) {
        return base;
    }
    // Normals face the camera (a ray can end on a back-facing hit at silhouettes).
    let n = select(n_in, -n_in, dot(n_in, v) < 0.0);
    let roughness = clamp(m.params.x, 0.089, 1.0);
    let metallic = m.params.y;
    let f0 = mix(vec3<f32>(0.04), base, metallic);
    let diffuse = base * (1.0 - metallic) / PI;
    var color = ambient(max(dot(n, v), 1e-4), base * (1.0 - metallic), f0, roughness);
    for (var i = 0u; i < min(u.light_count, 8u); i++) {
        let light = u.lights[i];
        var l = light.vector.xyz;
        var radiance = light.color.rgb;
        if (light.vector.w > 0.5) {
            let to_light = light.vector.xyz - p;
            let d2 = max(dot(to_light, to_light), 1e-4);
            l = to_light / sqrt(d2);
            let falloff = clamp(1.0 - (d2 * d2) / pow(light.color.w, 4.0), 0.0, 1.0);
            radiance = radiance * falloff * falloff / d2;
        }
        let nl = max(dot(n, l), 0.0);
        color += (diffuse + ggx_specular(n, v, l, roughness, f0)) * radiance * nl;
    }
    return color * u.exposure + m.emissive.rgb;
}

fn heat(x: f32) -> vec3<f32> {
    return clamp(vec3<f32>(4.0 * x - 2.0, 2.0 - abs(4.0 * x - 2.0), 2.0 - 4.0 * x), vec3<f32>(0.0), vec3<f32>(1.0));
}

@fragment
fn composite_fragment(@builtin(position) position: vec4<f32>) -> FragmentOut {
    // The draw covers the target; the view's pixels are its viewport's.
    let target_px = vec2<i32>(position.xy) - vec2<i32>(u.origin);
    if (any(target_px < vec2<i32>(0)) || any(vec2<u32>(target_px) >= u.size)) {
        discard;
    }
    let px = vec2<u32>(target_px);
    let i = px.y * u.size.x + px.x;
    let owner = owners[i];
    // No object traced this pixel this frame.
    if (owner.x != u.stamp) {
        discard;
    }
    let info = infos[i];
    let outcome = info.x & 0xffu;
    let debug = u.flags >> DEBUG_SHIFT;
    var out: FragmentOut;
    if (outcome != OUTCOME_HIT) {
        // Flagged pixels show in the Flags view, at the near plane.
        if (debug == DEBUG_FLAGS && (outcome == OUTCOME_FOLD_OVER || outcome == OUTCOME_BUDGET_EXHAUSTED)) {
            let flag = select(vec3<f32>(0.1, 0.2, 1.0), vec3<f32>(1.0, 0.1, 0.1), outcome == OUTCOME_FOLD_OVER);
            out.color = vec4<f32>(to_display(flag, position.xy), 1.0);
            out.depth = 1.0;
            return out;
        }
        discard;
    }
    let hit = hits[i];
    if (!(hit.x >= 0.0 && hit.x < 3.0e38)) {
        discard;
    }
    let view = view_space_ray(px, u.size, u.view_from_clip, u.orthographic != 0u);
    let dir = view_to_world(view.dir, u.right, u.up, u.forward);
    let p = u.eye + view_to_world(view.origin, u.right, u.up, u.forward) + dir * hit.x;
    let clip = u.clip_from_world * vec4<f32>(p, 1.0);
    out.depth = clamp(clip.z / clip.w, 0.0, 1.0);
    var color = shade(p, -dir, hit.yzw, materials[owner.y]);
    if (debug == DEBUG_NORMALS) {
        color = hit.yzw * 0.5 + vec3<f32>(0.5);
    } else if (debug == DEBUG_STEPS) {
        color = heat(f32(info.y) / max(u.max_steps, 1.0));
    } else if (debug == DEBUG_FLAGS && (info.x & INFO_FORCED_BIT) != 0u) {
        // NLST stepped across a jump in J here: orange over the lit colour.
        color = mix(color, vec3<f32>(1.0, 0.55, 0.0), 0.75);
    }
    out.color = vec4<f32>(to_display(color, position.xy), 1.0);
    return out;
}
