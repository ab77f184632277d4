// The simplest shader that draws an undeformed shape: one bounding sphere, the
// shape's distance written out by hand (no program, no interpreter, no hull),
// plain sphere tracing, a tetrahedron normal. The frame budget's baseline for
// the tracer's GPU time. Reads the tracer's camera uniform (TraceParams) and
// writes (t, normal) per pixel as the tracer does.

@group(0) @binding(0) var<uniform> params: TraceParams;
@group(0) @binding(1) var<storage, read_write> out_hit: array<vec4<f32>>;

// 0: a rounded box (the twisted bar's, or the lattice box's with the box_*
// constants), 1: the grabbed unit sphere, 2: the 16-bone snake (capsules,
// smooth union).
override shape: u32 = 0u;
override box_x: f32 = 0.45;
override box_y: f32 = 1.4;
override box_z: f32 = 0.2;
override box_radius: f32 = 0.05;
override bound_x: f32 = 0.0;
override bound_y: f32 = 0.0;
override bound_z: f32 = 0.0;
override bound_radius: f32 = 1.0;

fn rounded_box(p: vec3<f32>) -> f32 {
    let q = abs(p) - (vec3<f32>(box_x, box_y, box_z) - vec3<f32>(box_radius));
    return length(max(q, vec3<f32>(0.0))) + min(max(q.x, max(q.y, q.z)), 0.0) - box_radius;
}

fn snake(p: vec3<f32>) -> f32 {
    var d = 3.4e38;
    for (var j = 0; j < 16; j++) {
        let a = vec3<f32>(0.25 * f32(j), 0.0, 0.0);
        let h = clamp((p.x - a.x) / 0.25, 0.0, 1.0);
        let c = length(p - a - vec3<f32>(0.25 * h, 0.0, 0.0)) - 0.1;
        // Polynomial smooth minimum, blend 0.03.
        let k = 0.03;
        let m = max(k - abs(d - c), 0.0) / k;
        d = min(d, c) - m * m * k * 0.25;
    }
    return d;
}

fn distance(p: vec3<f32>) -> f32 {
    switch shape {
        case 1u: { return length(p) - 1.0; }
        case 2u: { return snake(p); }
        default: { return rounded_box(p); }
    }
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= params.size.x || id.y >= params.size.y) {
        return;
    }
    let w = f32(params.size.x);
    let h = f32(params.size.y);
    let u = ((f32(id.x) + 0.5) / w * 2.0 - 1.0) * params.tan_half_fov * params.aspect;
    let v = (1.0 - (f32(id.y) + 0.5) / h * 2.0) * params.tan_half_fov;
    let d = normalize(params.forward + params.right * u + params.up * v);
    let o = params.eye;
    var result = vec4<f32>(0.0);
    // The ray's interval inside the bounding sphere.
    let oc = o - vec3<f32>(bound_x, bound_y, bound_z);
    let b = dot(oc, d);
    let disc = b * b - (dot(oc, oc) - bound_radius * bound_radius);
    if (disc > 0.0) {
        let s = sqrt(disc);
        var t = max(-b - s, 0.0);
        let t_exit = -b + s;
        for (var i = 0u; i < params.max_steps && t <= t_exit; i++) {
            let p = o + d * t;
            let r = distance(p);
            if (r < params.hit_fraction * t * params.pixel_angle) {
                let e = params.gradient_step;
                let k0 = vec3<f32>(1.0, -1.0, -1.0);
                let k1 = vec3<f32>(-1.0, -1.0, 1.0);
                let k2 = vec3<f32>(-1.0, 1.0, -1.0);
                let k3 = vec3<f32>(1.0, 1.0, 1.0);
                let n = k0 * distance(p + k0 * e) + k1 * distance(p + k1 * e) + k2 * distance(p + k2 * e) + k3 * distance(p + k3 * e);
                result = vec4<f32>(t, normalize(n));
                break;
            }
            t += r;
        }
    }
    out_hit[id.y * params.size.x + id.x] = result;
}
