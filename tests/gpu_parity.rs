//! GPU–CPU parity on lavapipe: the plugin's WGSL tracer against the core's CPU
//! NLST on every test scene. GPU depth must lie within 1e-3 of the object size
//! of the CPU's on ≥ 99.5% of the pixels both hit; hit masks may differ on
//! ≤ 0.2% of the pixels.

mod support;

use bevy_nlst::nlst::deform::DeformStack;
use bevy_nlst::nlst::glam::DVec3;
use bevy_nlst::nlst::gpu::{GpuObject, GpuTraceParams, trace_method};
use bevy_nlst::nlst::scene::Scene;
use bevy_nlst::nlst::trace::{Method, Outcome};
use support::gpu::{Gpu, GpuPixel};

const SIZE: u32 = 128;

struct Parity {
    hit_mask_differs_pct: f64,
    depth_within_pct: f64,
    both_hit: usize,
    normal_median_deg: f64,
    /// Of the pixels both miss: where one is a fringe (within a pixel of the
    /// surface) and the other not, %.
    fringe_differs_pct: f64,
    /// Of the pixels both call a fringe: closest approaches within 0.05
    /// footprints of each other, %, and how many.
    fringe_within_pct: f64,
    both_fringe: usize,
}

fn parity(cpu: &[bevy_nlst::nlst::trace::TraceResult], gpu: &[GpuPixel], size: f64) -> Parity {
    let mut differ = 0;
    let mut both = 0;
    let mut within = 0;
    let mut normal_errors = Vec::new();
    let (mut both_miss, mut fringe_differ, mut both_fringe, mut fringe_within) = (0, 0, 0, 0);
    for (c, g) in cpu.iter().zip(gpu) {
        let (ch, gh) = (c.outcome == Outcome::Hit, g.outcome == Outcome::Hit as u32);
        if c.outcome == Outcome::Miss && g.outcome == Outcome::Miss as u32 {
            both_miss += 1;
            if c.is_fringe() != g.fringe {
                fringe_differ += 1;
            } else if g.fringe {
                both_fringe += 1;
                fringe_within += ((g.normal[0] as f64) - c.closest.footprints).abs().le(&0.05) as usize;
            }
        }
        if ch != gh {
            differ += 1;
        } else if ch {
            both += 1;
            if ((g.t as f64) - c.t).abs() <= 1e-3 * size {
                within += 1;
            }
            let n = bevy_nlst::nlst::glam::DVec3::new(g.normal[0] as f64, g.normal[1] as f64, g.normal[2] as f64);
            normal_errors.push(n.dot(c.normal).clamp(-1.0, 1.0).acos().to_degrees());
        }
    }
    normal_errors.sort_by(f64::total_cmp);
    Parity {
        hit_mask_differs_pct: 100.0 * differ as f64 / cpu.len() as f64,
        depth_within_pct: 100.0 * within as f64 / both.max(1) as f64,
        both_hit: both,
        normal_median_deg: normal_errors.get(normal_errors.len() / 2).copied().unwrap_or(0.0),
        fringe_differs_pct: 100.0 * fringe_differ as f64 / both_miss.max(1) as f64,
        fringe_within_pct: 100.0 * fringe_within as f64 / both_fringe.max(1) as f64,
        both_fringe,
    }
}

/// Traces the scene at `path` with NLST on the GPU and the CPU and asserts
/// parity; returns the GPU's pixels and the CPU frame's summary.
fn assert_nlst_parity(gpu: &Gpu, path: &str) -> (Vec<GpuPixel>, bevy_nlst::nlst::frame::FrameSummary) {
    assert_prepared_parity(gpu, &Scene::load(path).unwrap().prepare().unwrap())
}

/// As [`assert_nlst_parity`] for a prepared scene.
fn assert_prepared_parity(
    gpu: &Gpu,
    scene: &bevy_nlst::nlst::scene::PreparedScene,
) -> (Vec<GpuPixel>, bevy_nlst::nlst::frame::FrameSummary) {
    let name = scene.scene.name.clone();
    let cpu = scene.render(Method::Nlst, SIZE);
    let object = GpuObject::encode(&scene.sdf, &scene.scene.deformations, &scene.hull);
    let mut params =
        GpuTraceParams::new(&scene.scene.camera, SIZE, SIZE, &scene.scene.trace, &scene.sdf, trace_method::NLST);
    // The hits' rest points too (what the deformation's motion vectors start from).
    params.write_rest = 1;
    let start = std::time::Instant::now();
    let pixels = gpu.trace(&object, &params);
    println!("{name}: traced {SIZE}x{SIZE} in {:.2} s", start.elapsed().as_secs_f64());
    let p = parity(&cpu.pixels, &pixels, scene.object_size());
    let (mut rest_both, mut rest_within, mut rest_missing) = (0, 0, 0);
    for (c, g) in cpu.pixels.iter().zip(&pixels) {
        if c.outcome != Outcome::Hit || g.outcome != Outcome::Hit as u32 {
            continue;
        }
        rest_both += 1;
        match g.rest {
            Some(r) if (DVec3::from(r.map(f64::from)) - c.rest).length() <= 1e-3 * scene.object_size() => {
                rest_within += 1
            }
            Some(_) => {}
            None => rest_missing += 1,
        }
    }
    let rest_within_pct = 100.0 * rest_within as f64 / rest_both.max(1) as f64;
    println!(
        "{name}: rest points within 1e-3 of the object's size on {rest_within_pct:.2}% of {rest_both} both-hit pixels"
    );
    assert_eq!(rest_missing, 0, "{name}: every GPU hit writes its rest point");
    assert!(rest_within_pct >= 99.5, "{name}: rest points agree on only {rest_within_pct:.2}%");
    let gpu_sdf = pixels.iter().map(|p| p.sdf_evals as f64).sum::<f64>() / pixels.len() as f64;
    let later = pixels.iter().filter(|p| p.outcome == Outcome::Hit as u32 && p.segment > 0).count();
    println!(
        "{name}: hit masks differ on {:.3}% of pixels, depth within 1e-3 on {:.2}% of {} both-hit pixels, normal median {:.3}°, GPU SDF evals/px {:.2} (CPU {:.2}), GPU hits after re-entry {later}",
        p.hit_mask_differs_pct,
        p.depth_within_pct,
        p.both_hit,
        p.normal_median_deg,
        gpu_sdf,
        cpu.summary().sdf_evals_per_px
    );
    println!(
        "{name}: fringes differ on {:.2}% of both-miss pixels; closest approach within 0.05 footprints on {:.2}% of {} both-fringe pixels",
        p.fringe_differs_pct, p.fringe_within_pct, p.both_fringe
    );
    assert!(p.both_hit > 500, "{name}: the object must be on screen");
    assert!(p.hit_mask_differs_pct <= 0.2, "{name}: hit masks differ on {}%", p.hit_mask_differs_pct);
    assert!(p.depth_within_pct >= 99.5, "{name}: depth agrees on only {}%", p.depth_within_pct);
    assert!(p.normal_median_deg <= 1.0, "{name}: normals differ by {}°", p.normal_median_deg);
    // The silhouette's fringe (the composite's MSAA coverage) as the CPU's.
    assert!(p.both_fringe > 20, "{name}: the silhouette must have fringe pixels ({})", p.both_fringe);
    assert!(p.fringe_differs_pct <= 1.0, "{name}: fringes differ on {:.2}% of both-miss pixels", p.fringe_differs_pct);
    assert!(p.fringe_within_pct >= 99.0, "{name}: closest approaches agree on {:.2}%", p.fringe_within_pct);
    assert!(pixels.iter().map(GpuPixel::evals).max() > Some(0));
    // The same work as the CPU's: the same sphere steps, and evaluations of
    // D as many as the method's mirror makes them (one more per hit, as
    // where the GPU evaluated D for a hit's normal and the CPU did not, is
    // far over the bounds below).
    let gpu_jac = pixels.iter().map(|p| p.jac_evals as f64).sum::<f64>() / pixels.len() as f64;
    let cpu_jac = cpu.summary().jac_evals_per_px;
    println!("{name}: evaluations of D and J per pixel: GPU {gpu_jac:.3}, CPU {cpu_jac:.3}");
    let gpu_steps = pixels.iter().map(|p| p.steps as f64).sum::<f64>() / pixels.len() as f64;
    let cpu_steps = cpu.pixels.iter().map(|p| p.stats.steps as f64).sum::<f64>() / pixels.len() as f64;
    println!("{name}: sphere steps per pixel: GPU {gpu_steps:.3}, CPU {cpu_steps:.3}");
    assert!((gpu_steps - cpu_steps).abs() <= 0.01 * cpu_steps, "{name}: sphere steps {gpu_steps} against {cpu_steps}");
    // As many evaluations of D. The start's Newton stopped at f32's
    // tolerance here and f64's on the CPU (up to 10% fewer here) until both
    // took the start one Newton step from the hull's rest point
    // (`nlst::trace::entry_start`), with no tolerance; since then every
    // scene agrees to the third decimal (abrupt_bend's jump in J, where f32
    // halved substeps f64 kept, included).
    assert!(
        (gpu_jac - cpu_jac).abs() <= 0.01 * cpu_jac,
        "{name}: the GPU's {gpu_jac} evaluations of D per pixel against the CPU's {cpu_jac}"
    );
    for px in &pixels {
        assert!(px.t.is_finite() && px.normal.iter().all(|v| v.is_finite()), "{name}: non-finite GPU output {px:?}");
        assert!(px.steps <= scene.scene.trace.max_steps);
    }
    if name == "reentry" {
        assert!(later > 50, "the GPU must restart at the second hull entry ({later} pixels)");
    }
    (pixels, cpu.summary())
}

#[test]
fn gpu_nlst_matches_cpu_nlst_on_every_scene() {
    let gpu = Gpu::shared();
    println!("GPU adapter: {}", gpu.adapter);
    for name in ["twisted_bar", "grabbed_sphere", "pinched_torus", "lbs_chain", "ffd_box", "layered_stack", "reentry"] {
        assert_nlst_parity(gpu, &format!("{}/crates/nlst/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR")));
    }
}

#[test]
fn gpu_rasterised_start_points_give_the_walks_segments() {
    // NLST's first segment from the rasterised hull (hull_raster.wgsl,
    // raster_starts.wgsl) against the BVH walk alone: the same outcome on
    // every pixel and, but on at most 0.1% of them (a ray through an edge
    // two triangles share: the raster takes one, the walk the nearer; a close
    // call below), the same pixel to the bit; and the raster decides most
    // pixels (where it cannot tell, the walk runs), and the whole ray of most
    // (traced without the walk). Also an eye inside the hull (only the walk can tell) and a
    // mirrored, turned placement (the side a ray meets, in object space).
    let raster = Gpu::shared();
    let walk = Gpu::walking(bevy_nlst::shaders::trace_shader());
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/crates/nlst/scenes");
    let mut cases = Vec::new();
    for name in ["twisted_bar", "grabbed_sphere", "pinched_torus", "lbs_chain", "ffd_box", "layered_stack", "reentry"] {
        cases.push((name.to_string(), Scene::load(format!("{dir}/{name}.ron")).unwrap(), None));
    }
    for name in ["tight_lattice_twist", "bend_past_half_turn"] {
        cases.push((name.to_string(), Scene::load(format!("{dir}/stability/{name}.ron")).unwrap(), None));
    }
    let mut inside = Scene::load(format!("{dir}/twisted_bar.ron")).unwrap();
    inside.camera.eye = bevy_nlst::nlst::glam::DVec3::new(0.0, -0.3, 0.0);
    inside.camera.target = bevy_nlst::nlst::glam::DVec3::new(0.2, 1.0, 0.1);
    cases.push(("twisted_bar, eye inside".to_string(), inside, None));
    let mirrored = bevy_nlst::nlst::glam::DAffine3::from_scale_rotation_translation(
        bevy_nlst::nlst::glam::DVec3::new(-1.0, 1.0, 1.0),
        bevy_nlst::nlst::glam::DQuat::from_rotation_y(0.7),
        bevy_nlst::nlst::glam::DVec3::new(0.2, 0.0, -0.3),
    );
    cases.push((
        "grabbed_sphere, mirrored".to_string(),
        Scene::load(format!("{dir}/grabbed_sphere.ron")).unwrap(),
        Some(mirrored),
    ));
    for (name, scene, placement) in cases {
        let scene = scene.prepare().unwrap();
        let object = GpuObject::encode(&scene.sdf, &scene.scene.deformations, &scene.hull);
        let mut params =
            GpuTraceParams::new(&scene.scene.camera, SIZE, SIZE, &scene.scene.trace, &scene.sdf, trace_method::NLST);
        if let Some(p) = placement {
            params = params.placed(&p);
        }
        let (a, b) = (raster.trace(&object, &params), walk.trace(&object, &params));
        let bits = |p: &GpuPixel| (p.outcome, p.segment, p.t.to_bits(), p.normal.map(f32::to_bits), p.steps);
        let differ = a.iter().zip(&b).filter(|(x, y)| bits(x) != bits(y)).count();
        let outcomes = a.iter().zip(&b).filter(|(x, y)| x.outcome != y.outcome).count();
        let depth = a.iter().zip(&b).map(|(x, y)| (x.t - y.t).abs() as f64).fold(0.0, f64::max);
        let hits = a.iter().filter(|p| p.outcome == Outcome::Hit as u32).count();
        let decided = a.iter().filter(|p| p.rasterised).count();
        let walked = b.iter().filter(|p| p.rasterised).count();
        // Rays the raster decided whole (traced without the walk), of those
        // that meet the hull (every such ray evaluates D at least once).
        let covered = a.iter().filter(|p| p.jac_evals > 0).count();
        let whole = a.iter().filter(|p| p.decided).count();
        println!(
            "{name}: {differ} of {} pixels not bit-identical to the walk's, {outcomes} in outcome, depth at most {depth:.1e} apart; {hits} hits; the raster decided {:.1}% of the pixels, the whole ray of {whole} of the {covered} it covers",
            a.len(),
            100.0 * decided as f64 / a.len() as f64
        );
        assert_eq!(outcomes, 0, "{name}: rasterised starts changed what is hit");
        // The rays the raster decides whole run through another entry point
        // (`trace_decided`), compiled on its own: its floating point may
        // contract differently, and where a pixel's refinement is a close call
        // (a ray at a box's edge) that moves its hit within the tracer's hit
        // tolerance. So the depth is held to the GPU–CPU bar, 1e-3 of the size.
        assert!(depth <= 1e-3 * scene.object_size(), "{name}: depth {depth} apart");
        assert!(differ as f64 <= 1e-3 * a.len() as f64, "{name}: {differ} pixels differ");
        assert_eq!(walked, 0, "{name}: the walking tracer must not read the raster");
        assert!(hits > 200, "{name}: the object must be in view");
        if name.contains("inside") {
            assert_eq!(decided, 0, "{name}: an eye inside the hull is the walk's case");
            assert_eq!(whole, 0, "{name}: an eye inside the hull is the walk's case");
        } else {
            assert!(decided as f64 >= 0.95 * a.len() as f64, "{name}: the raster decided only {decided} pixels");
            // Most rays meet the hull once: those need no walk.
            assert!(whole as f64 >= 0.75 * covered as f64, "{name}: only {whole} of {covered} rays decided whole");
        }
    }
}

/// The device the rectangle tests share, tracing over each object's screen
/// rectangle as the plugin does: one compilation of the tracer for them all
/// (on a cold shader cache, most of their time), one test at a time.
fn rect_gpu() -> std::sync::MutexGuard<'static, Gpu> {
    static GPU: std::sync::OnceLock<std::sync::Mutex<Gpu>> = std::sync::OnceLock::new();
    let gpu = GPU.get_or_init(|| {
        let mut gpu = Gpu::new();
        gpu.in_screen_rect = true;
        std::sync::Mutex::new(gpu)
    });
    // A test that failed holding it leaves nothing a later one depends on.
    gpu.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Scene `name` as a GPU object and NLST parameters for a `width` × `height`
/// image, its camera moved `shift` to the left (the object to the right).
fn scene_moved_aside(name: &str, shift: f64, width: u32, height: u32) -> (GpuObject, GpuTraceParams) {
    let path = format!("{}/crates/nlst/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR"));
    let mut scene = Scene::load(path).unwrap();
    let camera = &mut scene.camera;
    let left = bevy_nlst::nlst::glam::DVec3::Y.cross(camera.target - camera.eye).normalize() * shift;
    (camera.eye, camera.target) = (camera.eye + left, camera.target + left);
    let scene = scene.prepare().unwrap();
    let object = GpuObject::encode(&scene.sdf, &scene.scene.deformations, &scene.hull);
    let params =
        GpuTraceParams::new(&scene.scene.camera, width, height, &scene.scene.trace, &scene.sdf, trace_method::NLST);
    (object, params)
}

#[test]
fn gpu_rasterised_lists_over_a_screen_rectangle_trace_what_the_walk_traces() {
    // The decided list holds 4×2 blocks of the object's screen rectangle
    // (pixel_lists.wgsl): over a rectangle whose sides are no multiple of 4
    // or 2, on an image whose are not either, every pixel is traced as the
    // BVH walk alone traces it over the whole image (which lists nothing),
    // but for the rare pixel at an edge two triangles share (as in
    // gpu_rasterised_start_points_give_the_walks_segments).
    let walk = Gpu::walking(bevy_nlst::shaders::trace_shader());
    let rect = rect_gpu();
    // Centred, and moved to the image's right edge, which then cuts the
    // rectangle and the object: blocks of the rectangle's last column, part
    // inside the image, hold decided pixels.
    for (name, width, height, shift) in
        [("twisted_bar", 101, 77, 0.0), ("grabbed_sphere", 93, 70, 0.0), ("twisted_bar", 101, 77, 2.1)]
    {
        let (object, params) = scene_moved_aside(name, shift, width, height);
        let (a, b) = (walk.trace(&object, &params), rect.trace(&object, &params));
        let edge = (0..height as usize).filter(|y| b[y * width as usize + width as usize - 1].decided).count();
        let bits = |p: &GpuPixel| (p.outcome, p.t.to_bits(), p.normal.map(f32::to_bits));
        let differ = a.iter().zip(&b).filter(|(x, y)| bits(x) != bits(y)).count();
        let outcomes = a.iter().zip(&b).filter(|(x, y)| x.outcome != y.outcome).count();
        let decided = b.iter().filter(|p| p.decided).count();
        let hits = b.iter().filter(|p| p.outcome == Outcome::Hit as u32).count();
        println!(
            "{name} at {width}x{height}, moved {shift}: {differ} pixels differ, {outcomes} in outcome; {decided} decided ({edge} in the last column), {hits} hits"
        );
        assert_eq!(outcomes, 0, "{name}: the rectangle's lists changed what is hit");
        assert!(differ as f64 <= 1e-3 * a.len() as f64, "{name}: {differ} pixels differ");
        assert!(decided > 500 && hits > 500, "{name}: the object must fill part of the view");
        if shift > 0.0 {
            assert!(edge > 5, "{name}: the object must reach the image's last column ({edge} decided there)");
        }
        // The blocks' words, read back, hold what the decided tracer traced,
        // and the few it deferred to the walk.
        let unlisted = b.iter().filter(|p| p.decided && !p.listed_decided).count();
        let deferred = b.iter().filter(|p| p.listed_decided && !p.decided).count();
        assert_eq!(unlisted, 0, "{name}: {unlisted} pixels traced as decided that no listed block holds");
        assert!(deferred * 100 <= decided, "{name}: {deferred} listed pixels deferred, of {decided}");
    }
}

#[test]
fn gpu_objects_rasterised_one_after_another_into_one_view_trace_as_each_alone() {
    // The plugin rasterises a view's objects one after another into one set
    // of images and lists, kept from frame to frame, and each pass clears
    // them over its object's screen rectangle alone (hull_raster.wgsl
    // `clear_rect_vertex`; the list pass zeroes the entries' depths it read):
    // whatever an earlier object left, in its rectangle or beyond, must not
    // reach a later one. Each object here is traced after the others on kept
    // images, and must draw what it draws on fresh ones, bit for bit, and
    // list the same pixels as decided (without the quads 340 pixels differ,
    // without the zeroing 1,419, without the clear of the blocks' words 968).
    let mut gpu = rect_gpu();
    let (width, height) = (96, 80);
    // The bar across the middle; the sphere over it, a larger rectangle; the
    // bar at the right edge; the re-entry scene, whose rays walk too; the
    // bar again where it began.
    let sequence =
        [("twisted_bar", 0.0), ("grabbed_sphere", 0.0), ("twisted_bar", 2.1), ("reentry", 0.0), ("twisted_bar", 0.0)];
    // The image, how each pixel was decided, and the decided list itself:
    // a pixel an earlier object left listed would be walked (its triangle
    // does not hold up) and still drawn right, but at the walk's cost.
    let bits = |p: &GpuPixel| {
        (p.outcome, p.t.to_bits(), p.normal.map(f32::to_bits), p.decided, p.rasterised, p.listed_decided)
    };
    for (name, shift) in sequence {
        let (object, params) = scene_moved_aside(name, shift, width, height);
        gpu.reuse_raster_targets = false;
        let a = gpu.trace(&object, &params);
        gpu.reuse_raster_targets = true;
        let b = gpu.trace(&object, &params);
        let differ = a.iter().zip(&b).filter(|(x, y)| bits(x) != bits(y)).count();
        let decided = a.iter().filter(|p| p.decided).count();
        let hits = a.iter().filter(|p| p.outcome == Outcome::Hit as u32).count();
        println!("{name} moved {shift}: {differ} pixels differ on kept images; {decided} decided, {hits} hits");
        assert!(decided > 300 && hits > 300, "{name}: the object must fill part of the view");
        let unlisted = b.iter().filter(|p| p.decided && !p.listed_decided).count();
        assert_eq!(unlisted, 0, "{name}: {unlisted} pixels traced as decided that the decided list does not hold");
        assert_eq!(differ, 0, "{name}: what an earlier object left in the images changed {differ} pixels");
    }
    gpu.reuse_raster_targets = false;
}

#[test]
fn gpu_nlst_matches_the_cpu_through_an_ortho_camera() {
    // Rays from the inverse projection (view_ray.wgsl): parallel, starting on
    // the camera's plane, with a pixel footprint that does not grow.
    let gpu = Gpu::shared();
    for name in ["twisted_bar", "grabbed_sphere", "lbs_chain"] {
        let path = format!("{}/crates/nlst/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR"));
        let mut scene = Scene::load(path).unwrap();
        let c = scene.camera.clone();
        let height = 2.0 * (c.target - c.eye).length() * (c.fov_y_degrees.to_radians() * 0.5).tan();
        scene.camera = c.orthographic(height);
        scene.name = format!("{name} (ortho)");
        assert_prepared_parity(gpu, &scene.prepare().unwrap());
    }
}

#[test]
fn gpu_nlst_matches_the_cpu_where_deformers_end() {
    // The C¹ extensions on the GPU: a lattice fitted inside the hull, skin
    // fallback weights between bones out of reach, a bend region's ramps; an
    // abrupt bend, which the predictor–corrector crosses without forced
    // substeps; and the elbow folded at 150°, where both take them (the
    // Newton step too large even at the smallest substep). None runs out of
    // budget.
    let gpu = Gpu::shared();
    for name in ["tight_lattice_twist", "bones_apart", "bend_past_half_turn", "abrupt_bend", "elbow_150"] {
        let path = format!("{}/crates/nlst/scenes/stability/{name}.ron", env!("CARGO_MANIFEST_DIR"));
        let (pixels, cpu) = assert_nlst_parity(gpu, &path);
        let budget = pixels.iter().filter(|p| p.outcome == Outcome::BudgetExhausted as u32).count();
        let forced = pixels.iter().filter(|p| p.forced).count();
        println!("{name}: forced substeps on {forced} GPU pixels ({} CPU)", cpu.forced);
        assert_eq!((budget, cpu.budget_exhausted), (0, 0), "{name}: pixels out of budget");
        if name == "elbow_150" {
            assert!(forced > 0 && cpu.forced > 0, "{name}: the fold must take forced substeps");
        }
    }
}

#[test]
fn gpu_undeformed_sphere_tracing_matches_the_cpu() {
    let gpu = Gpu::shared();
    let path = format!("{}/crates/nlst/scenes/layered_stack.ron", env!("CARGO_MANIFEST_DIR"));
    let scene = Scene::load(path).unwrap().prepare().unwrap();
    let cpu = scene.render(Method::Sphere, SIZE);
    let object = GpuObject::encode(&scene.sdf, &DeformStack::default(), &scene.undeformed_hull);
    let params =
        GpuTraceParams::new(&scene.scene.camera, SIZE, SIZE, &scene.scene.trace, &scene.sdf, trace_method::SPHERE);
    let p = parity(&cpu.pixels, &gpu.trace(&object, &params), scene.object_size());
    assert!(
        p.both_hit > 500 && p.hit_mask_differs_pct <= 0.2 && p.depth_within_pct >= 99.5,
        "{:.3}% / {:.2}%",
        p.hit_mask_differs_pct,
        p.depth_within_pct
    );
}

#[test]
fn gpu_flags_fold_over_and_stays_finite() {
    let gpu = Gpu::shared();
    let path = format!("{}/crates/nlst/scenes/foldover.ron", env!("CARGO_MANIFEST_DIR"));
    let scene = Scene::load(path).unwrap().prepare().unwrap();
    let object = GpuObject::encode(&scene.sdf, &scene.scene.deformations, &scene.hull);
    let params = GpuTraceParams::new(&scene.scene.camera, 96, 96, &scene.scene.trace, &scene.sdf, trace_method::NLST);
    let pixels = gpu.trace(&object, &params);
    let folds = pixels.iter().filter(|p| p.outcome == Outcome::FoldOver as u32).count();
    let hits = pixels.iter().filter(|p| p.outcome == Outcome::Hit as u32).count();
    assert!(folds > 100 && hits > 1000, "{folds} fold-over pixels, {hits} hits");
    assert!(
        pixels.iter().all(|p| p.t.is_finite()
            && p.normal.iter().all(|v| v.is_finite())
            && p.steps <= scene.scene.trace.max_steps)
    );
}

#[test]
fn gpu_inverse_mapping_baselines_match_the_cpu() {
    // The baselines run on the GPU too (for the GPU sweep): they must fail the
    // way the CPU's do, so the comparison is of methods, not of ports.
    let gpu = Gpu::shared();
    let path = format!("{}/crates/nlst/scenes/twisted_bar.ron", env!("CARGO_MANIFEST_DIR"));
    let scene = Scene::load(path).unwrap().prepare().unwrap();
    let object = GpuObject::encode(&scene.sdf, &scene.scene.deformations, &scene.hull);
    for method in [Method::Inverse, Method::Reduced] {
        let cpu = scene.render(method, 96);
        let code = trace_method::of(method).unwrap();
        let params = GpuTraceParams::new(&scene.scene.camera, 96, 96, &scene.scene.trace, &scene.sdf, code);
        let pixels = gpu.trace(&object, &params);
        let p = parity(&cpu.pixels, &pixels, scene.object_size());
        let gpu_sdf = pixels.iter().map(|p| p.sdf_evals as f64).sum::<f64>() / pixels.len() as f64;
        println!(
            "{}: hit masks differ on {:.3}%, depth within 1e-3 on {:.2}% of {}, GPU SDF evals/px {gpu_sdf:.2} (CPU {:.2})",
            method.name(),
            p.hit_mask_differs_pct,
            p.depth_within_pct,
            p.both_hit,
            cpu.summary().sdf_evals_per_px
        );
        assert!(p.both_hit > 500 && p.hit_mask_differs_pct <= 0.2, "{}: {:.3}%", method.name(), p.hit_mask_differs_pct);
        assert!(p.depth_within_pct >= 99.5, "{}: depth agrees on only {:.2}%", method.name(), p.depth_within_pct);
        assert!(pixels.iter().all(|p| p.t.is_finite() && p.steps <= scene.scene.trace.max_steps));
    }
}

#[test]
fn gpu_pipelines_without_the_unused_deformer_kinds_match_the_cpu() {
    // The plugin compiles per object a tracer without the layer kinds it lacks.
    for name in ["twisted_bar", "grabbed_sphere"] {
        let path = format!("{}/crates/nlst/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR"));
        let scene = Scene::load(path).unwrap().prepare().unwrap();
        let object = GpuObject::encode(&scene.sdf, &scene.scene.deformations, &scene.hull);
        let kinds = object.deformer_kinds();
        assert_eq!(kinds.count_ones(), 1, "{name}: one kind of layer");
        let gpu = Gpu::with_trace_shader(bevy_nlst::shaders::trace_shader_for_kinds(kinds));
        let cpu = scene.render(Method::Nlst, SIZE);
        let params =
            GpuTraceParams::new(&scene.scene.camera, SIZE, SIZE, &scene.scene.trace, &scene.sdf, trace_method::NLST);
        let p = parity(&cpu.pixels, &gpu.trace(&object, &params), scene.object_size());
        println!(
            "{name} (kinds {kinds:#x} only): masks differ on {:.3}%, depth within 1e-3 on {:.2}% of {}",
            p.hit_mask_differs_pct, p.depth_within_pct, p.both_hit
        );
        assert!(p.both_hit > 500 && p.hit_mask_differs_pct <= 0.2 && p.depth_within_pct >= 99.5, "{name}");
        // Negative control: without its one kind the stack is the identity there.
        let bare = Gpu::with_trace_shader(bevy_nlst::shaders::trace_shader_for_kinds(0));
        let q = parity(&cpu.pixels, &bare.trace(&object, &params), scene.object_size());
        assert!(q.hit_mask_differs_pct > 1.0, "{name}: leaving the kind out must change the image");
    }
}

#[test]
fn gpu_specialised_tracers_match_the_cpu() {
    // The plugin traces each program structure with its program and its stack
    // of layers written out as straight-line WGSL (both interpreters
    // replaced), once that compiles.
    let scenes: Vec<_> = ["twisted_bar", "lbs_chain", "layered_stack", "ffd_box"]
        .iter()
        .map(|name| {
            let path = format!("{}/crates/nlst/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR"));
            (*name, Scene::load(path).unwrap().prepare().unwrap())
        })
        .collect();
    for (name, scene) in &scenes {
        let object = GpuObject::encode(&scene.sdf, &scene.scene.deformations, &scene.hull);
        let source = bevy_nlst::shaders::specialised_trace_shader_for(&object).unwrap();
        assert!(!source.contains("fn deform_layer("), "{name}: the stack interpreter must be replaced");
        let gpu = Gpu::with_trace_shader(source);
        let cpu = scene.render(Method::Nlst, SIZE);
        let params =
            GpuTraceParams::new(&scene.scene.camera, SIZE, SIZE, &scene.scene.trace, &scene.sdf, trace_method::NLST);
        let pixels = gpu.trace(&object, &params);
        let p = parity(&cpu.pixels, &pixels, scene.object_size());
        println!(
            "{name} (specialised, {} instructions, {} layers): masks differ on {:.3}%, depth within 1e-3 on {:.2}% of {}",
            scene.sdf.code().len(),
            object.layout.deform_layer_count,
            p.hit_mask_differs_pct,
            p.depth_within_pct,
            p.both_hit
        );
        assert!(p.both_hit > 500 && p.hit_mask_differs_pct <= 0.2 && p.depth_within_pct >= 99.5, "{name}");
        assert!(pixels.iter().all(|p| p.t.is_finite()), "{name}");
    }
    // Negative control: the layered stack's layers written out in another
    // order draw another image.
    let (_, layered) = &scenes[2];
    let object = GpuObject::encode(&layered.sdf, &layered.scene.deformations, &layered.hull);
    let mut swapped = object.layer_structure();
    assert!(swapped.len() >= 2 && swapped[0].kind != swapped[1].kind, "the layered stack has two kinds of layer first");
    swapped.swap(0, 1);
    let (code, constants) = object.sdf_program();
    let source = bevy_nlst::shaders::resolved_for_kinds(
        &bevy_nlst::shaders::specialised_trace_shader_from(
            &bevy_nlst::nlst::sdf::specialised_wgsl(code, constants).unwrap(),
            Some(&bevy_nlst::nlst::gpu::specialised_stack_wgsl(&swapped).unwrap()),
        ),
        object.tracer_key(),
    );
    let params =
        GpuTraceParams::new(&layered.scene.camera, SIZE, SIZE, &layered.scene.trace, &layered.sdf, trace_method::NLST);
    let cpu = layered.render(Method::Nlst, SIZE);
    let q = parity(&cpu.pixels, &Gpu::with_trace_shader(source).trace(&object, &params), layered.object_size());
    assert!(q.hit_mask_differs_pct > 1.0 || q.depth_within_pct < 90.0, "layers out of order must change the image");
    // Negative control: the stack written out with the Kelvinlet's brush
    // literal changed (grab to twist) draws another image: the literal, not
    // the buffer, chooses the brush's code.
    let mut rebrushed = object.layer_structure();
    let kelvinlet = rebrushed.iter_mut().find(|l| l.kind == bevy_nlst::nlst::gpu::deformer_kind::KELVINLET).unwrap();
    assert_eq!(kelvinlet.variant, bevy_nlst::nlst::gpu::brush_kind::GRAB);
    kelvinlet.variant = bevy_nlst::nlst::gpu::brush_kind::TWIST;
    let source = bevy_nlst::shaders::resolved_for_kinds(
        &bevy_nlst::shaders::specialised_trace_shader_from(
            &bevy_nlst::nlst::sdf::specialised_wgsl(code, constants).unwrap(),
            Some(&bevy_nlst::nlst::gpu::specialised_stack_wgsl(&rebrushed).unwrap()),
        ),
        object.tracer_key(),
    );
    let q = parity(&cpu.pixels, &Gpu::with_trace_shader(source).trace(&object, &params), layered.object_size());
    assert!(q.hit_mask_differs_pct > 0.5 || q.depth_within_pct < 95.0, "another brush's code must change the image");
    // Negative control: the twisted bar traced with the lbs chain's program
    // structure (its constants read as another shape's) is another image.
    let (_, bar) = &scenes[0];
    let (_, chain) = &scenes[1];
    assert_ne!(bar.sdf.code(), chain.sdf.code());
    let object = GpuObject::encode(&bar.sdf, &bar.scene.deformations, &bar.hull);
    let wrong = Gpu::with_trace_shader(bevy_nlst::shaders::specialised_trace_shader_for_kinds(&chain.sdf, u32::MAX));
    let params = GpuTraceParams::new(&bar.scene.camera, SIZE, SIZE, &bar.scene.trace, &bar.sdf, trace_method::NLST);
    let q = parity(&bar.render(Method::Nlst, SIZE).pixels, &wrong.trace(&object, &params), bar.object_size());
    assert!(q.hit_mask_differs_pct > 1.0 || q.depth_within_pct < 90.0, "another program's code must change the image");
}

#[test]
fn gpu_rigid_objects_trace_as_the_cpu_does() {
    // No layers: the plugin's tracer is sphere tracing through the hull's box
    // (NLST_UNDEFORMED), interpreted or specialised; the CPU runs NLST.
    for name in ["twisted_bar", "pinched_torus"] {
        let path = format!("{}/crates/nlst/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR"));
        let mut scene = Scene::load(path).unwrap().prepare().unwrap();
        scene.scene.deformations = DeformStack::default();
        scene.hull = scene.undeformed_hull.redeform(&DeformStack::default());
        let object = GpuObject::encode(&scene.sdf, &scene.scene.deformations, &scene.hull);
        assert_eq!(object.deformer_kinds(), 0);
        let cpu = scene.render(Method::Nlst, SIZE);
        let params =
            GpuTraceParams::new(&scene.scene.camera, SIZE, SIZE, &scene.scene.trace, &scene.sdf, trace_method::NLST);
        for (tracer, source) in [
            ("interpreter", bevy_nlst::shaders::trace_shader_for_kinds(0)),
            ("specialised", bevy_nlst::shaders::specialised_trace_shader_for_kinds(&scene.sdf, 0)),
        ] {
            assert!(source.contains("end_pixel(trace_rigid())"));
            let pixels = Gpu::with_trace_shader(source).trace(&object, &params);
            let p = parity(&cpu.pixels, &pixels, scene.object_size());
            println!(
                "{name} undeformed ({tracer}): masks differ on {:.3}%, depth within 1e-3 on {:.2}% of {}, normals {:.3} deg",
                p.hit_mask_differs_pct, p.depth_within_pct, p.both_hit, p.normal_median_deg
            );
            assert!(p.both_hit > 500 && p.hit_mask_differs_pct <= 0.2 && p.depth_within_pct >= 99.5, "{name} {tracer}");
            assert!(p.normal_median_deg < 0.5, "{name} {tracer}: normals");
        }
    }
}

#[test]
fn gpu_hull_update_deforms_and_refits_as_the_cpu_does() {
    // Triangles chosen at rest, then the scene's whole stack applied: the GPU's
    // deformed vertices and BVH boxes against DeformedHull::redeform.
    let gpu = Gpu::shared();
    for name in ["layered_stack", "lbs_chain", "ffd_box"] {
        let path = format!("{}/crates/nlst/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR"));
        let scene = Scene::load(path).unwrap().prepare().unwrap();
        let cpu = scene.undeformed_hull.redeform(&scene.scene.deformations);
        let object = GpuObject::encode(&scene.sdf, &scene.scene.deformations, &scene.undeformed_hull);
        let params = GpuTraceParams::new(&scene.scene.camera, 8, 8, &scene.scene.trace, &scene.sdf, trace_method::NLST);
        let (_, deformed) = gpu.trace_with_hull(&object, &params);
        let tolerance = 1e-4 * scene.object_size();
        let mut worst: f64 = 0.0;
        for (v, g) in cpu.world.iter().zip(&deformed) {
            assert_eq!(g[3], 1.0, "{name}: every vertex finite");
            worst = worst.max((v.as_vec3() - bevy_nlst::nlst::glam::Vec3::new(g[0], g[1], g[2])).length() as f64);
        }
        let boxes = &deformed[cpu.world.len()..];
        let mut worst_box: f64 = 0.0;
        let bvh = cpu.bvh();
        for (i, n) in bvh.nodes.iter().enumerate() {
            let (lo, hi) = (&boxes[2 * i], &boxes[2 * i + 1]);
            for ((g_lo, g_hi), (c_lo, c_hi)) in lo.iter().zip(hi).zip(n.min.iter().zip(&n.max)) {
                worst_box = worst_box.max((g_lo - c_lo).abs().max((g_hi - c_hi).abs()) as f64);
            }
            // The walk's links in the corners' w (hull_update.wgsl `refit_nodes`).
            let link = if n.prim_count > 0 { n.first_index as f32 } else { -1.0 - n.first_index as f32 };
            assert_eq!((lo[3], hi[3]), (bvh.escape[i] as f32, link), "{name}: node {i}'s links");
        }
        println!(
            "{name}: {} vertices, worst GPU-CPU distance {worst:.2e}; {} boxes, worst corner {worst_box:.2e}",
            cpu.world.len(),
            cpu.bvh().nodes.len()
        );
        assert!(worst <= tolerance && worst_box <= tolerance, "{name}: GPU hull update differs from the CPU's");
        // Negative control: the GPU did move the vertices.
        let moved = cpu.world.iter().zip(&scene.undeformed_hull.world).map(|(a, b)| a.distance(*b)).fold(0.0, f64::max);
        assert!(moved > 100.0 * tolerance, "{name}: the stack moves the hull");
    }
}

#[test]
fn gpu_flags_unknown_opcodes_and_deformer_kinds() {
    // A corrupt (or newer) encoding is never drawn as if the unknown
    // instruction or layer were the identity: every pixel that meets it fails.
    let gpu = Gpu::shared();
    let path = format!("{}/crates/nlst/scenes/twisted_bar.ron", env!("CARGO_MANIFEST_DIR"));
    let scene = Scene::load(path).unwrap().prepare().unwrap();
    let params = GpuTraceParams::new(&scene.scene.camera, 32, 32, &scene.scene.trace, &scene.sdf, trace_method::NLST);
    let good = GpuObject::encode(&scene.sdf, &scene.scene.deformations, &scene.hull);
    let hits = gpu.trace(&good, &params).iter().filter(|p| p.outcome == Outcome::Hit as u32).count();
    assert!(hits > 50, "{hits} hits on the intact object");
    let mut bad_op = good.clone();
    let at = bad_op.layout.sdf_code as usize;
    bad_op.words[at] = (bad_op.words[at] & !0xff) | 200;
    let mut bad_kind = good.clone();
    bad_kind.words[bad_kind.layout.deform_layers as usize] = 99;
    for (name, object) in [("opcode 200", bad_op), ("deformer kind 99", bad_kind)] {
        let pixels = gpu.trace(&object, &params);
        let hit = pixels.iter().filter(|p| p.outcome == Outcome::Hit as u32).count();
        let failed = pixels.iter().filter(|p| p.outcome == Outcome::Failed as u32).count();
        println!("{name}: {hit} hits, {failed} failed");
        assert!(hit == 0 && failed >= hits, "{name}: {hit} hits, {failed} flagged");
    }
}

/// A shape moved far out inside its own SDF (a `Translate` in the shape, not
/// a placement): in f32 its primitives, hull and layers would sit at
/// coordinates whose rounding is larger than the tracers' thresholds. It is
/// traced rebased (docs/design.md, "Rebased objects"): program, layers and
/// hull in a space whose origin is the shape's centre, the rays moved there
/// in f64. Against the CPU, which traces the scene as written in f64; the
/// control traces the same scene un-rebased.
#[test]
fn gpu_a_shape_far_out_inside_its_sdf_is_rebased_and_draws_as_the_cpu() {
    use bevy_nlst::nlst::glam::DAffine3;
    use bevy_nlst::nlst::hull::{DeformedHull, RestHull};
    let path = format!("{}/assets/tests/far_inside_its_sdf.ron", env!("CARGO_MANIFEST_DIR"));
    let scene = Scene::load(path).unwrap().prepare().unwrap();
    let cpu = scene.render(Method::Nlst, SIZE);
    let settings = &scene.scene.trace;
    let gpu = Gpu::shared();

    let origin = scene.sdf.rebase_origin().expect("a shape far from its origin is rebased");
    assert!((origin - DVec3::new(400000.0, -300000.0, 200000.0)).length() < 1e-6, "{origin}");
    let sdf = scene.sdf.rebased(origin);
    let stack = scene.scene.deformations.moved_by(-origin);
    let rest = RestHull::build(&sdf, &scene.scene.hull).unwrap();
    let hull = DeformedHull::new(&rest, &stack, &scene.scene.hull);
    let object = GpuObject::encode(&sdf, &stack, &hull);
    let params = GpuTraceParams::new(&scene.scene.camera, SIZE, SIZE, settings, &sdf, trace_method::NLST)
        .placed(&DAffine3::from_translation(origin));
    let rebased = parity(&cpu.pixels, &gpu.trace(&object, &params), scene.object_size());

    let object = GpuObject::encode(&scene.sdf, &scene.scene.deformations, &scene.hull);
    let params = GpuTraceParams::new(&scene.scene.camera, SIZE, SIZE, settings, &scene.sdf, trace_method::NLST);
    let in_place = parity(&cpu.pixels, &gpu.trace(&object, &params), scene.object_size());
    for (name, p) in [("rebased", &rebased), ("in place (control)", &in_place)] {
        println!(
            "far inside its SDF, {name}: masks differ on {:.3}%, depth within 1e-3 on {:.2}% of {}",
            p.hit_mask_differs_pct, p.depth_within_pct, p.both_hit
        );
    }
    assert!(rebased.both_hit > 2000, "{}", rebased.both_hit);
    assert!(rebased.hit_mask_differs_pct <= 0.2 && rebased.depth_within_pct >= 99.5);
    assert!(
        in_place.hit_mask_differs_pct > 1.0 || in_place.depth_within_pct < 99.0,
        "the control must show what f32 loses there"
    );
}
