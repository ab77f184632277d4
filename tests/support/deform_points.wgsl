// Differential tests (tests/every_op.rs): the object's deformer stack at
// points, by the function the tracers call. `deformed` holds n inputs (xyz),
// then per point four outputs: D(x), and J's three columns.
@compute @workgroup_size(64)
fn deform_points(@builtin(global_invocation_id) id: vec3<u32>) {
    let n = arrayLength(&deformed) / 5u;
    if (id.x >= n) {
        return;
    }
    let d = deform(deformed[id.x].xyz);
    let o = n + 4u * id.x;
    deformed[o] = vec4<f32>(d.p, 0.0);
    deformed[o + 1u] = vec4<f32>(d.j[0], 0.0);
    deformed[o + 2u] = vec4<f32>(d.j[1], 0.0);
    deformed[o + 3u] = vec4<f32>(d.j[2], 0.0);
}
