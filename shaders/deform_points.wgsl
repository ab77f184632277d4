// The deformation stack on a list of points (the hull's rest vertices), for
// measuring a GPU hull update against the CPU one: out[i] = D(rest[i]).

@group(1) @binding(0) var<storage, read_write> deformed: array<vec4<f32>>;

@compute @workgroup_size(64, 1, 1)
fn deform_points(@builtin(global_invocation_id) id: vec3<u32>) {
    let count = arrayLength(&deformed);
    if (id.x >= count) {
        return;
    }
    let d = deform(load_vec3(object_layout.hull_rest + 3u * id.x));
    deformed[id.x] = vec4<f32>(d.p, determinant(d.j));
}
