// The deformation stack interpreter: D and J of an object's layers, first
// layer first (crates/nlst/src/deform/stack.rs), each layer's kind and floats
// read from its header. A specialised tracer replaces this module with the
// stack written out (nlst::gpu::specialised_stack_wgsl): the same layer
// functions called in the same order, without the loop and the switch.

// Pipelines for objects without some kinds of layer leave their cases out
// (shader defs NLST_NO_<KIND>): the code of a layer kind an object does not
// have costs lavapipe time even when it never runs.
fn deform_layer(kind: u32, x: vec3<f32>, o: u32) -> Deformed {
    switch kind {
#ifndef NLST_NO_KELVINLET
        case DEFORM_KELVINLET: { return kelvinlet_layer(x, o); }
#endif
#ifndef NLST_NO_SKIN
        case DEFORM_SKIN: { return skin_layer(x, o); }
#endif
#ifndef NLST_NO_LATTICE
        case DEFORM_LATTICE: { return lattice_layer(x, o); }
#endif
#ifndef NLST_NO_TWIST
        case DEFORM_TWIST: { return twist_layer(x, o); }
#endif
#ifndef NLST_NO_BEND
        case DEFORM_BEND: { return bend_layer(x, o); }
#endif
#ifndef NLST_NO_AFFINE
        case DEFORM_AFFINE: { return affine_layer(x, o); }
#endif
        default: {
            // Never identity: the pixel is flagged (trace.wgsl `end_pixel`).
            unknown_encoding = true;
            return Deformed(x, IDENTITY3);
        }
    }
}

// D(x̂) and J(x̂) of the whole stack, first layer first (stack.rs).
fn deform(x: vec3<f32>) -> Deformed {
    var d = Deformed(x, IDENTITY3);
    for (var i = 0u; i < object_layout.deform_layer_count; i++) {
        let h = object_layout.deform_layers + 2u * i;
        let l = deform_layer(words[h], d.p, words[h + 1u]);
        d = Deformed(l.p, l.j * d.j);
    }
    return d;
}
