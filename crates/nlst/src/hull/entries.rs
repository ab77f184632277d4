//! Where a ray is inside the deformed hull: crossings with its triangles, paired
//! into entry/exit segments.

use glam::DVec3;
use obvhs::BvhBuildParams;
use obvhs::bvh2::Bvh2;
use obvhs::bvh2::builder::build_bvh2_from_tris;
use obvhs::ray::Ray as BvhRay;
use obvhs::triangle::Triangle;
use obvhs_glam::Vec3A;

use super::DeformedHull;
use crate::math::{EDGE_SLACK, ray_triangle};

/// A BVH over the deformed triangles (`f32`, used only to find candidates;
/// every intersection is then computed in `f64`).
pub(super) struct HullBvh {
    bvh: Bvh2,
}

impl HullBvh {
    pub(super) fn build(world: &[DVec3], triangles: &[[u32; 3]]) -> Self {
        let v = |i: u32| {
            let p = world[i as usize].as_vec3();
            Vec3A::new(p.x, p.y, p.z)
        };
        let tris: Vec<Triangle> =
            triangles.iter().map(|t| Triangle { v0: v(t[0]), v1: v(t[1]), v2: v(t[2]) }).collect();
        let bvh = if tris.is_empty() {
            Bvh2::default()
        } else {
            build_bvh2_from_tris(&tris, BvhBuildParams::fast_build(), &mut Default::default())
        };
        HullBvh { bvh }
    }
}

/// A BVH node as the GPU reads it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BvhNode {
    /// Triangles in a leaf; 0 for an inner node.
    pub prim_count: u32,
    /// An inner node's first child (the second follows it), or a leaf's first
    /// entry in the primitive index list.
    pub first_index: u32,
    /// Lower corner of the node's box.
    pub min: [f32; 3],
    /// Upper corner.
    pub max: [f32; 3],
}

impl DeformedHull {
    /// The BVH for the GPU: its nodes (root first) and the primitive index list
    /// that leaves point into.
    pub fn bvh_arrays(&self) -> (Vec<BvhNode>, Vec<u32>) {
        let nodes = self
            .bvh
            .bvh
            .nodes
            .iter()
            .map(|n| BvhNode {
                prim_count: n.prim_count,
                first_index: n.first_index,
                min: n.aabb.min.to_array(),
                max: n.aabb.max.to_array(),
            })
            .collect();
        (nodes, self.bvh.bvh.primitive_indices.clone())
    }
}

/// A ray crossing the hull.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Crossing {
    /// Ray parameter of the crossing.
    pub t: f64,
    /// Whether the ray enters there (the triangle faces the ray).
    pub front: bool,
    /// The triangle crossed.
    pub triangle: u32,
    /// The rest-space point: the triangle's rest vertices interpolated with the
    /// crossing's barycentric coordinates.
    pub rest: DVec3,
}

/// An interval of the ray inside the hull.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Where the ray enters (0 when it starts inside).
    pub t_enter: f64,
    /// The rest-space entry guess; for a ray starting inside, the rest point of
    /// its first exit, from which the start is found by continuation.
    pub rest_guess: DVec3,
    /// Whether the ray starts inside the hull (the camera is inside).
    pub starts_inside: bool,
    /// Where the ray leaves; `t_enter` of the next segment is beyond it.
    pub t_exit: f64,
    /// The rest-space point where the ray leaves.
    pub rest_exit: DVec3,
}

impl DeformedHull {
    /// Every crossing of the ray `origin + t·dir` (`t > 0`) with the hull, sorted
    /// by `t`, duplicates on shared edges merged.
    pub fn crossings(&self, origin: DVec3, dir: DVec3) -> Vec<Crossing> {
        let mut out = Vec::new();
        if self.triangles.is_empty() {
            return out;
        }
        let (o, d) = (origin.as_vec3(), dir.as_vec3());
        let ray = BvhRay::new(Vec3A::new(o.x, o.y, o.z), Vec3A::new(d.x, d.y, d.z), 0.0, f32::INFINITY);
        let mut candidates: Vec<u32> = Vec::new();
        self.bvh.bvh.ray_traverse_anyhit(ray, |_, id| candidates.push(self.bvh.bvh.primitive_indices[id]));
        for tri in candidates {
            if let Some(c) = self.intersect(tri, origin, dir) {
                out.push(c);
            }
        }
        out.sort_by(|a, b| a.t.total_cmp(&b.t));
        // A ray through a shared edge or vertex reports each neighbour: keep one.
        let scale = 1e-9 * (1.0 + origin.length());
        out.dedup_by(|b, a| (b.t - a.t).abs() <= scale && b.front == a.front);
        out
    }

    /// The crossing of the ray with triangle `tri`, if any (with a small edge slack).
    fn intersect(&self, tri: u32, o: DVec3, d: DVec3) -> Option<Crossing> {
        let [i0, i1, i2] = self.triangles[tri as usize].map(|i| i as usize);
        let hit = ray_triangle(o, d, [self.world[i0], self.world[i1], self.world[i2]], EDGE_SLACK)?;
        let (u, v) = (hit.u, hit.v);
        let rest = self.rest[i0] * (1.0 - u - v) + self.rest[i1] * u + self.rest[i2] * v;
        // The hull faces outward: its front side is an entry.
        Some(Crossing { t: hit.t, front: hit.front, triangle: tri, rest })
    }

    /// The intervals in which the ray is inside the hull, in order. Nested
    /// entries (overlapping parts) extend the interval; a ray starting inside
    /// (camera in the hull) gets a first segment from `t = 0`.
    pub fn segments(&self, origin: DVec3, dir: DVec3) -> Vec<Segment> {
        let crossings = self.crossings(origin, dir);
        let mut out = Vec::new();
        let mut depth = 0i32;
        let mut open: Option<(f64, DVec3, bool)> = None;
        for c in &crossings {
            if c.front {
                if depth == 0 {
                    open = Some((c.t, c.rest, false));
                }
                depth += 1;
            } else {
                if depth == 0 && out.is_empty() && open.is_none() {
                    // Leaving before entering: the ray starts inside.
                    out.push(Segment {
                        t_enter: 0.0,
                        rest_guess: c.rest,
                        starts_inside: true,
                        t_exit: c.t,
                        rest_exit: c.rest,
                    });
                    continue;
                }
                depth = (depth - 1).max(0);
                if depth == 0
                    && let Some((t_enter, rest_guess, starts_inside)) = open.take()
                {
                    out.push(Segment { t_enter, rest_guess, starts_inside, t_exit: c.t, rest_exit: c.rest });
                }
            }
        }
        // An entry without an exit (a crossing lost to rounding): end it where the
        // ray leaves the hull's bounds.
        if let Some((t_enter, rest_guess, starts_inside)) = open {
            let t_exit = self.bounds.ray_interval(origin, dir).map_or(t_enter, |(_, t1)| t1.max(t_enter));
            out.push(Segment { t_enter, rest_guess, starts_inside, t_exit, rest_exit: rest_guess });
        }
        out
    }
}
