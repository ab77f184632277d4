//! What a frame costs: the plugin's CPU time for moving and animated objects,
//! against Bevy's own skinned meshes, and the trace's GPU time against the
//! simplest shader that draws the same undeformed shape.
//!
//! ```sh
//! cargo run --release --example frame_budget -- --out out/frame_budget          # full
//! cargo run --release --example frame_budget -- --out out/frame_budget --quick  # fewer frames and rounds, about a minute on lavapipe
//! cargo run --release --example frame_budget -- --out out/frame_budget --gpu-only  # the trace rows alone
//! cargo run --release --example frame_budget -- --out out/frame_budget --cpu-only  # the CPU rows alone
//! cargo run --release --example frame_budget -- --out out/frame_budget --cpu-only --cases settle_kelvinlet  # some of them
//! cargo run --release --example frame_budget -- --out out/frame_budget --gpu-only --size 1024  # on a GPU
//! ```
//!
//! `--repeats N` sets the least rounds per trace row, `--size N` the trace
//! rows' image (256²; `--quick` traces the same image, so that its ratios
//! are the full run's, with fewer frames and rounds). On a GPU each submission is timed
//! by timestamp queries around its work, on lavapipe by the wall clock
//! (`NLST_GPU_TIMING=wall` or `timestamps` chooses); the first line of the
//! GPU rows says which. `scripts/device_frame_budget.sh` runs the GPU rows
//! on a machine lent by the `device` tool.
//!
//! Prints a table and writes `DIR/frame_budget.csv`
//! (`case,objects,cpu_ms,gpu_ms,baseline,baseline_ms,ratio,device`):
//!
//! - `cpu_ms`: the plugin's systems per frame, main and render world
//!   ([`NlstDiagnostics::cpu_ms`]: skins, hull updates, extraction, buffers,
//!   command encoding), median over the measured frames.
//! - `rigid_move_shadows`: `rigid_move` with the directional light casting
//!   shadows: each object also traced into each of Bevy's four cascades
//!   that holds it (a row beyond the issue's).
//! - `stream_shapes`: `rigid_move_shapes`' 1,000 shapes, each frame one
//!   object despawned and one of a shape new to the scene spawned (a level
//!   streaming in its props): its hulls meshed, its program joining the
//!   render world's program arena.
//! - `settle_kelvinlet` and `resume_kelvinlet`: `animated_kelvinlet`'s 64
//!   objects, their effectors stopped until every object has settled
//!   (triangles chosen again for the pose it holds), then moved again: the
//!   plugin's CPU in the dearest frame of each (not a median).
//! - `spawn_kelvinlet`: 63 grabbed spheres of a shape already drawn, each
//!   with a Kelvinlet layer of its own, spawned in one frame: the plugin's
//!   CPU in the dearest frame until all are built and uploaded.
//! - `spawn_rigid`: the plugin's CPU to spawn 1,000 instances of a shape
//!   already on screen in one frame: that frame's hull update and the render
//!   world's frame that uploads them (they share the shape's hulls and GPU
//!   buffers).
//! - `animated_skin16` against `bevy_skinned_mesh`: the same 64 snakes (16
//!   joints, moved by the same system) as Bevy skinned meshes; `baseline_ms`
//!   is the whole frame's CPU time with them minus without them (Bevy's
//!   skinning has no diagnostics of its own), on a small target so that
//!   drawing costs little. The row `animated_skin16_frame` measures the SDF
//!   snakes the same way, for a like-for-like ratio; `animated_skin16_volume`
//!   the SDF snakes with their weights baked into a volume, as
//!   `SdfSkinWeights::from_mesh` bakes a glTF character's.
//! - `trace_*`: GPU time of one trace dispatch (whole image, the object on
//!   screen; the tracer specialised on the object's deformer kinds, as the
//!   plugin's pipelines are, and on the object's SDF program), each dispatch
//!   submitted alone and waited for, against `minimal_shader` (`minimal.wgsl`)
//!   timed the same way on the same device, the two in turn (the median of
//!   each over the rounds). The `*_interpreter` rows: the
//!   same with the generic SDF interpreter, which draws while an object's
//!   specialised tracer compiles. The `*_settled` rows: the bar and the
//!   sphere as the plugin draws them once they have held still for
//!   `SETTLE_FRAMES` (triangles chosen for that pose alone); the rows
//!   without it, as it draws them while they move (triangles chosen for any
//!   pose, `ChosenFor::AnyPose`). Each deformed hull's triangle count and the
//!   CPU time that chose them are printed beside the meshed hull's.
//! - `trace_*_walked`: each deformed row's pass with every start walked
//!   (the hull's BVH per pixel, as objects small on screen take it) instead
//!   of rasterised: which of the two measures cheaper on the device.
//! - `trace_nlst_lattice`: the `ffd_box` scene (a rounded box bent by a
//!   2×4×2 lattice), and `trace_nlst_skin16_volume`: the 16-joint snake
//!   with its weights baked into a volume (as `SdfSkinWeights::from_mesh`
//!   bakes a glTF character's), rows beyond the issue's, so that each kind
//!   of layer and weight the plugin draws is timed.

#[path = "../support/args.rs"]
#[allow(dead_code)]
mod args;
#[path = "../../tests/support/gpu.rs"]
#[allow(dead_code)]
mod gpu;
#[path = "../support/snake.rs"]
mod snake;

use std::io::Write;
use std::time::{Duration, Instant};

use bevy::camera::RenderTarget;
use bevy::core_pipeline::tonemapping::Tonemapping;
use bevy::mesh::skinning::SkinnedMeshInverseBindposes;
use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use bevy::time::TimeUpdateStrategy;
use bevy_nlst::prelude::*;
use bevy_nlst::shaders;
use nlst::bench::median;
use nlst::deform::DeformStack;
use nlst::glam::DVec3;
use nlst::gpu::{GpuObject, GpuStack, GpuTraceParams, trace_method};
use nlst::hull::{ChosenFor, DeformedHull};
use nlst::scene::Scene;

/// One line of the table and the CSV.
struct Row {
    case: &'static str,
    objects: usize,
    cpu_ms: Option<f64>,
    gpu_ms: Option<f64>,
    baseline: &'static str,
    baseline_ms: Option<f64>,
    device: String,
}

impl Row {
    fn ratio(&self) -> Option<f64> {
        Some(self.cpu_ms.or(self.gpu_ms)? / self.baseline_ms?)
    }

    /// The CSV's columns, in order.
    fn cells(&self) -> [String; 8] {
        [
            self.case.to_string(),
            self.objects.to_string(),
            cell(self.cpu_ms),
            cell(self.gpu_ms),
            self.baseline.to_string(),
            cell(self.baseline_ms),
            cell(self.ratio()),
            self.device.clone(),
        ]
    }
}

fn cell(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| format!("{v:.4}"))
}

/// A headless app with the plugin and a camera on a small image.
fn app(size: u32) -> App {
    app_lit(size, false)
}

/// [`app`], its directional light casting shadows where `shadows` (Bevy's
/// four cascades: each object is traced into each cascade that holds it).
fn app_lit(size: u32, shadows: bool) -> App {
    let mut app = App::new();
    app.add_plugins(bevy_nlst::headless::headless_default_plugins().disable::<bevy::log::LogPlugin>())
        .insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_millis(16)))
        .add_plugins(NlstPlugin)
        .add_systems(Update, snake::animate);
    app.finish();
    app.cleanup();
    let image = app.world_mut().resource_mut::<Assets<Image>>().add(Image::new_target_texture(
        size,
        size,
        TextureFormat::Rgba8UnormSrgb,
        None,
    ));
    app.world_mut().spawn((
        Camera3d::default(),
        RenderTarget::Image(image.into()),
        Tonemapping::None,
        Transform::from_xyz(2.0, 1.0, 9.0).looking_at(Vec3::new(2.0, 0.0, 0.0), Vec3::Y),
    ));
    app.world_mut().spawn((
        DirectionalLight { shadow_maps_enabled: shadows, ..default() },
        Transform::from_xyz(1.0, 2.0, 1.0).looking_at(Vec3::ZERO, Vec3::Y),
    ));
    app
}

/// Updates until every SDF object has been built (new shapes and objects
/// are built on the async compute pool) and traced once (bounded), then
/// `frames` more: the median plugin CPU and whole-frame times, ms.
fn measure(app: &mut App, frames: usize) -> (f64, f64) {
    for _ in 0..2000 {
        app.update();
        let ready = app.world_mut().query::<&ComputedSdfHull>().iter(app.world()).all(|h| h.generation() > 0);
        if ready && app.world().resource::<NlstDiagnostics>().render_cpu_ms > 0.0 {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    // Every pipeline compiled: one compiling in the background (seconds on
    // lavapipe, for each new specialised tracer) takes CPU from the frames
    // timed.
    let start = Instant::now();
    while app.world().resource::<NlstDiagnostics>().pipelines_compiling > 0
        && start.elapsed() < Duration::from_secs(300)
    {
        app.update();
    }
    // Pipelines and buffers settle.
    for _ in 0..3 {
        app.update();
    }
    let (mut cpu, mut frame) = (Vec::new(), Vec::new());
    for _ in 0..frames {
        let start = Instant::now();
        app.update();
        frame.push(start.elapsed().as_secs_f64() * 1e3);
        cpu.push(app.world().resource::<NlstDiagnostics>().cpu_ms());
    }
    (median(cpu), median(frame))
}

#[derive(Component)]
struct Drift(Vec3);

fn drift(time: Res<Time>, mut movers: Query<(&Drift, &mut Transform)>) {
    let t = time.elapsed_secs();
    for (d, mut transform) in &mut movers {
        transform.translation = d.0 + Vec3::new(0.05 * (t + d.0.x).sin(), 0.05 * (t + d.0.y).cos(), 0.0);
        transform.rotation = Quat::from_rotation_y(t + d.0.z);
    }
}

/// A CPU row without a baseline.
fn cpu_row(case: &'static str, objects: usize, cpu: f64) -> Row {
    Row { case, objects, cpu_ms: Some(cpu), gpu_ms: None, baseline: "", baseline_ms: None, device: "cpu".into() }
}

/// The rigid rows' small rounded box.
fn small_box(app: &mut App) -> Handle<Sdf> {
    let shape = SdfNode::rounded_box(DVec3::new(0.04, 0.02, 0.03), 0.005);
    app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(shape).expect("valid"))
}

/// Where the rigid rows put object `i` of `objects`: a cube of them in view.
fn grid_position(i: usize, objects: usize) -> Vec3 {
    let side = (objects as f64).cbrt().ceil() as usize;
    Vec3::new((i % side) as f32, ((i / side) % side) as f32, (i / (side * side)) as f32) * 0.4
        - Vec3::new(0.0, 2.0, 2.0)
}

fn rigid_move(objects: usize, frames: usize, shadows: bool) -> Row {
    let mut app = app_lit(64, shadows);
    app.add_systems(Update, drift);
    let sdf = small_box(&mut app);
    for i in 0..objects {
        let at = grid_position(i, objects);
        app.world_mut().spawn((SdfShape(sdf.clone()), Transform::from_translation(at), Drift(at)));
    }
    let (cpu, _) = measure(&mut app, frames);
    cpu_row(if shadows { "rigid_move_shadows" } else { "rigid_move" }, objects, cpu)
}

/// `rigid_move_shapes`: as `rigid_move`, but every object a shape of its
/// own (rounded boxes and spheres, each of another size), spawned in turn,
/// so that no two objects share buffers and no two in a row a program.
/// Traced by the interpreter: more programs than
/// `NlstSettings::max_specialised_programs` would be anyway, and 64
/// specialised tracers would take minutes to compile on lavapipe.
///
/// Then `stream_shapes`: the same scene, each frame one object despawned
/// and one of a shape new to the scene spawned in its place (a level
/// streaming in its props): the plugin's CPU per frame, the new shape's
/// hulls meshed and its program joining the render world's arena.
fn rigid_move_shapes(objects: usize, frames: usize) -> [Row; 2] {
    let mut app = app(64);
    app.insert_resource(NlstSettings { specialise_programs: false, ..default() });
    app.add_systems(Update, drift);
    // Shape `i`: a rounded box or a sphere, each `i` of another size.
    let shape = |i: usize| {
        let grow = 1.0 + 0.5 * i as f64 / objects as f64;
        if i.is_multiple_of(2) {
            SdfNode::rounded_box(DVec3::new(0.04, 0.02, 0.03) * grow, 0.005)
        } else {
            SdfNode::sphere(0.025 * grow)
        }
    };
    let spawn = |app: &mut App, i: usize| {
        let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(shape(i)).expect("valid"));
        let at = grid_position(i % objects, objects);
        app.world_mut().spawn((SdfShape(sdf), Transform::from_translation(at), Drift(at))).id()
    };
    let mut spawned: std::collections::VecDeque<Entity> = (0..objects).map(|i| spawn(&mut app, i)).collect();
    let (cpu, _) = measure(&mut app, frames);
    let d = app.world().resource::<NlstDiagnostics>();
    println!("  rigid_move_shapes: {} rest hulls held, plugin CPU {cpu:.2} ms", d.shared_hulls);
    let (mut stream, mut render, mut pool, mut waiting) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for i in objects..objects + frames {
        let gone = spawned.pop_front().expect("objects");
        app.world_mut().despawn(gone);
        spawned.push_back(spawn(&mut app, i));
        app.update();
        let d = app.world().resource::<NlstDiagnostics>();
        stream.push(d.cpu_ms());
        render.push(d.render_cpu_ms);
        pool.push(d.background_build_ms);
        waiting.push(d.objects_waiting as f64);
    }
    let (stream, render, pool, waiting) = (median(stream), median(render), median(pool), median(waiting));
    println!(
        "  stream_shapes: one shape leaving and a new one joining each frame: plugin CPU {stream:.2} ms, of which the render world {render:.2} ms; new shapes meshed on the async compute pool {pool:.2} ms a frame, {waiting:.0} objects waiting for theirs"
    );
    [cpu_row("rigid_move_shapes", objects, cpu), cpu_row("stream_shapes", objects, stream)]
}

/// The frame that spawns `objects` rigid instances of one shape into a
/// scene already drawing it: the plugin's CPU in that frame (the hulls, their
/// uploads), ms. Every instance shares the shape's hulls, meshed once.
fn spawn_rigid(objects: usize) -> Row {
    let mut app = app(64);
    let sdf = small_box(&mut app);
    let at = |i: usize| grid_position(i, objects);
    // One first, drawn until its pipelines have compiled; the asset is then
    // in use, as in a game that spawns more of a prop it already shows.
    app.world_mut().spawn((SdfShape(sdf.clone()), Transform::from_translation(at(0))));
    measure(&mut app, 1);
    for i in 1..objects {
        app.world_mut().spawn((SdfShape(sdf.clone()), Transform::from_translation(at(i))));
    }
    app.update();
    let d = app.world().resource::<NlstDiagnostics>().clone();
    // The render world uploads them once Bevy's visibility has seen them
    // (a frame or two later), and its figures reach the main world a frame
    // after that: its dearest of the next frames.
    let render_ms = (0..4)
        .map(|_| {
            app.update();
            app.world().resource::<NlstDiagnostics>().render_cpu_ms
        })
        .fold(0.0, f64::max);
    let cpu = d.skin_update_ms + d.hull_update_ms + render_ms;
    println!(
        "  spawn_rigid: {} hulls, {} rest hulls meshed; plugin CPU {cpu:.2} ms: the hull update {:.2} ms, the render world's upload {render_ms:.2} ms",
        d.hulls_rebuilt, d.rest_hulls_built, d.hull_update_ms
    );
    cpu_row("spawn_rigid", objects, cpu)
}

/// `spawn_kelvinlet`: `objects - 1` grabbed spheres of a shape already
/// drawn, each with a Kelvinlet layer of its own, spawned in one frame: the
/// plugin's CPU in the dearest frame until all are built and uploaded, ms
/// (each object's first triangles are chosen for its layers, on Bevy's async
/// compute pool).
fn spawn_kelvinlet(objects: usize) -> Row {
    let mut app = app(64);
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.25)).expect("valid"));
    let spawn = |app: &mut App, i: usize| {
        let at = Vec3::new((i % 8) as f32 * 0.6, (i / 8) as f32 * 0.6 - 2.0, 0.0);
        let shape = app.world_mut().spawn((SdfShape(sdf.clone()), Transform::from_translation(at))).id();
        let pull = DVec3::new(0.1 * (i as f64).sin(), 0.2, 0.1 * (i as f64).cos());
        let grab = Kelvinlet::grab(DVec3::new(0.0, 0.25, 0.0), 0.2, pull);
        app.world_mut().spawn((SdfDeformer::new(Deformer::Kelvinlet(grab), 0), DeformerOf(shape)));
    };
    // One first, drawn until its pipelines have compiled.
    spawn(&mut app, 0);
    measure(&mut app, 1);
    for i in 1..objects {
        spawn(&mut app, i);
    }
    // Until none waits, then four frames more (the render world's figures
    // reach the main world a frame later).
    let (mut worst, mut pool_ms, mut frames, mut left) = (NlstDiagnostics::default(), 0.0, 0, 4);
    while left > 0 && frames < 2000 {
        app.update();
        frames += 1;
        let d = app.world().resource::<NlstDiagnostics>();
        pool_ms += d.background_build_ms;
        if d.cpu_ms() > worst.cpu_ms() {
            worst = d.clone();
        }
        if d.objects_waiting == 0 {
            left -= 1;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    println!(
        "  spawn_kelvinlet: {} objects drawn after {frames} frames; the dearest {:.2} ms (the hull update {:.2}, the render world {:.2}), their first builds {pool_ms:.1} ms on the async compute pool",
        objects - 1,
        worst.cpu_ms(),
        worst.hull_update_ms,
        worst.render_cpu_ms
    );
    cpu_row("spawn_kelvinlet", objects - 1, worst.cpu_ms())
}

#[derive(Component)]
struct Wobble(f32);

fn wobble(time: Res<Time>, mut layers: Query<(&Wobble, &mut SdfDeformer)>) {
    let t = time.elapsed_secs();
    for (w, mut layer) in &mut layers {
        if let Deformer::Kelvinlet(k) = &mut layer.deformer {
            k.brush = KelvinletBrush::Grab {
                displacement: DVec3::new(0.15 * (t * 2.0 + w.0).sin() as f64, 0.2, 0.1 * (t + w.0).cos() as f64),
            };
        }
    }
}

/// `animated_kelvinlet`; `behind`: the objects behind the camera, where
/// their bounds cull them (`animated_kelvinlet_off_screen`).
fn animated_kelvinlet(objects: usize, frames: usize, behind: bool) -> Row {
    let mut app = app(64);
    app.add_systems(Update, wobble);
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.25)).expect("valid"));
    for i in 0..objects {
        let at = Vec3::new((i % 8) as f32 * 0.6, (i / 8) as f32 * 0.6 - 2.0, if behind { 20.0 } else { 0.0 });
        let shape = app.world_mut().spawn((SdfShape(sdf.clone()), Transform::from_translation(at))).id();
        let grab = Kelvinlet::grab(DVec3::new(0.0, 0.25, 0.0), 0.2, DVec3::new(0.0, 0.2, 0.0));
        app.world_mut().spawn((SdfDeformer::new(Deformer::Kelvinlet(grab), 0), DeformerOf(shape), Wobble(i as f32)));
    }
    let (cpu, _) = measure(&mut app, frames);
    if behind {
        let traces = app.world().resource::<NlstDiagnostics>().traces;
        println!("  animated_kelvinlet_off_screen: plugin CPU {cpu:.2} ms, {traces} traces");
        return cpu_row("animated_kelvinlet_off_screen", objects, cpu);
    }
    cpu_row("animated_kelvinlet", objects, cpu)
}

/// Whether `wobble` moves the effectors (`settle_kelvinlet` stops them).
#[derive(Resource)]
struct Wobbling(bool);

/// `settle_kelvinlet` and `resume_kelvinlet`: `animated_kelvinlet`'s 64
/// objects, all their effectors stopped in one frame and held still until
/// every object has settled (its triangles chosen again for the pose it
/// keeps, after `SETTLE_FRAMES`), then all moved again in one frame: the
/// plugin's CPU in the dearest frame of each, ms (a game's characters
/// stopping and starting together).
fn settle_kelvinlet(objects: usize, frames: usize) -> [Row; 2] {
    let mut app = app(64);
    app.insert_resource(Wobbling(true));
    app.add_systems(Update, wobble.run_if(|w: Res<Wobbling>| w.0));
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(SdfNode::sphere(0.25)).expect("valid"));
    for i in 0..objects {
        let at = Vec3::new((i % 8) as f32 * 0.6, (i / 8) as f32 * 0.6 - 2.0, 0.0);
        let shape = app.world_mut().spawn((SdfShape(sdf.clone()), Transform::from_translation(at))).id();
        let grab = Kelvinlet::grab(DVec3::new(0.0, 0.25, 0.0), 0.2, DVec3::new(0.0, 0.2, 0.0));
        app.world_mut().spawn((SdfDeformer::new(Deformer::Kelvinlet(grab), 0), DeformerOf(shape), Wobble(i as f32)));
    }
    let (moving, _) = measure(&mut app, frames);
    let settled = |app: &mut App| {
        app.world_mut().query::<&ComputedSdfHull>().iter(app.world()).filter(|h| h.is_settled()).count()
    };
    // The dearest frame until `done` (each frame's render-world figures
    // reach the main world a frame later: a few frames more than needed):
    // its figures, the frames, and the CPU the settling builds took on
    // Bevy's async compute pool, off the main thread.
    let dearest = |app: &mut App, done: &dyn Fn(&mut App) -> bool| {
        let (mut worst, mut updates, mut pool_ms) = (NlstDiagnostics::default(), 0, 0.0);
        let mut left = 4;
        while left > 0 && updates < 600 {
            app.update();
            updates += 1;
            let d = app.world().resource::<NlstDiagnostics>();
            pool_ms += d.background_build_ms;
            if d.cpu_ms() > worst.cpu_ms() {
                worst = d.clone();
            }
            if done(app) {
                left -= 1;
            }
        }
        (worst, updates, pool_ms)
    };
    app.world_mut().resource_mut::<Wobbling>().0 = false;
    let (settle, settle_updates, pool_ms) = dearest(&mut app, &|app| settled(app) == objects);
    let held = settled(&mut app);
    app.world_mut().resource_mut::<Wobbling>().0 = true;
    let (resume, _, _) = dearest(&mut app, &|app| settled(app) == 0);
    let parts = |d: &NlstDiagnostics| {
        format!(
            "{:.2} ms (the hull update {:.2}, the render world {:.2})",
            d.cpu_ms(),
            d.hull_update_ms,
            d.render_cpu_ms
        )
    };
    println!(
        "  settle_kelvinlet: moving {moving:.2} ms a frame; {held} of {objects} settled after {settle_updates} frames, the dearest {}, their builds {pool_ms:.1} ms on the async compute pool; moving again, the dearest frame {}",
        parts(&settle),
        parts(&resume)
    );
    let (settle, resume) = (settle.cpu_ms(), resume.cpu_ms());
    [cpu_row("settle_kelvinlet", objects, settle), cpu_row("resume_kelvinlet", objects, resume)]
}

/// An effector entity's rest position and phase: it circles about it.
#[derive(Component)]
struct Circling(Vec3, f32);

fn circle(time: Res<Time>, mut movers: Query<(&Circling, &mut Transform)>) {
    let t = time.elapsed_secs();
    for (c, mut transform) in &mut movers {
        let phase = 2.0 * t + c.1;
        transform.translation = c.0 + Vec3::new(0.04 * phase.sin(), 0.03 * phase.cos(), 0.02 * (0.5 * phase).sin());
        transform.rotation = Quat::from_rotation_y(0.2 * phase.sin());
    }
}

/// 64 bars authored the Bevy way: each with a Kelvinlet effector, a twist
/// effector and a 3×3×3 lattice cage as entities, every one of them (the
/// cage's 27 points too) moving each frame; the effector systems' time
/// counts.
fn animated_effector_entities(objects: usize, frames: usize) -> Row {
    let mut app = app(64);
    app.add_systems(Update, circle);
    let bar = SdfNode::rounded_box(DVec3::new(0.08, 0.22, 0.08), 0.02);
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(bar).expect("valid"));
    let cage = LatticeCage {
        min: Vec3::new(-0.15, -0.3, -0.15),
        max: Vec3::new(0.15, 0.3, 0.15),
        resolution: UVec3::splat(3),
    };
    for i in 0..objects {
        let at = Vec3::new((i % 8) as f32 * 0.6, (i / 8) as f32 * 0.6 - 2.0, 0.0);
        let world = app.world_mut();
        let shape = world.spawn((SdfShape(sdf.clone()), Transform::from_translation(at))).id();
        let phase = i as f32;
        let grab_at = Vec3::new(0.0, 0.15, 0.1);
        let grab = KelvinletEffector { radius: 0.15, ..default() };
        world.spawn((
            grab,
            Transform::from_translation(grab_at),
            Circling(grab_at, phase),
            DeformerOf(shape),
            ChildOf(shape),
        ));
        world.spawn((
            TwistEffector { rate: 1.5 },
            Transform::default(),
            Circling(Vec3::ZERO, phase),
            DeformerOf(shape),
            ChildOf(shape),
        ));
        let (_, points) = cage.spawn(&mut world.commands(), shape);
        world.flush();
        for (n, point) in points.into_iter().enumerate() {
            let rest = world.get::<Transform>(point).expect("a cage point").translation;
            world.entity_mut(point).insert(Circling(rest, phase + n as f32));
        }
    }
    let (cpu, _) = measure(&mut app, frames);
    let d = app.world().resource::<NlstDiagnostics>();
    println!(
        "  animated_effector_entities: plugin CPU {cpu:.2} ms, of which the effector systems {:.2} ms (last frame); {} hulls rebuilt",
        d.effector_update_ms, d.hulls_rebuilt
    );
    cpu_row("animated_effector_entities", objects, cpu)
}

#[derive(Clone, Copy, PartialEq)]
enum Snakes {
    JointsOnly,
    Sdf,
    /// The SDF snakes with their weights baked into a volume.
    SdfVolume,
    Meshes,
}

fn snake_root(i: usize) -> Transform {
    Transform::from_xyz((i % 4) as f32 * 1.2 - 1.0, (i / 4) as f32 * 0.3 - 2.2, 0.0)
}

/// 64 snakes of 16 joints, moving: (plugin CPU, whole frame) in ms.
fn snakes(kind: Snakes, objects: usize, frames: usize) -> (f64, f64) {
    let mut app = app(64);
    let joints = 16;
    let world = app.world_mut();
    let sdf = world.resource_mut::<Assets<Sdf>>().add(Sdf::new(snake::body(joints)).expect("valid"));
    let mesh = world.resource_mut::<Assets<Mesh>>().add(snake::mesh(joints, 64, 16));
    let material = world.resource_mut::<Assets<StandardMaterial>>().add(StandardMaterial::default());
    let ibms = world
        .resource_mut::<Assets<SkinnedMeshInverseBindposes>>()
        .add(SkinnedMeshInverseBindposes::from(snake::inverse_bindposes(joints)));
    for i in 0..objects {
        match kind {
            Snakes::JointsOnly => drop(snake::spawn_joints(world, joints, snake_root(i))),
            Snakes::Sdf => drop(snake::spawn_sdf_snake(world, sdf.clone(), joints, false, snake_root(i))),
            Snakes::SdfVolume => drop(snake::spawn_sdf_snake(world, sdf.clone(), joints, true, snake_root(i))),
            Snakes::Meshes => drop(snake::spawn_mesh_snake(
                world,
                mesh.clone(),
                material.clone(),
                ibms.clone(),
                joints,
                snake_root(i),
            )),
        }
    }
    measure(&mut app, frames)
}

/// The row of a trace case run with the SDF interpreter instead of the
/// specialised program.
fn interpreter_case(case: &'static str) -> &'static str {
    match case {
        "trace_undeformed" => "trace_undeformed_interpreter",
        "trace_nlst_twisted_bar" => "trace_nlst_twisted_bar_interpreter",
        "trace_nlst_grabbed_sphere" => "trace_nlst_grabbed_sphere_interpreter",
        "trace_nlst_twisted_bar_settled" => "trace_nlst_twisted_bar_settled_interpreter",
        "trace_nlst_grabbed_sphere_settled" => "trace_nlst_grabbed_sphere_settled_interpreter",
        "trace_nlst_lattice" => "trace_nlst_lattice_interpreter",
        "trace_nlst_skin16_volume" => "trace_nlst_skin16_volume_interpreter",
        _ => "trace_nlst_skin16_interpreter",
    }
}

/// The trace row `case` with every start walked (the `*_walked` rows).
fn walked_case(case: &'static str) -> &'static str {
    match case {
        "trace_nlst_twisted_bar" => "trace_nlst_twisted_bar_walked",
        "trace_nlst_grabbed_sphere" => "trace_nlst_grabbed_sphere_walked",
        "trace_nlst_twisted_bar_settled" => "trace_nlst_twisted_bar_settled_walked",
        "trace_nlst_grabbed_sphere_settled" => "trace_nlst_grabbed_sphere_settled_walked",
        "trace_nlst_lattice" => "trace_nlst_lattice_walked",
        "trace_nlst_skin16_volume" => "trace_nlst_skin16_volume_walked",
        _ => "trace_nlst_skin16_walked",
    }
}

/// The minimal shader's rounded box (half extents, radius): the twisted
/// bar's (scenes/twisted_bar.ron).
const BAR: [f64; 4] = [0.45, 1.4, 0.2, 0.05];

/// The minimal shader's rounded box for the lattice row: ffd_box's
/// (scenes/ffd_box.ron).
const LATTICE_BOX: [f64; 4] = [0.3, 1.0, 0.3, 0.08];

/// The least time a trace row's rounds of the tracer and the minimal shader
/// take together (more rounds for rows whose dispatches are short).
const ROW_SECONDS: f64 = 2.0;

/// The view in which the trace rows also time the raster with the object as
/// large on screen as in theirs: what grows with the view, not the object.
const WIDE_VIEW: [u32; 2] = [1920, 1080];

/// The most rounds a trace row takes for [`ROW_SECONDS`].
const MAX_ROUNDS: usize = 101;

/// GPU time of the tracer on a scene against the minimal shader's.
fn trace_rows(gpu: &gpu::Gpu, size: u32, repeats: usize) -> Vec<Row> {
    // The scenes of the checkout it runs in, else of the one it was built
    // from (a binary carried to another machine, scripts/device_frame_budget.sh).
    let root = if std::path::Path::new("crates/nlst/scenes").is_dir() { "." } else { env!("CARGO_MANIFEST_DIR") };
    let scene = |name: &str| {
        Scene::load(format!("{root}/crates/nlst/scenes/{name}.ron")).expect("scene").prepare().expect("prepared")
    };
    let minimal_source = format!("{}{}", nlst::gpu::wgsl_definitions_all(), include_str!("minimal.wgsl"));
    let mut rows = Vec::new();
    let mut time = |case: &'static str,
                    prepared: &nlst::scene::PreparedScene,
                    stack: &DeformStack,
                    shape: f64,
                    bound: [f64; 4],
                    rounded_box: [f64; 4]| {
        let object = GpuObject::encode(&prepared.sdf, stack, &prepared.hull).with_stack(&GpuStack::encode(stack));
        let params = GpuTraceParams::new(
            &prepared.scene.camera,
            size,
            size,
            &prepared.scene.trace,
            &prepared.sdf,
            trace_method::NLST,
        );
        // As the plugin does: a tracer without the deformer kinds the object
        // lacks, its program and stack written out (and the interpreter it
        // draws with while that compiles).
        let kinds = object.tracer_key();
        // Over the object's screen rectangle, as the plugin dispatches it.
        let mut tracer = gpu::Gpu::with_trace_shader(shaders::specialised_trace_shader_for(&object).expect("valid"));
        tracer.in_screen_rect = true;
        // The work behind the time: evaluations per pixel the object hits.
        let (pixels, hull) = tracer.trace_with_hull(&object, &params);
        let hits: Vec<_> = pixels.iter().filter(|p| p.outcome == nlst::trace::Outcome::Hit as u32).collect();
        // The rectangle (from the deformed hull's root box) leaves out no
        // pixel the whole image draws: outside it, only plain misses.
        let root = object.layout.hull_vertex_count as usize;
        let [x, y, w, h] =
            gpu::screen_rect(&params, [0, 1, 2].map(|k| hull[root][k]), [0, 1, 2].map(|k| hull[root + 1][k]));
        tracer.in_screen_rect = false;
        let whole = tracer.trace(&object, &params);
        tracer.in_screen_rect = true;
        let outside = whole
            .iter()
            .enumerate()
            .filter(|&(i, p)| {
                let (px, py) = (i as u32 % size, i as u32 / size);
                let inside = px >= x && px < x + w && py >= y && py < y + h;
                !inside && (p.outcome != nlst::trace::Outcome::Miss as u32 || p.fringe)
            })
            .count();
        assert_eq!(outside, 0, "{case}: {outside} pixels drawn outside the screen rectangle {:?}", [x, y, w, h]);
        println!("  {case}: traced over its screen rectangle {w}x{h} at ({x}, {y}), as the plugin does");
        let per_hit =
            |f: fn(&gpu::GpuPixel) -> u32| hits.iter().map(|p| f(p) as f64).sum::<f64>() / hits.len().max(1) as f64;
        let (jacobians, sdfs, steps) = (per_hit(|p| p.jac_evals), per_hit(|p| p.sdf_evals), per_hit(|p| p.steps));
        let forced = pixels.iter().filter(|p| p.forced).count();
        // Lavapipe runs 8 neighbouring invocations in lock step, each a 4×2
        // block of pixels (view_ray.wgsl `tile_pixel`): each block costs its
        // slowest pixel 8 times (blocks counted from the image's corner, not
        // the rectangle's or the list's: an estimate).
        let all: u64 = pixels.iter().map(|p| p.jac_evals as u64).sum();
        // `hitless`: only the blocks in which no pixel hits.
        let lockstep = |f: fn(&gpu::GpuPixel) -> u32, hitless: bool| -> u64 {
            let mut blocks = std::collections::HashMap::new();
            for (i, p) in pixels.iter().enumerate() {
                let (x, y) = (i as u32 % size, i as u32 / size);
                let (slowest, hit) = blocks.entry((x / 4, y / 2)).or_insert((0u64, false));
                *slowest = (*slowest).max(f(p) as u64);
                *hit |= p.outcome == nlst::trace::Outcome::Hit as u32;
            }
            8 * blocks.values().filter(|(_, hit)| !(hitless && *hit)).map(|(slowest, _)| slowest).sum::<u64>()
        };
        let lockstep_jac = lockstep(|p| p.jac_evals, false);
        let sdf_all: u64 = pixels.iter().map(|p| p.sdf_evals as u64).sum();
        let sdf_lockstep = lockstep(|p| p.sdf_evals, false);
        println!(
            "  {case}: all pixels: {all} evaluations of D and J ({lockstep_jac} in lock steps of 8), {sdf_all} of the SDF ({sdf_lockstep})"
        );
        // What the band between the hull and the shape costs: rays that
        // cross the hull's margin and miss (docs/design.md, "Where lavapipe
        // spends its time").
        if object.deformer_kinds() != 0 {
            let missed = pixels.iter().filter(|p| p.outcome != nlst::trace::Outcome::Hit as u32 && p.jac_evals > 0);
            let (misses, miss_evals) = missed.fold((0, 0u64), |(n, e), p| (n + 1, e + p.jac_evals as u64));
            println!(
                "  {case}: {} of those lock steps in blocks where no pixel hits; {misses} pixels evaluated D and missed ({miss_evals} evaluations)",
                lockstep(|p| p.jac_evals, true)
            );
        }
        println!(
            "  {case}: {} hit pixels, per hit pixel {steps:.1} sphere steps, {jacobians:.1} evaluations of D and J, {sdfs:.1} of the SDF; {forced} pixels with forced substeps",
            hits.len()
        );
        // The main trace's pixels: those the raster did not decide whole that
        // still did work (the BVH walk's).
        let decided = pixels.iter().filter(|p| p.decided).count();
        let walked = pixels.iter().filter(|p| !p.decided && p.jac_evals + p.sdf_evals > 0).count();
        println!("  {case}: {decided} pixels decided by the raster, {walked} traced by the walk");
        let mut interpreter = gpu::Gpu::with_trace_shader(shaders::trace_shader_for_kinds(kinds));
        interpreter.in_screen_rect = true;
        let interpreted = interpreter.time_trace(&object, &params, repeats);
        let constants = [
            ("shape", shape),
            ("bound_x", bound[0]),
            ("bound_y", bound[1]),
            ("bound_z", bound[2]),
            ("bound_radius", bound[3]),
            ("box_x", rounded_box[0]),
            ("box_y", rounded_box[1]),
            ("box_z", rounded_box[2]),
            ("box_radius", rounded_box[3]),
        ];
        // The tracer and the minimal shader in turn, one timed dispatch each
        // per round: lavapipe's times drift by a third over a run, and both
        // then drift alike. At least `repeats` rounds, and more while they
        // have taken less than ROW_SECONDS: a median of three dispatches of
        // a few milliseconds took the minimal shader's outliers (twice its
        // usual time) into the ratio.
        let (mut ours, mut baseline) = (Vec::new(), Vec::new());
        let started = Instant::now();
        while ours.len() < repeats || (started.elapsed().as_secs_f64() < ROW_SECONDS && ours.len() < MAX_ROUNDS) {
            ours.push(tracer.time_trace(&object, &params, 1));
            baseline.push(gpu.time_shader(&minimal_source, &constants, &params, 1));
        }
        let rounds = ours.len();
        // Each round's two dispatches run within milliseconds of each other,
        // so their ratio stays put where this machine's speed moves between
        // rounds; the row's ratio is still that of the medians, as defined.
        let round_ratio = median(ours.iter().zip(&baseline).map(|(a, b)| a / b).collect());
        let (ours, baseline) = (median(ours), median(baseline));
        println!(
            "  {case}: {ours:.2} ms (interpreter {interpreted:.2} ms), minimal shader {baseline:.2} ms (medians of {rounds} rounds; the rounds' own ratios' median {round_ratio:.2})"
        );
        // Where the time goes: each stage of the pass timed alone.
        let stage = |stages| tracer.time_trace_stages(&object, &params, repeats, stages);
        let (raster, decided, main) = (stage(gpu::STAGE_RASTER), stage(gpu::STAGE_DECIDED), stage(gpu::STAGE_TRACE));
        println!(
            "  {case}: stages alone: hull raster and lists {raster:.2} ms, decided pixels {decided:.2} ms, main trace {main:.2} ms"
        );
        // What of the raster's cost grows with the view rather than the
        // object: the same object as large on screen in a 1920×1080 view (the
        // field of view widened to match), its raster and lists timed alone.
        if object.deformer_kinds() != 0 && size < WIDE_VIEW[1] && prepared.scene.camera.orthographic_height.is_none() {
            let mut wide = prepared.scene.camera.clone();
            let half = (wide.fov_y_degrees.to_radians() * 0.5).tan() * WIDE_VIEW[1] as f64 / size as f64;
            wide.fov_y_degrees = (2.0 * half.atan()).to_degrees();
            let wide_params = GpuTraceParams::new(
                &wide,
                WIDE_VIEW[0],
                WIDE_VIEW[1],
                &prepared.scene.trace,
                &prepared.sdf,
                trace_method::NLST,
            );
            let raster_wide = tracer.time_trace_stages(&object, &wide_params, repeats, gpu::STAGE_RASTER);
            println!(
                "  {case}: hull raster and lists with the object as large on screen in a {}x{} view: {raster_wide:.2} ms",
                WIDE_VIEW[0], WIDE_VIEW[1]
            );
        }
        // The same pass with every start walked (the hull's BVH per pixel, as
        // objects small on screen take it): which of the two measures cheaper
        // on this device, for `NlstSettings::rasterise_starts`. In turn with
        // the minimal shader, as above.
        let mut timed = vec![(case, ours), (interpreter_case(case), interpreted)];
        if object.deformer_kinds() != 0 {
            tracer.raster_starts = false;
            let (mut walked, mut minimal) = (Vec::new(), Vec::new());
            while walked.len() < repeats.max(5) {
                walked.push(tracer.time_trace(&object, &params, 1));
                minimal.push(gpu.time_shader(&minimal_source, &constants, &params, 1));
            }
            tracer.raster_starts = true;
            let walked_ratio = median(walked.iter().zip(&minimal).map(|(a, b)| a / b).collect());
            let walked = median(walked);
            // Against the rasterised pass by the rounds' own ratios, which
            // this machine's swings move less than the times.
            println!(
                "  {case}: with walked starts {walked:.2} ms (the rounds' own ratios' median {walked_ratio:.2}): {:.2} times the rasterised pass",
                walked_ratio / round_ratio
            );
            timed.push((walked_case(case), walked));
        }
        for (case, ms) in timed {
            rows.push(Row {
                case,
                objects: 1,
                cpu_ms: None,
                gpu_ms: Some(ms),
                baseline: "minimal_shader",
                baseline_ms: Some(baseline),
                device: gpu.adapter.clone(),
            });
        }
    };
    // As the plugin builds a deformed object's triangles: on the decimated
    // rest hull where they hold their bound (the meshed one elsewhere), for
    // any pose while it moves, for its pose once it has settled (held still
    // for SETTLE_FRAMES).
    let chosen = |mut prepared: nlst::scene::PreparedScene, chosen_for: ChosenFor| {
        let decimated = prepared.rest_hull.simplified(&prepared.sdf, &prepared.scene.hull);
        let (meshed, stack, settings) = (&prepared.rest_hull, &prepared.scene.deformations, &prepared.scene.hull);
        // What a change of layers costs on the CPU, against the meshed hull alone.
        let start = Instant::now();
        prepared.hull = DeformedHull::on_fewest(meshed, Some(&decimated), stack, settings, chosen_for);
        let fewest_ms = start.elapsed().as_secs_f64() * 1e3;
        let start = Instant::now();
        let on_meshed = DeformedHull::new(meshed, stack, settings).triangles.len();
        let meshed_ms = start.elapsed().as_secs_f64() * 1e3;
        println!(
            "  {}: {} hull triangles ({chosen_for:?}), chosen in {fewest_ms:.2} ms; on the meshed hull {on_meshed} in {meshed_ms:.2} ms",
            prepared.scene.name,
            prepared.hull.triangles.len()
        );
        prepared
    };
    let bar = chosen(scene("twisted_bar"), ChosenFor::AnyPose);
    let sphere = chosen(scene("grabbed_sphere"), ChosenFor::AnyPose);
    // The undeformed method: the same tracer with no layers (the hull unbent).
    let mut plain = scene("twisted_bar");
    plain.scene.deformations = DeformStack::default();
    // As the plugin builds an object without layers: from the decimated hull.
    let decimated = plain.rest_hull.simplified(&plain.sdf, &plain.scene.hull);
    plain.hull = DeformedHull::new(&decimated, &DeformStack::default(), &plain.scene.hull);
    time("trace_undeformed", &plain, &DeformStack::default(), 0.0, [0.0, 0.0, 0.0, 1.5], BAR);
    time("trace_nlst_twisted_bar", &bar, &bar.scene.deformations, 0.0, [0.0, 0.0, 0.0, 1.5], BAR);
    time("trace_nlst_grabbed_sphere", &sphere, &sphere.scene.deformations, 1.0, [0.0, 0.0, 0.0, 1.01], BAR);
    // The same objects once they have settled.
    let bar_settled = chosen(scene("twisted_bar"), ChosenFor::ThisPose);
    let sphere_settled = chosen(scene("grabbed_sphere"), ChosenFor::ThisPose);
    time("trace_nlst_twisted_bar_settled", &bar_settled, &bar.scene.deformations, 0.0, [0.0, 0.0, 0.0, 1.5], BAR);
    let sphere_stack = &sphere.scene.deformations;
    time("trace_nlst_grabbed_sphere_settled", &sphere_settled, sphere_stack, 1.0, [0.0, 0.0, 0.0, 1.01], BAR);
    // The lattice box (its rounded box in the minimal shader, bounded by its
    // corners' sphere).
    let lattice = chosen(scene("ffd_box"), ChosenFor::AnyPose);
    let box_bound = (0.3f64 * 0.3 + 1.0 + 0.3 * 0.3).sqrt() + 0.01;
    time("trace_nlst_lattice", &lattice, &lattice.scene.deformations, 0.0, [0.0, 0.0, 0.0, box_bound], LATTICE_BOX);
    // The 16-joint snake, posed, seen from the front: its weights from its
    // bones, and baked into a volume as `SdfSkinWeights::from_mesh` bakes a
    // glTF character's.
    let joints = 16;
    let span = joints as f64 * snake::BONE as f64;
    for (case, volume) in [("trace_nlst_skin16", false), ("trace_nlst_skin16_volume", true)] {
        let skin = snake::sdf_skin(vec![Entity::PLACEHOLDER; joints], volume);
        let mut globals = Vec::new();
        let mut world_from_joint = GlobalTransform::IDENTITY;
        for j in 0..joints {
            let local = Transform::from_translation(if j == 0 { Vec3::ZERO } else { Vec3::X * snake::BONE })
                .with_rotation(Quat::from_rotation_z(snake::bend(j, 0.7)));
            world_from_joint = world_from_joint * local;
            globals.push(world_from_joint);
        }
        let posed = skin.pose(&GlobalTransform::IDENTITY, &globals).expect("skeleton");
        let snake_scene = Scene {
            name: if volume { "snake16_volume" } else { "snake16" }.into(),
            shape: snake::body(joints),
            deformations: DeformStack::new(vec![Deformer::Skin(posed)]),
            camera: nlst::frame::Camera::look_at(DVec3::new(span / 2.0, 0.5, 4.5), DVec3::new(span / 2.0, 0.3, 0.0)),
            hull: Default::default(),
            trace: Default::default(),
        }
        .prepare()
        .expect("snake scene");
        let snake_scene = chosen(snake_scene, ChosenFor::AnyPose);
        let stack = snake_scene.scene.deformations.clone();
        time(case, &snake_scene, &stack, 2.0, [span / 2.0, 0.0, 0.0, span / 2.0 + 0.12], BAR);
    }
    rows
}

/// The CPU rows' groups (rigid moves, animated effectors, skinned
/// characters), each one function: `--cases` picks some.
const CPU_CASES: &[&str] = &[
    "rigid_move",
    "rigid_move_shadows",
    "rigid_move_shapes",
    "spawn_rigid",
    "animated_kelvinlet",
    "animated_kelvinlet_off_screen",
    "settle_kelvinlet",
    "spawn_kelvinlet",
    "animated_effector_entities",
    "animated_skin16",
];

/// The CPU rows of the groups `cases` names (every group where `None`).
fn cpu_rows(frames: usize, cases: Option<&[String]>) -> Vec<Row> {
    let want = |case: &str| cases.is_none_or(|c| c.iter().any(|c| c == case));
    let mut rows = Vec::new();
    println!(
        "CPU: the plugin's systems per frame, median of {frames} frames (release builds give the figures that count)"
    );
    if want("rigid_move") {
        println!("rigid_move: 1000 objects moving and turning every frame ...");
        rows.push(rigid_move(1000, frames, false));
    }
    if want("rigid_move_shadows") {
        println!("rigid_move_shadows: the same, the light casting shadows (four cascades) ...");
        rows.push(rigid_move(1000, frames, true));
    }
    if want("rigid_move_shapes") {
        println!(
            "rigid_move_shapes: 1000 objects of 1000 shapes, moving and turning every frame; then stream_shapes, one new a frame ..."
        );
        rows.extend(rigid_move_shapes(1000, frames));
    }
    if want("spawn_rigid") {
        println!("spawn_rigid: 1000 instances of one shape spawned in one frame ...");
        rows.push(spawn_rigid(1000));
    }
    if want("animated_kelvinlet") {
        println!("animated_kelvinlet: 64 objects, an effector moving on each ...");
        rows.push(animated_kelvinlet(64, frames, false));
    }
    if want("animated_kelvinlet_off_screen") {
        println!("animated_kelvinlet_off_screen: the same 64, behind the camera ...");
        rows.push(animated_kelvinlet(64, frames, true));
    }
    if want("settle_kelvinlet") {
        println!("settle_kelvinlet: the same 64 stopped until they settle, then moved again ...");
        rows.extend(settle_kelvinlet(64, frames));
    }
    if want("spawn_kelvinlet") {
        println!("spawn_kelvinlet: 63 grabbed spheres, each with a Kelvinlet layer, spawned in one frame ...");
        rows.push(spawn_kelvinlet(64));
    }
    if want("animated_effector_entities") {
        println!(
            "animated_effector_entities: 64 objects, a Kelvinlet and a twist effector and a lattice cage each, as entities, moving ..."
        );
        rows.push(animated_effector_entities(64, frames));
    }
    if want("animated_skin16") {
        println!("animated_skin16: 64 snakes of 16 joints, as SDF objects and as Bevy skinned meshes ...");
        let (_, joints_frame) = snakes(Snakes::JointsOnly, 64, frames);
        let (sdf_cpu, sdf_frame) = snakes(Snakes::Sdf, 64, frames);
        let (_, mesh_frame) = snakes(Snakes::Meshes, 64, frames);
        let bevy_ms = (mesh_frame - joints_frame).max(1e-3);
        let skin_row = |case, cpu| Row {
            case,
            objects: 64,
            cpu_ms: Some(cpu),
            gpu_ms: None,
            baseline: "bevy_skinned_mesh",
            baseline_ms: Some(bevy_ms),
            device: "cpu".into(),
        };
        rows.push(skin_row("animated_skin16", sdf_cpu));
        rows.push(skin_row("animated_skin16_frame", sdf_frame - joints_frame));
        println!("animated_skin16_volume: the same SDF snakes, their weights baked into a volume ...");
        let (volume_cpu, _) = snakes(Snakes::SdfVolume, 64, frames);
        rows.push(skin_row("animated_skin16_volume", volume_cpu));
    }
    rows
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let quick = args::flag(&args, "--quick");
    let out = args::out_dir(&args, "out/frame_budget");
    // `--gpu-only`: the trace rows alone (they do not depend on the Rust build profile).
    let gpu_only = args::flag(&args, "--gpu-only");
    // `--cpu-only`: the CPU rows alone.
    let cpu_only = args::flag(&args, "--cpu-only");
    // `--cases a,b`: only these groups of CPU rows (`CPU_CASES`).
    let cases = args::names(&args, "--cases", CPU_CASES);
    let frames = if quick { 10 } else { 30 };
    // `--quick` measures what the full run does, less often: the trace
    // ratios depend on the image's size (each trace's fixed costs weigh more
    // in a smaller one), so it traces the same 256² image.
    let (size, repeats) = if quick { (256, 1) } else { (256, 3) };
    // `--size N`: the trace rows' image, N×N pixels (on a GPU, whose dispatch
    // at 256² takes microseconds, a larger one measures the trace, not the
    // fixed costs of a pass).
    let size = args::number(&args, "--size", size);
    // `--repeats N`: at least N rounds of timed dispatches per trace row
    // (more until the row's rounds have taken ROW_SECONDS), and N for each
    // interpreter and stage time.
    let repeats = args::number(&args, "--repeats", repeats);
    if !(8..=8192).contains(&size) || repeats == 0 {
        eprintln!("frame_budget: --size takes 8 to 8192 pixels and --repeats at least 1 (got {size} and {repeats})");
        std::process::exit(2);
    }
    let size = size as u32;
    let mut rows = Vec::new();
    if !gpu_only {
        rows.extend(cpu_rows(frames, cases.as_deref()));
    }
    if !cpu_only {
        let gpu = gpu::Gpu::new();
        println!(
            "GPU ({}, timed by {}): one trace dispatch at {size}x{size}, medians of at least {repeats} rounds ({ROW_SECONDS} s a row), against the minimal shader ...",
            gpu.adapter,
            gpu.timing()
        );
        rows.extend(trace_rows(&gpu, size, repeats));
    }

    let path = out.join("frame_budget.csv");
    let mut csv = std::fs::File::create(&path).unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
    writeln!(csv, "case,objects,cpu_ms,gpu_ms,baseline,baseline_ms,ratio,device").expect("write");
    println!(
        "\n| case | objects | cpu_ms | gpu_ms | baseline | baseline_ms | ratio | device |\n|---|---|---|---|---|---|---|---|"
    );
    for r in &rows {
        let cells = r.cells();
        writeln!(csv, "{}", cells.join(",")).expect("write");
        println!("| {} |", cells.join(" | "));
    }
    println!("\nwrote {}", path.display());
}
