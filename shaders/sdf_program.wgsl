// The SDF program interpreter: mirrors crates/nlst/src/sdf/eval.rs. It reads
// each instruction's operands from the constant pool (a primitive's seven
// parameter slots even where it has fewer: the extra values are not used).
// The plugin replaces this module by the program written out as straight-line
// code (nlst::SdfProgram::specialised_wgsl) once that shader is compiled.

// The program's constant pool: the object's buffer.
fn sdf_c(i: u32) -> f32 {
    return floats[object_layout.sdf_consts + i];
}

fn sdf_v(i: u32) -> vec3<f32> {
    return load_vec3(object_layout.sdf_consts + i);
}

fn sdf_distance(p: vec3<f32>) -> f32 {
    var stack: array<f32, SDF_MAX_STACK>;
    var top = 0u;
    for (var i = 0u; i < object_layout.sdf_code_len; i++) {
        let word = words[object_layout.sdf_code + i];
        let op = word & 0xffu;
        let o = word >> 8u;
        // The split into primitives, unary and binary operations is generated
        // from the opcode table (nlst::sdf::wgsl_definitions).
        let pops = sdf_op_pops(op);
        if (pops == 0u) {
            let m = mat3x3<f32>(sdf_v(o), sdf_v(o + 3u), sdf_v(o + 6u));
            let a = o + SDF_PRIMITIVE_HEADER_LEN;
            let x = vec4<f32>(sdf_v(a), sdf_c(a + 3u));
            let d = sdf_primitive_value(op, p, m, sdf_v(o + 9u), sdf_c(o + 12u), x, sdf_v(a + 4u));
            stack[min(top, SDF_MAX_STACK - 1u)] = d;
            top = min(top + 1u, SDF_MAX_STACK);
        } else if (pops == 1u) {
            stack[max(top, 1u) - 1u] = sdf_unary(op, stack[max(top, 1u) - 1u], sdf_c(o));
        } else if (pops == 2u) {
            // Validated programs never underflow.
            let t = max(top, 2u);
            stack[t - 2u] = sdf_binary(op, stack[t - 2u], stack[t - 1u], sdf_c(o));
            top = t - 1u;
        } else {
            // Never identity: the pixel is flagged (trace.wgsl `end_pixel`).
            unknown_encoding = true;
        }
    }
    return stack[0];
}
