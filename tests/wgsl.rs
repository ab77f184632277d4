//! Every WGSL module parses and validates with naga (no GPU needed), each with
//! the modules it depends on.

use bevy_nlst::shaders::{
    MODULES, baseline_trace_shader, compose, composite_shader, hull_update_shader, rects_shader, shadow_depth_shader,
    trace_shader,
};

fn validate(source: &str) -> Result<naga::Module, String> {
    let module = naga::front::wgsl::parse_str(source).map_err(|e| e.emit_to_string(source))?;
    naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
        .validate(&module)
        .map_err(|e| e.emit_to_string(source))?;
    Ok(module)
}

#[test]
fn every_module_validates_with_its_dependencies() {
    for count in 0..=MODULES.len() {
        // sdf.wgsl's instructions read constants through the program module
        // (sdf_program.wgsl), which in turn calls them: they validate together.
        if MODULES.get(count.wrapping_sub(1)).is_some_and(|(name, _)| *name == "sdf") {
            continue;
        }
        let name = if count == 0 { "generated definitions" } else { MODULES[count - 1].0 };
        if let Err(e) = validate(&compose(count)) {
            panic!("{name}.wgsl does not validate:\n{e}");
        }
    }
}

#[test]
fn the_baseline_tracer_validates() {
    let module = validate(&baseline_trace_shader()).unwrap_or_else(|e| panic!("inverse.wgsl does not validate:\n{e}"));
    assert!(module.entry_points.iter().any(|e| e.name == "trace_main" && e.stage == naga::ShaderStage::Compute));
}

#[test]
fn the_hull_raster_validates_for_both_passes() {
    for next in [false, true] {
        let source = bevy_nlst::shaders::hull_raster_shader(next);
        let module = validate(&source).unwrap_or_else(|e| panic!("hull_raster.wgsl does not validate:\n{e}"));
        for (name, stage) in [
            ("raster_vertex", naga::ShaderStage::Vertex),
            ("raster_triangle", naga::ShaderStage::Fragment),
            ("raster_nearest_exit", naga::ShaderStage::Fragment),
        ] {
            assert!(module.entry_points.iter().any(|e| e.name == name && e.stage == stage), "{name}");
        }
        // The def picks what is drawn: the exits in the second pass.
        assert_eq!(source.contains("let drawn = !entry;"), next);
        assert_eq!(source.contains("let drawn = entry;"), !next);
    }
    let module = validate(&bevy_nlst::shaders::raster_list_shader())
        .unwrap_or_else(|e| panic!("raster_list.wgsl does not validate:\n{e}"));
    for name in ["list_covered_pixels", "list_dispatch"] {
        assert!(module.entry_points.iter().any(|e| e.name == name && e.stage == naga::ShaderStage::Compute), "{name}");
    }
}

#[test]
fn the_hull_update_and_the_rectangles_validate() {
    let module = validate(&hull_update_shader()).unwrap_or_else(|e| panic!("hull_update.wgsl does not validate:\n{e}"));
    for name in ["deform_vertices", "refit_chunks", "refit_nodes"] {
        assert!(module.entry_points.iter().any(|e| e.name == name), "{name}");
    }
    // The variant that reads the layer floats from the uniform buffer.
    let uniform = bevy_nlst::shaders::hull_update_shader_for(true);
    assert!(uniform.contains("var<uniform> layer_uniform") && !hull_update_shader().contains("layer_uniform["));
    validate(&uniform).unwrap_or_else(|e| panic!("hull_update.wgsl (layers uniform) does not validate:\n{e}"));
    let module = validate(&rects_shader()).unwrap_or_else(|e| panic!("rects.wgsl does not validate:\n{e}"));
    assert!(module.entry_points.iter().any(|e| e.name == "object_rects"));
    // One params buffer is a uniform at dynamic offsets and a storage array:
    // the struct's size must be the entry stride.
    let (_, ty) = module.types.iter().find(|(_, t)| t.name.as_deref() == Some("TraceParams")).unwrap();
    let naga::TypeInner::Struct { span, .. } = ty.inner else { panic!() };
    assert_eq!(span as u64, nlst::gpu::TRACE_PARAMS_BYTES);
}

#[test]
fn the_object_stats_pass_validates() {
    let module = validate(&bevy_nlst::shaders::object_stats_shader())
        .unwrap_or_else(|e| panic!("object_stats.wgsl does not validate:\n{e}"));
    assert!(
        module.entry_points.iter().any(|e| e.name == "count_object_pixels" && e.stage == naga::ShaderStage::Compute)
    );
    // One word per figure of `NlstObjectStats`, as the reader decodes them.
    assert!(
        bevy_nlst::shaders::OBJECT_STATS
            .contains(&format!("const OBJECT_STATS_WORDS: u32 = {}u;", bevy_nlst::render::OBJECT_STATS_WORDS))
    );
}

#[test]
fn the_deformation_motion_validates_and_reads_the_previous_floats() {
    let source = bevy_nlst::shaders::deformation_motion_shader();
    let module = validate(&source).unwrap_or_else(|e| panic!("deformation_motion.wgsl does not validate:\n{e}"));
    assert!(module.entry_points.iter().any(|e| e.name == "previous_points" && e.stage == naga::ShaderStage::Compute));
    // The stack reads the previous frame's floats, not this frame's.
    assert!(source.contains("return previous_layers[i]") && !source.contains("layer_uniform["));
    assert!(!source.contains("floats[object_layout.deform_floats + i]"));
}

#[test]
fn the_composite_validates_and_matches_its_rust_uniform() {
    // Its fragment entry point is Bevy's lighting (composite_lighting.wgsl,
    // Bevy's imports): the plugin's tests compile and render it.
    let module = validate(&composite_shader()).unwrap_or_else(|e| panic!("composite.wgsl does not validate:\n{e}"));
    assert!(module.entry_points.iter().any(|e| e.name == "composite_vertex" && e.stage == naga::ShaderStage::Vertex));
    assert!(module.functions.iter().any(|(_, f)| f.name.as_deref() == Some("composite_pixel")));
    let (_, ty) = module.types.iter().find(|(_, t)| t.name.as_deref() == Some("CompositeUniform")).unwrap();
    let naga::TypeInner::Struct { span, .. } = ty.inner else { panic!() };
    assert_eq!(span as u64, bevy_nlst::render::composite_uniform_size());
}

#[test]
fn the_shadow_depth_shader_validates_and_matches_its_rust_uniform() {
    let module =
        validate(&shadow_depth_shader()).unwrap_or_else(|e| panic!("shadow_depth.wgsl does not validate:\n{e}"));
    for (name, stage) in
        [("shadow_depth_vertex", naga::ShaderStage::Vertex), ("shadow_depth_fragment", naga::ShaderStage::Fragment)]
    {
        assert!(module.entry_points.iter().any(|e| e.name == name && e.stage == stage), "{name}");
    }
    let (_, ty) = module.types.iter().find(|(_, t)| t.name.as_deref() == Some("ShadowDepthUniform")).unwrap();
    let naga::TypeInner::Struct { span, .. } = ty.inner else { panic!() };
    assert_eq!(span as u64, bevy_nlst::render::shadow_depth_uniform_size());
}

#[test]
fn the_tracer_has_its_entry_point_and_the_rust_layouts() {
    let module = validate(&trace_shader()).unwrap();
    // The walking tracer, and the one for the rays the raster decides whole.
    for entry in ["trace_main", "trace_decided"] {
        assert!(
            module.entry_points.iter().any(|e| e.name == entry && e.stage == naga::ShaderStage::Compute),
            "{entry}"
        );
    }
    let size_of = |name: &str| {
        let (_, ty) =
            module.types.iter().find(|(_, t)| t.name.as_deref() == Some(name)).unwrap_or_else(|| panic!("{name}"));
        match ty.inner {
            naga::TypeInner::Struct { span, .. } => span as usize,
            _ => panic!("{name} is no struct"),
        }
    };
    // The uniforms the Rust side writes word by word have the sizes WGSL expects.
    assert_eq!(
        size_of("TraceParams"),
        4 * nlst::gpu::GpuTraceParams::new(
            &nlst::frame::Camera::look_at(nlst::glam::DVec3::Z, nlst::glam::DVec3::ZERO),
            1,
            1,
            &Default::default(),
            &nlst::sdf::SdfProgram::compile(&nlst::sdf::SdfNode::sphere(1.0)).unwrap(),
            0
        )
        .to_words()
        .len()
    );
    assert_eq!(size_of("GpuLayout"), 4 * nlst::gpu::GpuLayout::default().to_words().len());
    // Every field where the Rust packing puts it (one definition, gpu_struct!).
    let (_, ty) = module.types.iter().find(|(_, t)| t.name.as_deref() == Some("TraceParams")).unwrap();
    let naga::TypeInner::Struct { members, .. } = &ty.inner else { panic!() };
    let offsets = nlst::gpu::GpuTraceParams::field_offsets();
    assert!(offsets.len() > 20);
    for (name, words) in offsets {
        let member = members.iter().find(|m| m.name.as_deref() == Some(name)).unwrap_or_else(|| panic!("{name}"));
        assert_eq!(member.offset as usize, 4 * words, "TraceParams.{name}");
    }
}

/// Every test scene's program, written out, makes a tracer that validates and
/// still has its entry point: the generated `sdf_distance` fits the modules.
#[test]
fn every_specialised_tracer_validates() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/crates/nlst/scenes");
    let mut checked = 0;
    for entry in std::fs::read_dir(dir).expect("scenes") {
        let path = entry.expect("entry").path();
        if path.extension().is_none_or(|e| e != "ron") {
            continue;
        }
        let scene = nlst::scene::Scene::load(&path).expect("scene");
        let program = nlst::sdf::SdfProgram::compile(&scene.shape).expect("program");
        let source = bevy_nlst::shaders::specialised_trace_shader_for_kinds(&program, u32::MAX);
        assert!(
            !source.contains("var stack: array<f32, SDF_MAX_STACK>"),
            "{}: the interpreter is still in",
            path.display()
        );
        let module = validate(&source).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(module.entry_points.iter().any(|e| e.name == "trace_main"));
        // With its stack of layers written out too, as the plugin generates it.
        let prepared = scene.clone().prepare().expect("prepared");
        let object = nlst::gpu::GpuObject::encode(&prepared.sdf, &prepared.scene.deformations, &prepared.hull);
        let generated = nlst::gpu::specialised_stack_wgsl(&object.layer_structure()).expect("known kinds");
        // The layer floats read from the uniform buffer, and from storage.
        for key in [u32::MAX, !nlst::gpu::LAYERS_IN_UNIFORM_BIT] {
            let source = bevy_nlst::shaders::resolved_for_kinds(
                &bevy_nlst::shaders::specialised_trace_shader_from(&program.specialised_wgsl(), Some(&generated)),
                key,
            );
            assert!(!source.contains("fn deform_layer("), "{}: the stack interpreter is still in", path.display());
            let uniform = source.contains("var<uniform> layer_uniform");
            assert_eq!(uniform, key & nlst::gpu::LAYERS_IN_UNIFORM_BIT != 0, "{}", path.display());
            validate(&source)
                .unwrap_or_else(|e| panic!("{} (stack written out, uniform {uniform}): {e}", path.display()));
        }
        checked += 1;
    }
    assert!(checked >= 5, "only {checked} scenes");
}
