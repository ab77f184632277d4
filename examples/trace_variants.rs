//! Where the trace's GPU time goes: the same object timed with variants of the
//! tracing shader (interpreter or specialised program, hull walk or bounding
//! box), against the minimal hand-written tracer, on one device.
//!
//! ```sh
//! cargo run --example trace_variants -- [SIZE]
//! ```

#[path = "../tests/support/gpu.rs"]
#[allow(dead_code)]
mod gpu;

use std::time::Instant;

use bevy_nlst::shaders;
use nlst::deform::DeformStack;
use nlst::gpu::{GpuObject, GpuStack, GpuTraceParams, trace_method};
use nlst::scene::Scene;

fn main() {
    let size: u32 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(128);
    let load = |name: &str| {
        Scene::load(format!("{}/crates/nlst/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR")))
            .expect("scene")
            .prepare()
            .expect("prepared")
    };
    let minimal = format!("{}{}", nlst::gpu::wgsl_definitions_all(), include_str!("frame_budget/minimal.wgsl"));
    let probe = gpu::Gpu::new();
    println!("device: {}, {size}x{size}", probe.adapter);
    let mut plain = load("twisted_bar");
    plain.scene.deformations = DeformStack::default();
    plain.hull = plain.undeformed_hull.redeform(&DeformStack::default());
    let bar = load("twisted_bar");
    let sphere = load("grabbed_sphere");
    let lattice = load("ffd_box");
    // The minimal shader's shape, bounding radius and rounded box (half
    // extents and radius; the shape 0's).
    const BAR: [f64; 4] = [0.45, 1.4, 0.2, 0.05];
    for (case, scene, (shape, radius, rounded_box)) in [
        ("undeformed bar", &plain, (0.0, 1.5, BAR)),
        ("twisted bar", &bar, (0.0, 1.5, BAR)),
        ("grabbed sphere", &sphere, (1.0, 1.01, BAR)),
        ("lattice box", &lattice, (0.0, 1.1, [0.3, 1.0, 0.3, 0.08])),
    ] {
        let stack = &scene.scene.deformations;
        let object = GpuObject::encode(&scene.sdf, stack, &scene.hull).with_stack(&GpuStack::encode(stack));
        let params =
            GpuTraceParams::new(&scene.scene.camera, size, size, &scene.scene.trace, &scene.sdf, trace_method::NLST);
        let kinds = object.tracer_key();
        let mut variants = vec![
            ("interpreter", shaders::trace_shader_for_kinds(kinds)),
            ("specialised", shaders::specialised_trace_shader_for(&object).expect("valid")),
        ];
        if kinds == 0 {
            let walk = |s: String| s.replace("end_pixel(trace_rigid());", "end_pixel(trace_sphere());");
            variants.push(("interpreter, hull walk", walk(shaders::trace_shader_for_kinds(0))));
            variants.push(("specialised, hull walk", walk(shaders::specialised_trace_shader_for_kinds(&scene.sdf, 0))));
        }
        for (name, source) in variants {
            let start = Instant::now();
            let tracer = gpu::Gpu::with_trace_shader(source);
            let _ = tracer.trace(&object, &params);
            let compile = start.elapsed().as_secs_f64();
            let ms = tracer.time_trace(&object, &params, 3);
            println!("{case}: {name}: compile + first dispatch {compile:.1} s, trace {ms:.2} ms");
        }
        let [box_x, box_y, box_z, box_radius] = rounded_box;
        let constants = [
            ("shape", shape),
            ("bound_x", 0.0),
            ("bound_y", 0.0),
            ("bound_z", 0.0),
            ("bound_radius", radius),
            ("box_x", box_x),
            ("box_y", box_y),
            ("box_z", box_z),
            ("box_radius", box_radius),
        ];
        let ms = probe.time_shader(&minimal, &constants, &params, 3);
        println!("{case}: minimal shader {ms:.2} ms");
    }
}
