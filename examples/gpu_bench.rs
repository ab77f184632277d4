//! The GPU half of `nlst bench`: the core's benchmark scenes drawn through the
//! plugin with every GPU method (NLST, undeformed,
//! inverse mapping, reduced steps at several factors), timed by GPU timestamp
//! queries (Bevy's `RenderDiagnosticsPlugin`, span `render/nlst/elapsed_gpu`:
//! tracing and compositing of the object), at 512×512 and 1920×1080.
//!
//! ```sh
//! cargo run --release --example gpu_bench -- --out out/bench            # all scenes, all knobs
//! cargo run --release --example gpu_bench -- --out out/bench --quick    # one scene, default knobs
//! ```
//!
//! Writes `DIR/gpu.csv`: `gpu_ms` from the timestamps, `frame_ms` the wall
//! time of the whole frame. On lavapipe (no GPU) the "GPU" is the CPU running
//! the shaders, and its timestamps do not bracket compute dispatches (llvmpipe
//! resolves them in its rasteriser), so there `gpu_ms` is not the trace time:
//! read `frame_ms`, a CPU time. `--sizes 512x512` and `--methods nlst,inverse`
//! narrow the sweep.

#[path = "support/args.rs"]
#[allow(dead_code)]
mod args;

use std::time::{Duration, Instant};

use bevy::camera::RenderTarget;
use bevy::diagnostic::{DiagnosticPath, DiagnosticsStore};
use bevy::prelude::*;
use bevy::render::RenderPlugin;
use bevy::render::diagnostic::RenderDiagnosticsPlugin;
use bevy::render::render_resource::{TextureFormat, WgpuFeatures};
use bevy::render::renderer::RenderAdapterInfo;
use bevy::render::settings::{RenderCreation, WgpuSettings};
use bevy::time::TimeUpdateStrategy;
use bevy_nlst::prelude::*;
use nlst::bench::median;

/// Frames rendered before timing (pipelines, hulls, buffers settle; timestamps
/// arrive a frame or two late).
const WARMUP: usize = 4;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let quick = args::flag(&args, "--quick");
    let out = args::out_dir(&args, "out/bench");
    let frames = args::number(&args, "--frames", 5).max(1);
    let scenes: &[&str] = if quick {
        &["twisted_bar"]
    } else {
        &["twisted_bar", "grabbed_sphere", "lbs_chain", "layered_stack", "pinched_torus", "ffd_box"]
    };
    // NLST's predictor–corrector has no knob: its points are pulled back onto
    // the ray at every substep.
    let mut variants: Vec<(NlstMethod, &str, f32)> = vec![(NlstMethod::Nlst, "", 0.0)];
    variants.extend([
        (NlstMethod::Undeformed, "", 0.0),
        (NlstMethod::Inverse, "", 0.0),
        (NlstMethod::Reduced, "0.5", 0.5),
    ]);
    if !quick {
        variants.extend([(NlstMethod::Reduced, "0.25", 0.25), (NlstMethod::Reduced, "0.1", 0.1)]);
    }
    // `--methods nlst,inverse`: only those.
    if let Some(methods) = args::names(&args, "--methods", &["nlst", "undeformed", "inverse", "reduced"]) {
        variants.retain(|&(method, _, _)| methods.iter().any(|m| m == method_name(method)));
    }
    // `--sizes 512x512,1920x1080` (the default).
    let sizes: Vec<(u32, u32)> = args
        .iter()
        .position(|a| a == "--sizes")
        .and_then(|i| args.get(i + 1))
        .map_or("512x512,1920x1080", |s| s.as_str())
        .split(',')
        .filter_map(|s| {
            let (w, h) = s.split_once('x')?;
            Some((w.parse().ok()?, h.parse().ok()?))
        })
        .collect();

    let path = out.join("gpu.csv");
    let mut csv = String::from("scene,method,knob,width,height,gpu_ms,frame_ms,adapter\n");
    for &name in scenes {
        for &(width, height) in &sizes {
            let mut bench = Bench::new(name, width, height);
            for &(method, knob, value) in &variants {
                let (gpu_ms, frame_ms) = bench.measure(method, value, frames);
                let method_name = method_name(method);
                let gpu = gpu_ms.map_or("".to_string(), |v| format!("{v:.3}"));
                println!(
                    "{name} {width}x{height} {method_name} {knob}: GPU {gpu} ms, frame {frame_ms:.1} ms ({})",
                    bench.adapter
                );
                csv += &format!("{name},{method_name},{knob},{width},{height},{gpu},{frame_ms:.2},{}\n", bench.adapter);
                std::fs::write(&path, &csv).expect("write gpu.csv");
            }
        }
    }
    println!("wrote {}", path.display());
}

fn method_name(method: NlstMethod) -> &'static str {
    match method {
        NlstMethod::Nlst => "nlst",
        NlstMethod::Undeformed => "undeformed",
        NlstMethod::Inverse => "inverse",
        NlstMethod::Reduced => "reduced",
    }
}

struct Bench {
    app: App,
    adapter: String,
}

impl Bench {
    /// A headless app with timestamp queries on, the scene's object and camera.
    fn new(name: &str, width: u32, height: u32) -> Self {
        let file = format!("{}/crates/nlst/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR"));
        let scene = nlst::scene::Scene::load(&file).unwrap_or_else(|e| panic!("{e}"));
        let wgpu = WgpuSettings {
            features: WgpuFeatures::TIMESTAMP_QUERY | WgpuFeatures::TIMESTAMP_QUERY_INSIDE_ENCODERS,
            ..default()
        };
        let render = RenderPlugin {
            render_creation: RenderCreation::Automatic(Box::new(wgpu)),
            synchronous_pipeline_compilation: true,
            ..default()
        };
        let mut app = App::new();
        app.add_plugins(bevy_nlst::headless::headless_default_plugins().disable::<bevy::log::LogPlugin>().set(render))
            .add_plugins((NlstPlugin, RenderDiagnosticsPlugin))
            .insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_millis(16)));
        app.finish();
        app.cleanup();

        let target = Image::new_target_texture(width, height, TextureFormat::Rgba8UnormSrgb, None);
        let image = app.world_mut().resource_mut::<Assets<Image>>().add(target);
        let cam = &scene.camera;
        let (eye, look) = (cam.eye.as_vec3(), cam.target.as_vec3());
        app.world_mut().spawn((
            Camera3d::default(),
            Projection::Perspective(PerspectiveProjection {
                fov: (cam.fov_y_degrees as f32).to_radians(),
                ..default()
            }),
            RenderTarget::Image(image.into()),
            Transform::from_translation(eye).looking_at(look, cam.up.as_vec3()),
        ));
        app.world_mut()
            .spawn((DirectionalLight::default(), Transform::from_xyz(1.0, 2.0, 1.5).looking_at(Vec3::ZERO, Vec3::Y)));
        let sdf =
            app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(scene.shape.clone()).expect("valid shape"));
        let shape = app.world_mut().spawn(SdfShape(sdf)).id();
        for (order, layer) in scene.deformations.layers.iter().enumerate() {
            app.world_mut().spawn((SdfDeformer::new(layer.clone(), order as i32), DeformerOf(shape)));
        }
        app.update();
        let adapter = app
            .world()
            .get_resource::<RenderAdapterInfo>()
            .or_else(|| app.get_sub_app(bevy::render::RenderApp)?.world().get_resource::<RenderAdapterInfo>())
            .map_or("unknown".to_string(), |info| format!("{} ({:?})", info.name, info.backend))
            .replace(',', ";");
        Bench { app, adapter }
    }

    /// Median GPU milliseconds of the SDF pass and median whole-frame wall time.
    fn measure(&mut self, method: NlstMethod, knob: f32, frames: usize) -> (Option<f64>, f64) {
        let mut settings = NlstSettings { method, ..default() };
        if method == NlstMethod::Reduced {
            settings.step_factor = knob;
        }
        self.app.insert_resource(settings);
        for _ in 0..WARMUP {
            self.app.update();
        }
        let path = DiagnosticPath::const_new("render/nlst/elapsed_gpu");
        let mut gpu = Vec::new();
        let mut wall = Vec::new();
        for _ in 0..frames.max(1) {
            let start = Instant::now();
            self.app.update();
            wall.push(start.elapsed().as_secs_f64() * 1e3);
            if let Some(v) = self
                .app
                .world()
                .resource::<DiagnosticsStore>()
                .get(&path)
                .and_then(|d| d.measurement())
                .map(|m| m.value)
            {
                gpu.push(v);
            }
        }
        ((!gpu.is_empty()).then(|| median(gpu)), median(wall))
    }
}
