//! Where a ray is inside the deformed hull: crossings with its triangles, paired
//! into entry/exit segments.

use glam::DVec3;

use super::DeformedHull;
use super::bvh::HullBvh;
use crate::math::{EDGE_SLACK, ray_triangle};

impl DeformedHull {
    /// The BVH over the world triangles.
    pub fn bvh(&self) -> &HullBvh {
        &self.bvh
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
        self.bvh.candidates(origin, dir, |tri| {
            if let Some(c) = self.intersect(tri, origin, dir) {
                out.push(c);
            }
        });
        out.sort_by(|a, b| a.t.total_cmp(&b.t));
        // A ray through a shared edge or vertex reports each neighbour: keep one.
        let scale = 1e-9 * (1.0 + origin.length());
        out.dedup_by(|b, a| (b.t - a.t).abs() <= scale && b.front == a.front);
        out
    }

    /// The crossing of the ray with triangle `tri`, if any (with a small edge slack).
    fn intersect(&self, tri: u32, o: DVec3, d: DVec3) -> Option<Crossing> {
        let [i0, i1, i2] = self.triangles[tri as usize].map(|i| i as usize);
        if ![i0, i1, i2].iter().all(|&i| super::subdivide::representable(self.world[i])) {
            return None;
        }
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
