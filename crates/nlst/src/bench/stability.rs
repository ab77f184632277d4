//! The stability suite: scenes made to break tracers (strong twist, a grab
//! close to fold-over, an elbow at 150°, the camera inside the hull, grazing
//! rays, a thin feature), and what breaks per method.

use serde::Serialize;

use crate::baseline::DeformedMesh;
use crate::frame::{Frame, percentile};
use crate::scene::PreparedScene;
use crate::trace::{Method, Outcome, TraceResult};

/// The error bound NLST is held to: depth error over the object size…
pub const DEPTH_BOUND: f64 = 1e-3;
/// …and pixels hit by one of it and the reference only, % of judged pixels.
pub const HIT_MISS_BOUND_PCT: f64 = 0.1;

/// The mesh resolution the suite judges (the mesh baseline at a size a game
/// would ship).
pub const MESH_RESOLUTION: usize = 128;

/// The methods the suite judges, by name.
pub const METHODS: [&str; 4] = ["nlst", "reduced", "inverse", "mesh"];

/// What one method did on one scene. Pixels where the reference itself
/// flagged a fold-over or failed are not judged.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StabilityRow {
    /// The scene.
    pub scene: String,
    /// `nlst`, `reduced` (λ = the scene's step factor), `inverse`, `mesh` (128³).
    pub method: String,
    /// Pixels judged.
    pub judged: usize,
    /// Holes: the reference hits, the method misses; % of judged.
    pub holes_pct: f64,
    /// Ghosts: the method hits where the reference misses; % of judged.
    pub ghost_pct: f64,
    /// Overshoot: both hit, the method deeper than the reference by more than
    /// [`DEPTH_BOUND`] (it passed through the surface); % of judged.
    pub overshoot_pct: f64,
    /// Both hit, the method nearer by more than the bound; % of judged.
    pub short_pct: f64,
    /// Non-finite depth or normal on a hit, pixels.
    pub nan_px: usize,
    /// Ran out of steps, pixels.
    pub budget_px: usize,
    /// Stopped at a fold-over (flagged, a correct outcome where `det J ≤ 0`), pixels.
    pub fold_px: usize,
    /// A Newton solve failed, pixels.
    pub failed_px: usize,
    /// NLST stepped across a jump in `J` with a forced substep, pixels
    /// (flagged, still judged).
    pub forced_px: usize,
    /// p99 depth error over pixels both hit, / object size.
    pub depth_err_p99: f64,
}

impl StabilityRow {
    /// Whether the method stayed within the bound: no NaN, holes plus ghosts
    /// within [`HIT_MISS_BOUND_PCT`], p99 depth error within [`DEPTH_BOUND`].
    pub fn within_bound(&self) -> bool {
        self.nan_px == 0 && self.holes_pct + self.ghost_pct <= HIT_MISS_BOUND_PCT && self.depth_err_p99 <= DEPTH_BOUND
    }

    /// What broke, in words ("ok" when nothing did).
    pub fn verdict(&self) -> String {
        let mut broke = Vec::new();
        let pct = |v: f64| if v >= 0.1 { format!("{v:.1}%") } else { format!("{v:.2}%") };
        if self.holes_pct + self.ghost_pct > HIT_MISS_BOUND_PCT {
            broke.push(format!("holes {} ghosts {}", pct(self.holes_pct), pct(self.ghost_pct)));
        }
        if self.overshoot_pct > 0.0 && self.depth_err_p99 > DEPTH_BOUND {
            broke.push(format!("overshoot {}", pct(self.overshoot_pct)));
        }
        if self.short_pct > 0.0 && self.depth_err_p99 > DEPTH_BOUND {
            broke.push(format!("short {}", pct(self.short_pct)));
        }
        if self.nan_px > 0 {
            broke.push(format!("NaN {} px", self.nan_px));
        }
        if self.budget_px > 0 {
            broke.push(format!("budget {} px", self.budget_px));
        }
        if self.failed_px > 0 {
            broke.push(format!("Newton failed {} px", self.failed_px));
        }
        if broke.is_empty() {
            broke.push("ok".to_string());
        }
        if self.fold_px > 0 {
            broke.push(format!("({} px flagged fold-over)", self.fold_px));
        }
        if self.forced_px > 0 {
            broke.push(format!("({} px forced across a jump in J)", self.forced_px));
        }
        broke.join(", ")
    }
}

/// Runs every method of [`METHODS`] on `scene` at `size²` against the reference.
pub fn judge_scene(scene: &PreparedScene, size: u32) -> Vec<StabilityRow> {
    let reference = scene.render(Method::Reference, size);
    let mut rows = Vec::new();
    for name in METHODS {
        let frame = match name {
            "nlst" => scene.render(Method::Nlst, size),
            "reduced" => scene.render(Method::Reduced, size),
            "inverse" => scene.render(Method::Inverse, size),
            _ => match DeformedMesh::build(&scene.sdf, &scene.scene.deformations, MESH_RESOLUTION) {
                Ok(mesh) => Frame::render_each(&scene.scene.camera, size, size, "mesh", |ray| mesh.trace(ray)),
                Err(_) => continue,
            },
        };
        let mut row = judge(&reference, &frame, scene.object_size());
        row.scene = scene.scene.name.clone();
        row.method = name.to_string();
        rows.push(row);
    }
    rows
}

/// Classifies every pixel of `frame` against `reference`.
pub fn judge(reference: &Frame, frame: &Frame, object_size: f64) -> StabilityRow {
    let size = if object_size > 0.0 { object_size } else { 1.0 };
    let mut row = StabilityRow::default();
    let (mut holes, mut ghosts, mut over, mut short) = (0usize, 0usize, 0usize, 0usize);
    let mut errors = Vec::new();
    for (r, m) in reference.pixels.iter().zip(&frame.pixels) {
        row.forced_px += usize::from(m.stats.forced_steps > 0);
        match m.outcome {
            Outcome::FoldOver => row.fold_px += 1,
            Outcome::BudgetExhausted => row.budget_px += 1,
            Outcome::Failed => row.failed_px += 1,
            Outcome::Hit if !finite(m) => row.nan_px += 1,
            _ => {}
        }
        if !matches!(r.outcome, Outcome::Hit | Outcome::Miss) {
            continue;
        }
        row.judged += 1;
        let hit = m.outcome == Outcome::Hit && finite(m);
        match (r.outcome == Outcome::Hit, hit) {
            (true, false) => holes += 1,
            (false, true) => ghosts += 1,
            (true, true) => {
                let e = (m.t - r.t) / size;
                errors.push(e.abs());
                if e > DEPTH_BOUND {
                    over += 1;
                } else if e < -DEPTH_BOUND {
                    short += 1;
                }
            }
            (false, false) => {}
        }
    }
    let pct = |n: usize| 100.0 * n as f64 / row.judged.max(1) as f64;
    (row.holes_pct, row.ghost_pct, row.overshoot_pct, row.short_pct) = (pct(holes), pct(ghosts), pct(over), pct(short));
    errors.sort_by(f64::total_cmp);
    row.depth_err_p99 = percentile(&errors, 0.99);
    row
}

fn finite(p: &TraceResult) -> bool {
    p.t.is_finite() && p.normal.is_finite()
}

/// The suite as a Markdown table: one row per scene, one column per method.
pub fn markdown(rows: &[StabilityRow]) -> String {
    let mut out = format!("| scene | {} |\n|---|{}\n", METHODS.join(" | "), "---|".repeat(METHODS.len()));
    let mut scenes: Vec<&str> = rows.iter().map(|r| r.scene.as_str()).collect();
    scenes.dedup();
    for scene in scenes {
        let cells: Vec<String> = METHODS
            .iter()
            .map(|m| {
                rows.iter()
                    .find(|r| r.scene == scene && r.method == *m)
                    .map_or("-".to_string(), |r| format!("{} (p99 {:.1e})", r.verdict(), r.depth_err_p99))
            })
            .collect();
        out += &format!("| {scene} | {} |\n", cells.join(" | "));
    }
    out
}
