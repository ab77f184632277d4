//! The deformation hull: a coarse closed mesh around the shape in rest space
//! that, deformed each frame, gives every ray its start points.
//!
//! - [`RestHull::build`]: the offset surface `f = δ`, meshed by surface nets at
//!   cell size `c` with `δ ≥ c·√3`, checked to enclose the shape;
//!   [`RestHull::simplified`] decimates it for drawing the shape undeformed.
//! - [`DeformedHull::new`]: deforms the hull's vertices and subdivides edges
//!   where the deformation bends more than the margin allows.
//! - [`DeformedHull::on_fewest`]: the same on the decimated hull, with no
//!   rest edge longer than a few cells where the triangles will be deformed
//!   to other poses, where every edge then holds its bound; else, and for a
//!   skin's triangles for any pose, on the meshed one.
//! - [`DeformedHull::redeform`]: the same triangles and BVH topology under a
//!   new deformation, only vertices moved and boxes refit: the per-frame update
//!   the GPU runs for animated objects.
//! - [`DeformedHull::segments`]: the ordered intervals in which a ray is inside
//!   the deformed hull, each with its rest-space entry point.

mod build;
mod bvh;
mod entries;
mod subdivide;

pub use build::{HullError, RestHull};
pub use bvh::{BvhNode, HullBvh};
pub use entries::{Crossing, Segment};
pub use subdivide::{ChosenFor, DeformedHull, SubdivisionStats};

use serde::{Deserialize, Serialize};

/// How the hull is built and refined. `None` fields are derived from the shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HullSettings {
    /// Surface-nets cell size; default: the shape's bounds diagonal / 32.
    pub cell_size: Option<f64>,
    /// Offset of the hull from the surface, ≥ `cell_size·√3`; default
    /// `1.1·cell_size·√3`.
    pub margin: Option<f64>,
    /// Subdivision rounds at most (each can halve an edge), counted from
    /// edges of about a cell: a decimated hull's longer edges get the rounds
    /// that bring them down to a cell on top.
    pub max_levels: u32,
    /// An edge is split when its linearisation error exceeds this fraction of the
    /// world-space margin `δ·σ_min(J)`.
    pub error_fraction: f64,
    /// Subdivision stops adding triangles beyond this many.
    pub max_triangles: usize,
    /// How far, as a fraction of `cell_size`, decimating the hull of an
    /// undeformed shape may move its surface ([`RestHull::simplified`]; 0:
    /// keep every surface-nets triangle); at most 1.
    pub simplify_error: f64,
    /// Triangles chosen at one pose and deformed to others
    /// ([`DeformedHull::capped`]) have no rest edge longer than this many
    /// cells (0: no limit).
    pub max_edge_cells: f64,
}

/// Most subdivision rounds a hull accepts (each can quadruple its triangles).
pub const MAX_HULL_LEVELS: u32 = 8;

/// Most triangles a hull accepts (`max_triangles`).
pub const MAX_HULL_TRIANGLES: usize = 1 << 22;

impl HullSettings {
    /// Checks every field against its limit; the error names it.
    pub fn validate(&self) -> Result<(), HullError> {
        let invalid = |field: &'static str, message: String| Err(HullError::InvalidSettings { field, message });
        if let Some(c) = self.cell_size
            && !(c.is_finite() && c > 0.0)
        {
            return invalid("cell_size", format!("must be a finite number > 0, got {c}"));
        }
        if let Some(m) = self.margin
            && !(m.is_finite() && m > 0.0)
        {
            return invalid("margin", format!("must be a finite number > 0, got {m}"));
        }
        if self.max_levels > MAX_HULL_LEVELS {
            return invalid("max_levels", format!("must be at most {MAX_HULL_LEVELS}, got {}", self.max_levels));
        }
        if !(self.error_fraction.is_finite() && self.error_fraction >= 1e-3) {
            return invalid("error_fraction", format!("must be a finite number >= 0.001, got {}", self.error_fraction));
        }
        if !(self.simplify_error.is_finite() && (0.0..=1.0).contains(&self.simplify_error)) {
            return invalid("simplify_error", format!("must be in 0..=1, got {}", self.simplify_error));
        }
        if !(self.max_edge_cells.is_finite() && self.max_edge_cells >= 0.0) {
            return invalid("max_edge_cells", format!("must be a finite number >= 0, got {}", self.max_edge_cells));
        }
        if !(1..=MAX_HULL_TRIANGLES).contains(&self.max_triangles) {
            return invalid(
                "max_triangles",
                format!("must be in 1..={MAX_HULL_TRIANGLES}, got {}", self.max_triangles),
            );
        }
        Ok(())
    }
}

impl Default for HullSettings {
    fn default() -> Self {
        HullSettings {
            cell_size: None,
            margin: None,
            max_levels: 5,
            error_fraction: 0.5,
            max_triangles: 1 << 20,
            simplify_error: 0.5,
            max_edge_cells: 3.0,
        }
    }
}

/// Largest surface-nets grid accepted (cells per axis).
pub const MAX_GRID: usize = 256;
