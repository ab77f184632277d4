//! A triangle mesh of the undeformed SDF (surface nets), deformed vertex by
//! vertex, and ray casting against it through a BVH.

use std::time::Instant;

use fast_surface_nets::ndshape::{RuntimeShape, Shape};
use fast_surface_nets::{SurfaceNetsBuffer, surface_nets};
use glam::{DMat3, DVec3};
use obvhs::BvhBuildParams;
use obvhs::bvh2::Bvh2;
use obvhs::bvh2::builder::build_bvh2_from_tris;
use obvhs::ray::{Ray as BvhRay, RayHit};
use obvhs::triangle::Triangle;
use obvhs_glam::Vec3A;
use rayon::prelude::*;
use thiserror::Error;

use crate::deform::Deformation;
use crate::math::{EDGE_SLACK, ray_triangle};
use crate::sdf::SdfProgram;
use crate::trace::{Outcome, Ray, TraceResult, TraceStats};

/// The finest grid accepted, cells along the longest axis of the bounds.
pub const MAX_RESOLUTION: usize = 1024;

/// Why no mesh was built.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum MeshError {
    /// The shape has infinite bounds.
    #[error("the shape is unbounded: intersect planes with a bounded shape before meshing")]
    Unbounded,
    /// The resolution is out of range.
    #[error("mesh resolution must be in 2..={MAX_RESOLUTION}, got {0}")]
    Resolution(usize),
    /// No surface was found.
    #[error("the shape has no surface at this resolution")]
    Empty,
}

/// Where the time of one geometry change went, in milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MeshTimings {
    /// Sampling the SDF on the grid.
    pub sample_ms: f64,
    /// Surface nets.
    pub mesh_ms: f64,
    /// Deforming positions and normals.
    pub deform_ms: f64,
    /// Building the BVH.
    pub bvh_ms: f64,
}

impl MeshTimings {
    /// All of it: the cost of one change of shape or deformation.
    pub fn total_ms(&self) -> f64 {
        self.sample_ms + self.mesh_ms + self.deform_ms + self.bvh_ms
    }
}

/// The deformed mesh, ready for rays.
pub struct DeformedMesh {
    /// Deformed vertex positions.
    pub positions: Vec<DVec3>,
    /// Deformed unit vertex normals (`J⁻ᵀ ∇f` at each rest vertex).
    pub normals: Vec<DVec3>,
    /// Triangles.
    pub triangles: Vec<[u32; 3]>,
    /// Cells along the longest axis.
    pub resolution: usize,
    /// Where the time went.
    pub timings: MeshTimings,
    bvh: Bvh2,
}

impl DeformedMesh {
    /// Meshes `f = 0` of `sdf` with `resolution` cells along the longest axis of
    /// its bounds and deforms the vertices by `deformation`.
    pub fn build(
        sdf: &SdfProgram,
        deformation: &(impl Deformation + Sync),
        resolution: usize,
    ) -> Result<Self, MeshError> {
        if !(2..=MAX_RESOLUTION).contains(&resolution) {
            return Err(MeshError::Resolution(resolution));
        }
        let bounds = sdf.bounds();
        if !bounds.is_bounded() {
            return Err(MeshError::Unbounded);
        }
        let mut timings = MeshTimings::default();
        let cell = (bounds.max - bounds.min).max_element() / resolution as f64;
        // Empty cells on every side, so the surface closes inside the grid; the
        // half-cell offset keeps faces at the bounds off the samples (a sample
        // exactly on the surface makes surface nets drop faces).
        let origin = bounds.min - DVec3::splat(1.5 * cell);
        let cells = ((bounds.max - bounds.min) / cell).ceil() + 3.0;
        let dims = [cells.x as u32 + 1, cells.y as u32 + 1, cells.z as u32 + 1];
        let shape = RuntimeShape::<u32, 3>::new(dims);

        let start = Instant::now();
        let samples: Vec<f32> = (0..shape.size())
            .into_par_iter()
            .map(|i| {
                let [x, y, z] = shape.delinearize(i);
                sdf.distance(origin + DVec3::new(x as f64, y as f64, z as f64) * cell) as f32
            })
            .collect();
        timings.sample_ms = ms(start);

        let start = Instant::now();
        let mut buffer = SurfaceNetsBuffer::default();
        surface_nets(&samples, &shape, [0; 3], [dims[0] - 1, dims[1] - 1, dims[2] - 1], &mut buffer);
        drop(samples);
        timings.mesh_ms = ms(start);
        if buffer.indices.is_empty() {
            return Err(MeshError::Empty);
        }

        let start = Instant::now();
        let (positions, normals): (Vec<DVec3>, Vec<DVec3>) = buffer
            .positions
            .par_iter()
            .zip(buffer.normals.par_iter())
            .map(|(p, n)| {
                let rest = origin + DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) * cell;
                let (world, j) = deformation.apply_with_jacobian(rest);
                let n = DVec3::new(n[0] as f64, n[1] as f64, n[2] as f64);
                (world, deformed_normal(n, &j))
            })
            .unzip();
        let triangles: Vec<[u32; 3]> = buffer.indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
        timings.deform_ms = ms(start);

        let start = Instant::now();
        let v = |i: u32| {
            let p = positions[i as usize].as_vec3();
            Vec3A::new(p.x, p.y, p.z)
        };
        let tris: Vec<Triangle> =
            triangles.iter().map(|t| Triangle { v0: v(t[0]), v1: v(t[1]), v2: v(t[2]) }).collect();
        let bvh = build_bvh2_from_tris(&tris, BvhBuildParams::fast_build(), &mut Default::default());
        timings.bvh_ms = ms(start);

        Ok(DeformedMesh { positions, normals, triangles, resolution, timings, bvh })
    }

    /// What the mesh takes in GPU memory as a renderer would upload it:
    /// positions and normals (3 × f32 each) and 32-bit indices.
    pub fn bytes(&self) -> usize {
        self.positions.len() * 24 + self.triangles.len() * 12
    }

    /// The nearest hit of `ray`, normal interpolated from the vertices. A mesh
    /// costs no SDF or Jacobian evaluation per ray.
    pub fn trace(&self, ray: &Ray) -> TraceResult {
        let (o, d) = (ray.origin.as_vec3(), ray.dir.as_vec3());
        let bvh_ray = BvhRay::new(Vec3A::new(o.x, o.y, o.z), Vec3A::new(d.x, d.y, d.z), 0.0, f32::INFINITY);
        let mut best: Option<(f64, u32, f64, f64)> = None;
        let mut hit = RayHit::none();
        self.bvh.ray_traverse(bvh_ray, &mut hit, |_, id| {
            let tri = self.bvh.primitive_indices[id];
            match self.intersect(tri, ray.origin, ray.dir) {
                Some((t, u, v)) if best.is_none_or(|b| t < b.0) => {
                    best = Some((t, tri, u, v));
                    t as f32
                }
                _ => f32::INFINITY,
            }
        });
        let stats = TraceStats::default();
        let Some((t, tri, u, v)) = best else {
            return TraceResult { outcome: Outcome::Miss, stats, ..Default::default() };
        };
        let [a, b, c] = self.triangles[tri as usize].map(|i| i as usize);
        let normal = (self.normals[a] * (1.0 - u - v) + self.normals[b] * u + self.normals[c] * v).normalize_or_zero();
        TraceResult { outcome: Outcome::Hit, t, normal, stats, ..Default::default() }
    }

    /// `(t, u, v)` where the ray meets triangle `tri` from either side.
    fn intersect(&self, tri: u32, o: DVec3, d: DVec3) -> Option<(f64, f64, f64)> {
        let corners = self.triangles[tri as usize].map(|i| self.positions[i as usize]);
        ray_triangle(o, d, corners, EDGE_SLACK).map(|h| (h.t, h.u, h.v))
    }
}

/// `J⁻ᵀ n`, normalised; a folded vertex keeps its rest normal.
fn deformed_normal(n: DVec3, j: &DMat3) -> DVec3 {
    crate::math::solve(&j.transpose(), n).map_or(n, |m| m.normalize_or(n))
}

fn ms(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
}
