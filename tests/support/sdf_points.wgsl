// Differential tests (tests/every_op.rs): the object's SDF value and gradient
// at points, by the very functions the tracers call. `deformed` holds n inputs
// (xyz, the gradient step in w), then per point its output (f, ∇f).
@compute @workgroup_size(64)
fn sdf_points(@builtin(global_invocation_id) id: vec3<u32>) {
    let n = arrayLength(&deformed) / 2u;
    if (id.x >= n) {
        return;
    }
    let q = deformed[id.x];
    deformed[n + id.x] = vec4<f32>(sdf_distance(q.xyz), sdf_gradient(q.xyz, q.w));
}
