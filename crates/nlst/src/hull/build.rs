//! Building the rest hull from an SDF.

use fast_surface_nets::ndshape::{RuntimeShape, Shape};
use fast_surface_nets::{SurfaceNetsBuffer, surface_nets};
use glam::DVec3;
use thiserror::Error;

use super::{HullSettings, MAX_GRID};
use crate::sdf::SdfProgram;

/// Why no hull could be built.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum HullError {
    /// The shape has infinite bounds (a plane not intersected with a bounded shape).
    #[error("the shape is unbounded: intersect planes with a bounded shape before tracing")]
    Unbounded,
    /// The shape's bounds hold nothing (e.g. an intersection of parts that do
    /// not overlap): there is nothing to draw.
    #[error("the shape is empty: its parts do not overlap (an intersection of shapes that do not meet?)")]
    EmptyShape,
    /// A setting is out of range.
    #[error("hull.{field}: {message}")]
    InvalidSettings {
        /// The setting.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The grid would be too fine.
    #[error("a hull grid of {cells} cells per axis exceeds {MAX_GRID}: raise hull.cell_size")]
    TooFine {
        /// The cells per axis it would need.
        cells: usize,
    },
    /// Surface nets found no surface.
    #[error("the shape has no surface to build a hull around")]
    Empty,
    /// The mesh comes closer to the shape than zero: raise the margin.
    #[error("the hull cuts into the shape (f = {min_distance} at a hull point): raise hull.margin")]
    CutsShape {
        /// The lowest SDF value found on the hull.
        min_distance: f64,
    },
}

/// The hull in rest space: a closed, outward-oriented triangle mesh on the offset
/// surface `f = margin`.
#[derive(Clone, Debug, PartialEq)]
pub struct RestHull {
    /// Vertex positions.
    pub positions: Vec<DVec3>,
    /// Triangles, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
    /// The offset `δ` of the hull from the surface.
    pub margin: f64,
    /// The surface-nets cell size `c`.
    pub cell_size: f64,
}

impl RestHull {
    /// Meshes the offset surface `f = δ` of `sdf` and checks that it encloses the
    /// shape and faces outward.
    pub fn build(sdf: &SdfProgram, settings: &HullSettings) -> Result<Self, HullError> {
        settings.validate()?;
        let bounds = sdf.bounds();
        if bounds.is_empty() {
            return Err(HullError::EmptyShape);
        }
        if !bounds.is_bounded() {
            return Err(HullError::Unbounded);
        }
        let cell = settings.cell_size.unwrap_or(bounds.diagonal() / 32.0);
        if !(cell.is_finite() && cell > 0.0) {
            return Err(HullError::InvalidSettings {
                field: "cell_size",
                message: format!("must be a finite number > 0, got {cell}"),
            });
        }
        let min_margin = cell * 3f64.sqrt();
        let margin = settings.margin.unwrap_or(1.1 * min_margin);
        if !(margin.is_finite() && margin >= min_margin) {
            return Err(HullError::InvalidSettings {
                field: "margin",
                message: format!(
                    "must be at least cell_size·√3 = {min_margin} so meshing cannot cut into the shape, got {margin}"
                ),
            });
        }
        // Pad by the margin plus two cells so the grid boundary is outside f = δ.
        let origin = bounds.min - DVec3::splat(margin + 2.0 * cell);
        let extent = bounds.max + DVec3::splat(margin + 2.0 * cell) - origin;
        let cells = (extent / cell).ceil();
        let cells_max = cells.max_element() as usize;
        if cells_max > MAX_GRID {
            return Err(HullError::TooFine { cells: cells_max });
        }
        let dims = [cells.x as u32 + 1, cells.y as u32 + 1, cells.z as u32 + 1];
        let shape = RuntimeShape::<u32, 3>::new(dims);
        let samples: Vec<f32> = (0..shape.size())
            .map(|i| {
                let [x, y, z] = shape.delinearize(i);
                let p = origin + DVec3::new(x as f64, y as f64, z as f64) * cell;
                (sdf.distance(p) - margin) as f32
            })
            .collect();
        let mut buffer = SurfaceNetsBuffer::default();
        surface_nets(&samples, &shape, [0; 3], [dims[0] - 1, dims[1] - 1, dims[2] - 1], &mut buffer);
        if buffer.indices.is_empty() {
            return Err(HullError::Empty);
        }
        let positions: Vec<DVec3> = buffer
            .positions
            .iter()
            .map(|p| origin + DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) * cell)
            .collect();
        let mut triangles: Vec<[u32; 3]> = buffer.indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
        orient_outward(&positions, &mut triangles, sdf);
        let hull = RestHull { positions, triangles, margin, cell_size: cell };
        let min_distance = hull.min_distance(sdf);
        if min_distance <= 0.0 {
            return Err(HullError::CutsShape { min_distance });
        }
        Ok(hull)
    }

    /// The lowest SDF value at the hull's vertices and triangle centroids and
    /// edge midpoints: positive when the hull stays outside the shape.
    pub fn min_distance(&self, sdf: &SdfProgram) -> f64 {
        let mut lowest = f64::INFINITY;
        for p in &self.positions {
            lowest = lowest.min(sdf.distance(*p));
        }
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.positions[i as usize]);
            for p in [(a + b + c) / 3.0, (a + b) * 0.5, (b + c) * 0.5, (c + a) * 0.5] {
                lowest = lowest.min(sdf.distance(p));
            }
        }
        lowest
    }
}

/// Surface nets' winding depends on its sign convention: make every triangle
/// face along the SDF gradient (outward).
fn orient_outward(positions: &[DVec3], triangles: &mut [[u32; 3]], sdf: &SdfProgram) {
    let h = sdf.gradient_step();
    let mut agree = 0i64;
    for t in triangles.iter() {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        let n = (b - a).cross(c - a);
        let g = sdf.gradient((a + b + c) / 3.0, h);
        agree += if n.dot(g) >= 0.0 { 1 } else { -1 };
    }
    if agree < 0 {
        for t in triangles.iter_mut() {
            t.swap(1, 2);
        }
    }
}
