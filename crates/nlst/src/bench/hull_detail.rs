//! Model no more than a scene needs: the hull subdivided only where the
//! deformation bends, against uniform subdivision, and the GPU memory of an
//! object against a dense mesh of it.

use serde::Serialize;

use crate::baseline::DeformedMesh;
use crate::frame::{Frame, FrameImage, compare};
use crate::gpu::GpuObject;
use crate::hull::{DeformedHull, HullSettings, RestHull};
use crate::scene::PreparedScene;
use crate::trace::{Method, TraceTarget};

/// One hull of one scene.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HullRow {
    /// The scene.
    pub scene: String,
    /// `adaptive`, or `uniform` with `levels` rounds of splitting every edge.
    pub subdivision: String,
    /// Subdivision rounds applied.
    pub levels: u32,
    /// Triangles of the deformed hull.
    pub triangles: usize,
    /// The largest edge linearisation error left over its threshold (≤ 1: the
    /// flat hull cannot cut into the shape).
    pub worst_error_ratio: f64,
    /// NLST with this hull against the reference, % of pixels.
    pub hit_miss_pct: f64,
    /// NLST's p99 depth error with this hull, / object size.
    pub depth_err_p99: f64,
    /// The object's packed GPU encoding (shape, stack, hull, BVH).
    pub gpu_bytes: usize,
}

impl HullRow {
    /// `hull.csv`'s first line.
    pub const HEADER: &'static str =
        "scene,subdivision,levels,triangles,worst_error_ratio,hit_miss_pct,depth_err_p99,gpu_bytes";

    /// The row as a CSV line.
    pub fn csv(&self) -> String {
        format!(
            "{},{},{},{},{:.3},{:.4},{:.3e},{}",
            self.scene,
            self.subdivision,
            self.levels,
            self.triangles,
            self.worst_error_ratio,
            self.hit_miss_pct,
            self.depth_err_p99,
            self.gpu_bytes
        )
    }
}

/// The comparison on one scene.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HullDetail {
    /// The adaptive hull, then uniform levels 0, 1, … up to the first as good.
    pub rows: Vec<HullRow>,
    /// Triangles of the first uniform hull at least as good as the adaptive
    /// one (edge error ratio and hit/miss), over the adaptive hull's; `None`
    /// when no uniform level tried was.
    pub uniform_over_adaptive_triangles: Option<f64>,
    /// Vertex and index bytes of the 256³ mesh of the same shape.
    pub mesh_256_bytes: Option<usize>,
}

/// Uniform levels tried at most (each multiplies the triangles by 4).
const MAX_UNIFORM_LEVELS: u32 = 4;

/// Compares the hulls on `scene`, its hull rebuilt at `cell_size` (coarse
/// hulls are where subdivision matters), NLST rendered at `size²`.
pub fn hull_detail(scene: &PreparedScene, cell_size: f64, size: u32, mesh_256: bool) -> HullDetail {
    let settings = HullSettings { cell_size: Some(cell_size), margin: None, ..scene.scene.hull.clone() };
    let mut rows = Vec::new();
    let mut ratio = None;
    if let Ok(rest) = RestHull::build(&scene.sdf, &settings) {
        let reference = scene.render(Method::Reference, size).image();
        let stack = &scene.scene.deformations;
        let adaptive = DeformedHull::new(&rest, stack, &settings);
        rows.push(judge(scene, "adaptive", &adaptive, &reference, size));
        for levels in 0..=MAX_UNIFORM_LEVELS {
            let uniform = DeformedHull::uniform(&rest, stack, levels);
            let row = judge(scene, "uniform", &uniform, &reference, size);
            let good = as_accurate(&row, &rows[0], size);
            let triangles = row.triangles;
            rows.push(row);
            if good {
                ratio = Some(triangles as f64 / rows[0].triangles as f64);
                break;
            }
        }
    }
    let mesh_256_bytes = if mesh_256 {
        DeformedMesh::build(&scene.sdf, &scene.scene.deformations, 256).ok().map(|m| m.bytes())
    } else {
        None
    };
    HullDetail { rows, uniform_over_adaptive_triangles: ratio, mesh_256_bytes }
}

/// Whether `row` is at least as accurate as `adaptive`: its flat triangles
/// stay as close to the curved hull (where that is finite: at a fold-over the
/// threshold is 0), and NLST with it misses no more pixels (one pixel of slack)
/// and has no larger p99 depth error (10% slack).
fn as_accurate(row: &HullRow, adaptive: &HullRow, size: u32) -> bool {
    let pixel_pct = 100.0 / (size as f64 * size as f64);
    let hull_ok =
        !adaptive.worst_error_ratio.is_finite() || row.worst_error_ratio <= adaptive.worst_error_ratio.max(1.0);
    hull_ok
        && row.hit_miss_pct <= adaptive.hit_miss_pct + pixel_pct
        && row.depth_err_p99 <= 1.1 * adaptive.depth_err_p99
}

fn judge(scene: &PreparedScene, subdivision: &str, hull: &DeformedHull, reference: &FrameImage, size: u32) -> HullRow {
    let target = TraceTarget {
        sdf: &scene.sdf,
        deformation: &scene.scene.deformations,
        hull,
        rest_hull: &scene.undeformed_hull,
    };
    let frame = Frame::render(&target, &scene.scene.camera, size, size, Method::Nlst, &scene.scene.trace);
    let error = compare(reference, &frame.image(), scene.object_size());
    let object = GpuObject::encode(&scene.sdf, &scene.scene.deformations, hull);
    HullRow {
        scene: scene.scene.name.clone(),
        subdivision: subdivision.to_string(),
        levels: hull.stats.levels,
        triangles: hull.triangles.len(),
        worst_error_ratio: hull.stats.worst_error_ratio,
        hit_miss_pct: error.hit_miss_pct,
        depth_err_p99: error.depth_err_p99,
        gpu_bytes: object.byte_size(),
    }
}
