//! The sweep behind `nlst bench`: every method and knob on one scene.

use serde::Serialize;

use super::timed;
use crate::baseline::DeformedMesh;
use crate::deform::DeformStack;
use crate::frame::{Frame, FrameImage, compare};
use crate::gpu::GpuObject;
use crate::hull::DeformedHull;
use crate::scene::PreparedScene;
use crate::trace::{Integrator, Method, TraceSettings};

/// What to sweep, and how carefully.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchConfig {
    /// Image width and height.
    pub size: u32,
    /// Timed runs per point; the median is reported.
    pub runs: usize,
    /// NLST tolerances (Bogacki–Shampine, with and without the corrector).
    pub tolerances: Vec<f64>,
    /// Reduced-step factors `λ`.
    pub step_factors: Vec<f64>,
    /// Mesh resolutions, cells along the longest axis.
    pub mesh_resolutions: Vec<usize>,
}

impl BenchConfig {
    /// The full sweep: 256², five runs, meshes up to 512³.
    pub fn full() -> Self {
        BenchConfig {
            size: 256,
            runs: 5,
            tolerances: vec![30.0, 10.0, 3.0, 1.0, 0.3, 0.1, 0.03, 0.01],
            step_factors: vec![0.9, 0.7, 0.5, 0.35, 0.25, 0.15, 0.1],
            mesh_resolutions: vec![32, 64, 128, 256, 512],
        }
    }

    /// A run of about a minute on two cores: 96², three runs, meshes to 256³.
    pub fn quick() -> Self {
        BenchConfig {
            size: 96,
            runs: 3,
            tolerances: vec![10.0, 1.0, 0.1, 0.01],
            step_factors: vec![0.9, 0.5, 0.25, 0.1],
            mesh_resolutions: vec![32, 64, 128, 256],
        }
    }
}

/// One point of the chart: a method at one knob setting on one scene.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BenchRow {
    /// The scene's name.
    pub scene: String,
    /// `nlst` (Bogacki–Shampine, the knob its tolerance), `nlst_newton`,
    /// `nlst_pc` (the predictor–corrector, the default), `nlst_pc_newton`,
    /// `nlst_euler`, `nlst_euler_newton`, `nlst_rk4`, `nlst_rk4_newton`,
    /// `reduced`, `inverse`, `mesh`, `undeformed`.
    pub method: String,
    /// The knob's value: tolerance, step factor or mesh resolution (empty for
    /// methods without one).
    pub knob: String,
    /// Pixels hit by one of this method and the reference only, %.
    pub hit_miss_pct: f64,
    /// 99th percentile depth error over pixels both hit, / object size.
    pub depth_err_p99: f64,
    /// Median normal error over pixels both hit, degrees.
    pub normal_err_median_deg: f64,
    /// SDF evaluations per pixel (normals included).
    pub sdf_evals_per_px: f64,
    /// Deformation-with-Jacobian evaluations per pixel.
    pub jac_evals_per_px: f64,
    /// Median wall time of the frame, ms (all cores).
    pub cpu_ms: f64,
    /// Time per geometry change, ms: hull update for the tracers; sampling,
    /// meshing, deforming and BVH for the meshes.
    pub mesh_ms: Option<f64>,
    /// Triangles: the hull's for the tracers, the mesh's for meshes.
    pub triangles: Option<usize>,
    /// GPU bytes of the object: the packed encoding for the tracers, vertex
    /// and index buffers for meshes.
    pub bytes: Option<usize>,
}

impl BenchRow {
    /// The CSV header, `pareto.csv`'s first line.
    pub const HEADER: &'static str = "scene,method,knob,hit_miss_pct,depth_err_p99,normal_err_median_deg,\
sdf_evals_per_px,jac_evals_per_px,cpu_ms,mesh_ms,triangles,bytes";

    /// The row as a CSV line (empty cells where a figure does not apply).
    pub fn csv(&self) -> String {
        let opt = |v: Option<String>| v.unwrap_or_default();
        format!(
            "{},{},{},{:.4},{:.3e},{:.4},{:.3},{:.3},{:.2},{},{},{}",
            self.scene,
            self.method,
            self.knob,
            self.hit_miss_pct,
            self.depth_err_p99,
            self.normal_err_median_deg,
            self.sdf_evals_per_px,
            self.jac_evals_per_px,
            self.cpu_ms,
            opt(self.mesh_ms.map(|v| format!("{v:.2}"))),
            opt(self.triangles.map(|v| v.to_string())),
            opt(self.bytes.map(|v| v.to_string())),
        )
    }

    /// Time for one frame after the geometry changed: update plus render.
    pub fn changed_frame_ms(&self) -> f64 {
        self.cpu_ms + self.mesh_ms.unwrap_or(0.0)
    }
}

/// What the hull-based tracers cost per geometry change.
struct HullCost {
    update_ms: f64,
    triangles: usize,
    bytes: usize,
}

impl HullCost {
    fn measure(scene: &PreparedScene, stack: &DeformStack, runs: usize) -> Self {
        let (hull, update_ms) = timed(runs, || DeformedHull::new(&scene.rest_hull, stack, &scene.scene.hull));
        let object = GpuObject::encode(&scene.sdf, stack, &hull);
        let bytes = object.byte_size();
        HullCost { update_ms, triangles: hull.triangles.len(), bytes }
    }
}

/// Sweeps every method on `scene`; `log` hears of each point as it is done.
pub fn sweep(scene: &PreparedScene, config: &BenchConfig, mut log: impl FnMut(&BenchRow)) -> Vec<BenchRow> {
    let base = &scene.scene.trace;
    let size = scene.object_size();
    let reference = scene.render(Method::Reference, config.size).image();
    let deformed = HullCost::measure(scene, &scene.scene.deformations, config.runs);
    let undeformed = HullCost::measure(scene, &DeformStack::default(), config.runs);
    let mut rows = Vec::new();
    let mut push = |row: BenchRow| {
        log(&row);
        rows.push(row);
    };
    let traced = |method: Method, name: &str, knob: String, settings: &TraceSettings, hull: &HullCost| {
        let (frame, cpu_ms) = timed(config.runs, || scene.render_with(method, config.size, settings));
        row(scene, name, knob, &reference, &frame, size, cpu_ms, Some((hull.update_ms, hull.triangles, hull.bytes)))
    };

    for corrector in [false, true] {
        let suffix = if corrector { "_newton" } else { "" };
        for &tolerance in &config.tolerances {
            let integrator = Integrator::BogackiShampine;
            let settings = TraceSettings { tolerance, integrator, newton_corrector: corrector, ..base.clone() };
            push(traced(Method::Nlst, &format!("nlst{suffix}"), knob(tolerance), &settings, &deformed));
        }
        for (integrator, name) in
            [(Integrator::PredictorCorrector, "pc"), (Integrator::Euler, "euler"), (Integrator::Rk4, "rk4")]
        {
            let settings = TraceSettings { integrator, newton_corrector: corrector, ..base.clone() };
            push(traced(Method::Nlst, &format!("nlst_{name}{suffix}"), String::new(), &settings, &deformed));
        }
    }
    for &step_factor in &config.step_factors {
        let settings = TraceSettings { step_factor, ..base.clone() };
        push(traced(Method::Reduced, "reduced", knob(step_factor), &settings, &deformed));
    }
    push(traced(Method::Inverse, "inverse", String::new(), base, &deformed));
    push(traced(Method::Sphere, "undeformed", String::new(), base, &undeformed));

    for &resolution in &config.mesh_resolutions {
        // Meshes past 256³ take seconds to build: time them once.
        let builds = if resolution > 256 { 1 } else { config.runs };
        let (built, mesh_ms) = timed(builds, || DeformedMesh::build(&scene.sdf, &scene.scene.deformations, resolution));
        let Ok(mesh) = built else { continue };
        let (frame, cpu_ms) = timed(config.runs, || {
            Frame::render_each(&scene.scene.camera, config.size, config.size, "mesh", |ray| mesh.trace(ray))
        });
        let cost = Some((mesh_ms, mesh.triangles.len(), mesh.bytes()));
        push(row(scene, "mesh", resolution.to_string(), &reference, &frame, size, cpu_ms, cost));
    }
    rows
}

fn knob(v: f64) -> String {
    format!("{v}")
}

#[allow(clippy::too_many_arguments)]
fn row(
    scene: &PreparedScene,
    method: &str,
    knob: String,
    reference: &FrameImage,
    frame: &Frame,
    size: f64,
    cpu_ms: f64,
    cost: Option<(f64, usize, usize)>,
) -> BenchRow {
    let error = compare(reference, &frame.image(), size);
    let summary = frame.summary();
    BenchRow {
        scene: scene.scene.name.clone(),
        method: method.to_string(),
        knob,
        hit_miss_pct: error.hit_miss_pct,
        depth_err_p99: error.depth_err_p99,
        normal_err_median_deg: error.normal_err_median_deg,
        sdf_evals_per_px: summary.sdf_evals_per_px,
        jac_evals_per_px: summary.jac_evals_per_px,
        cpu_ms,
        mesh_ms: cost.map(|c| c.0),
        triangles: cost.map(|c| c.1),
        bytes: cost.map(|c| c.2),
    }
}

/// The targets, as measured on one scene.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Targets {
    /// The scene.
    pub scene: String,
    /// NLST's SDF evaluations per pixel (the default integrator) over
    /// undeformed sphere tracing's (target ≤ 1.5).
    pub nlst_over_undeformed_evals: f64,
    /// Reduced-step tracing's SDF evaluations over NLST's at NLST's p99 depth
    /// error (target ≥ 5); `None` when no step factor reached that error.
    pub reduced_over_nlst_evals: Option<f64>,
    /// The coarsest mesh resolution as accurate as NLST (p99 depth error and
    /// hit/miss no worse); `None` when none swept was.
    pub mesh_resolution_matching_nlst: Option<usize>,
    /// The finest mesh swept: its resolution, its p99 depth error over NLST's,
    /// and its time per geometry change (sampling, meshing, deforming, BVH)
    /// over NLST's (the hull update) (target ≥ 10 where it matches NLST).
    pub finest_mesh: Option<(usize, f64, f64)>,
}

/// Reads the targets off one scene's rows, NLST's point the default
/// integrator's (`nlst_pc`).
pub fn targets(rows: &[BenchRow]) -> Option<Targets> {
    let nlst = rows.iter().find(|r| r.method == "nlst_pc")?;
    let undeformed = rows.iter().find(|r| r.method == "undeformed")?;
    let as_accurate =
        |r: &&BenchRow| r.depth_err_p99 <= nlst.depth_err_p99 && r.hit_miss_pct <= nlst.hit_miss_pct.max(0.01);
    let reduced = rows
        .iter()
        .filter(|r| r.method == "reduced")
        .filter(as_accurate)
        .min_by(|a, b| a.sdf_evals_per_px.total_cmp(&b.sdf_evals_per_px));
    let resolution = |r: &BenchRow| r.knob.parse::<usize>().unwrap_or(0);
    let meshes: Vec<&BenchRow> = rows.iter().filter(|r| r.method == "mesh").collect();
    let matching = meshes.iter().copied().filter(as_accurate).map(resolution).min();
    let finest = meshes.iter().max_by_key(|r| resolution(r)).map(|m| {
        let update = nlst.mesh_ms.unwrap_or(0.0).max(1e-6);
        (resolution(m), m.depth_err_p99 / nlst.depth_err_p99.max(1e-12), m.mesh_ms.unwrap_or(0.0) / update)
    });
    Some(Targets {
        scene: nlst.scene.clone(),
        nlst_over_undeformed_evals: nlst.sdf_evals_per_px / undeformed.sdf_evals_per_px.max(1e-12),
        reduced_over_nlst_evals: reduced.map(|r| r.sdf_evals_per_px / nlst.sdf_evals_per_px.max(1e-12)),
        mesh_resolution_matching_nlst: matching,
        finest_mesh: finest,
    })
}
