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
    /// The meshed hull has more triangles than a hull may
    /// ([`super::MAX_HULL_TRIANGLES`]).
    #[error("the hull would have {triangles} triangles, more than {}: raise hull.cell_size", super::MAX_HULL_TRIANGLES)]
    TooManyTriangles {
        /// The triangles surface nets made.
        triangles: usize,
    },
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
    /// The hull's clearance from the surface, which subdivision keeps: the
    /// offset `δ` it was meshed at, or once decimated the least SDF value
    /// measured on it (at most `δ`).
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
        if buffer.indices.len() / 3 > super::MAX_HULL_TRIANGLES {
            return Err(HullError::TooManyTriangles { triangles: buffer.indices.len() / 3 });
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

    /// The decimated hull: as few triangles as keep its surface within
    /// `settings.simplify_error` cells of this one (meshopt's edge collapse;
    /// docs/design.md, "The decimated hull of an undeformed shape"), with
    /// `margin` a lower bound of the SDF over it (sampled half a cell apart).
    /// An undeformed shape is drawn through it as it is; a deformed one
    /// through it subdivided ([`super::DeformedHull::on_fewest`]: where the pose
    /// bends it and, for triangles deformed to other poses, where an edge is
    /// long, since a twist bends flat faces too). Where that bound
    /// is not positive (meshopt's error is an estimate, and a thin part may
    /// poke through a large triangle), or nothing is gained, this hull is
    /// returned as it is.
    pub fn simplified(&self, sdf: &SdfProgram, settings: &HullSettings) -> RestHull {
        let error = settings.simplify_error * self.cell_size;
        if !(error > 0.0 && error <= self.cell_size) || self.triangles.is_empty() {
            return self.clone();
        }
        let points: Vec<[f32; 3]> = self.positions.iter().map(|p| p.as_vec3().to_array()).collect();
        let indices: Vec<u32> = self.triangles.iter().flatten().copied().collect();
        let options = meshopt::SimplifyOptions::ErrorAbsolute;
        let kept = meshopt::simplify_decoder(&indices, &points, 0, error as f32, options, None);
        if kept.is_empty() || kept.len() >= indices.len() {
            return self.clone();
        }
        // Only the vertices the kept triangles use, in order of first use.
        let mut slot = vec![u32::MAX; self.positions.len()];
        let mut positions = Vec::new();
        let triangles = kept
            .chunks_exact(3)
            .map(|t| {
                [t[0], t[1], t[2]].map(|i| {
                    let i = i as usize;
                    if slot[i] == u32::MAX {
                        slot[i] = positions.len() as u32;
                        positions.push(self.positions[i]);
                    }
                    slot[i]
                })
            })
            .collect();
        let mut coarse = RestHull { positions, triangles, margin: self.margin, cell_size: self.cell_size };
        let clearance = coarse.clearance(sdf, 0.5 * self.cell_size);
        if clearance.is_nan() || clearance <= 0.0 {
            return self.clone();
        }
        coarse.margin = clearance.min(self.margin);
        coarse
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

    /// A lower bound on the SDF over the whole hull, for a distance that is
    /// 1-Lipschitz (what sphere tracing assumes): each triangle sampled on a
    /// grid of sub-triangles with edges at most `spacing`, less the farthest
    /// any point of a sub-triangle lies from its nearest corner (at most its
    /// longest edge / √3).
    fn clearance(&self, sdf: &SdfProgram, spacing: f64) -> f64 {
        let mut lowest = f64::INFINITY;
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.positions[i as usize]);
            let longest = (b - a).length().max((c - b).length()).max((a - c).length());
            let n = ((longest / spacing).ceil() as usize).clamp(1, 256);
            let mut sampled = f64::INFINITY;
            for i in 0..=n {
                for j in 0..=n - i {
                    let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                    sampled = sampled.min(sdf.distance(a + (b - a) * u + (c - a) * v));
                }
            }
            lowest = lowest.min(sampled - longest / n as f64 / 3f64.sqrt());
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
