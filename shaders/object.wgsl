// One traced object's data (see nlst::gpu::GpuObject): all integers in `words`,
// all floats in `floats`, and where each part starts in `object_layout`. The
// deformed hull (vertices, then BVH boxes) is what hull_update.wgsl computes
// from them whenever the deformation changes.
@group(0) @binding(0) var<storage, read> words: array<u32>;
@group(0) @binding(1) var<storage, read> floats: array<f32>;
@group(0) @binding(2) var<uniform> object_layout: GpuLayout;
@group(0) @binding(3) var<storage, read_write> deformed: array<vec4<f32>>;
// The deformer stack's floats, `i` counted from the stack's first. Where
// they fit (shader def NLST_LAYERS_UNIFORM, nlst::gpu::LAYER_UNIFORM_FLOATS)
// from a uniform buffer: lavapipe reads a storage buffer inside a loop one
// invocation at a time, a uniform buffer as one gather (docs/design.md,
// "Where lavapipe spends its time"); else from the object's floats.
// The deformation's motion (NLST_LAYERS_PREVIOUS, deformation_motion.wgsl)
// reads the previous frame's floats of the stack instead.
#ifdef NLST_LAYERS_PREVIOUS
@group(0) @binding(4) var<storage, read> previous_layers: array<f32>;

fn layer_float(i: u32) -> f32 {
    return previous_layers[i];
}
#else
#ifdef NLST_LAYERS_UNIFORM
@group(0) @binding(4) var<uniform> layer_uniform: array<vec4<f32>, LAYER_UNIFORM_VEC4S>;

fn layer_float(i: u32) -> f32 {
    return layer_uniform[i >> 2u][i & 3u];
}
#else
fn layer_float(i: u32) -> f32 {
    return floats[object_layout.deform_floats + i];
}
#endif
#endif

fn layer_vec3(i: u32) -> vec3<f32> {
    return vec3<f32>(layer_float(i), layer_float(i + 1u), layer_float(i + 2u));
}

fn layer_mat3(i: u32) -> mat3x3<f32> {
    return mat3x3<f32>(layer_vec3(i), layer_vec3(i + 3u), layer_vec3(i + 6u));
}

// Set where an instruction or deformer layer has a kind this shader does not
// know (a corrupt or newer encoding): the pixel is flagged, never drawn as if
// the layer were the identity.
var<private> unknown_encoding: bool;

fn load_vec3(i: u32) -> vec3<f32> {
    return vec3<f32>(floats[i], floats[i + 1u], floats[i + 2u]);
}

fn load_mat3(i: u32) -> mat3x3<f32> {
    return mat3x3<f32>(load_vec3(i), load_vec3(i + 3u), load_vec3(i + 6u));
}

fn outer3(a: vec3<f32>, b: vec3<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(a * b.x, a * b.y, a * b.z);
}

const IDENTITY3: mat3x3<f32> = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));

// Solves m x = b by the adjugate; `ok` is false where m is (nearly) singular.
struct Solved {
    x: vec3<f32>,
    ok: bool,
}

fn solve3(m: mat3x3<f32>, b: vec3<f32>) -> Solved {
    return cramer_solve(cramer3(m), b);
}

// solve3's factors of m (Cramer's rule), for solving with several right-hand
// sides: the same operations, so the same bits as solve3.
struct Cramer3 {
    c0: vec3<f32>,
    c1: vec3<f32>,
    c2: vec3<f32>,
    det: f32,
    // 1/det: each solve multiplies, one division per factoring, not three
    // per solve.
    inv_det: f32,
    ok: bool,
}

fn cramer3(m: mat3x3<f32>) -> Cramer3 {
    let det = determinant(m);
    // ‖m‖_F² (math.rs `solve`'s scale).
    let n = dot(m[0], m[0]) + dot(m[1], m[1]) + dot(m[2], m[2]);
    let ok = abs(det) > 1e-7 * n * sqrt(n);
    return Cramer3(cross(m[1], m[2]), cross(m[2], m[0]), cross(m[0], m[1]), det, 1.0 / det, ok);
}

fn cramer_solve(c: Cramer3, b: vec3<f32>) -> Solved {
    if (!c.ok) {
        return Solved(vec3<f32>(0.0), false);
    }
    return Solved(vec3<f32>(dot(c.c0, b), dot(c.c1, b), dot(c.c2, b)) * c.inv_det, true);
}
