//! The hull's BVH in the flat form the GPU reads, and its refit.
//!
//! Built once per triangle set (binned SAH by obvhs), then laid out so that the
//! triangles under every node are one contiguous run of the primitive list.
//! A refit (new vertex positions, same triangles) is then one independent union
//! per node, which is how the GPU updates a hull each frame a deformation
//! changes; the CPU runs the same refit (docs/design.md, "Frame budget").

use glam::DVec3;
use obvhs::BvhBuildParams;
use obvhs::bvh2::builder::build_bvh2_from_tris;
use obvhs::triangle::Triangle;
use obvhs_glam::Vec3A;

use crate::math::Aabb;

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

/// A two-wide BVH over a hull's triangles. Children come after their parent,
/// siblings side by side, and node `i` covers `prims[ranges[i][0]..ranges[i][1]]`.
/// Walked without a stack: from a node whose box is missed, or a leaf, go to
/// `escape[i]` (the next node after its subtree; `nodes.len()` ends the walk).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HullBvh {
    /// Nodes, root first.
    pub nodes: Vec<BvhNode>,
    /// Per node, the run `[start, end)` of `prims` under it.
    pub ranges: Vec<[u32; 2]>,
    /// Per node, where the walk goes when the node's subtree is done.
    pub escape: Vec<u32>,
    /// Triangle indices, in leaf order.
    pub prims: Vec<u32>,
}

/// A box in `f32` that contains the `f64` box: rounded outward.
fn outward(b: &Aabb) -> ([f32; 3], [f32; 3]) {
    if b.is_empty() {
        return ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    }
    let down = |v: f64| {
        let f = v as f32;
        if f as f64 > v { f.next_down() } else { f }
    };
    let up = |v: f64| {
        let f = v as f32;
        if (f as f64) < v { f.next_up() } else { f }
    };
    (b.min.to_array().map(down), b.max.to_array().map(up))
}

/// The triangle's box, or an empty one when a vertex is not finite (the
/// triangle is then skipped by traversal, as on the GPU).
pub(super) fn triangle_box(world: &[DVec3], t: [u32; 3]) -> Aabb {
    let p = t.map(|i| world[i as usize]);
    if p.iter().all(|&v| super::subdivide::representable(v)) { Aabb::from_points(p) } else { Aabb::EMPTY }
}

impl HullBvh {
    /// Builds the BVH of `triangles` at `world` (non-finite triangles get empty boxes).
    pub fn build(world: &[DVec3], triangles: &[[u32; 3]]) -> Self {
        if triangles.is_empty() {
            return HullBvh::default();
        }
        let v = |i: u32| {
            let p = world[i as usize];
            let p = if super::subdivide::representable(p) { p.as_vec3() } else { glam::Vec3::ZERO };
            Vec3A::new(p.x, p.y, p.z)
        };
        let tris: Vec<Triangle> =
            triangles.iter().map(|t| Triangle { v0: v(t[0]), v1: v(t[1]), v2: v(t[2]) }).collect();
        let built = build_bvh2_from_tris(&tris, BvhBuildParams::fast_build(), &mut Default::default());
        // Re-lay the nodes depth first, so each subtree's leaves are contiguous.
        let mut out = HullBvh::default();
        let empty = BvhNode { prim_count: 0, first_index: 0, min: [0.0; 3], max: [0.0; 3] };
        out.nodes.push(empty);
        out.ranges.push([0, 0]);
        let mut stack = vec![(0usize, 0usize)];
        while let Some((old, new)) = stack.pop() {
            let n = &built.nodes[old];
            if n.prim_count > 0 {
                let start = out.prims.len() as u32;
                let first = n.first_index as usize;
                out.prims.extend_from_slice(&built.primitive_indices[first..first + n.prim_count as usize]);
                out.nodes[new] = BvhNode { prim_count: n.prim_count, first_index: start, ..empty };
                out.ranges[new] = [start, out.prims.len() as u32];
            } else {
                let child = out.nodes.len();
                out.nodes.extend([empty, empty]);
                out.ranges.extend([[0, 0], [0, 0]]);
                out.nodes[new].first_index = child as u32;
                // The left child is popped first: leaves come out in order.
                stack.push((n.first_index as usize + 1, child + 1));
                stack.push((n.first_index as usize, child));
            }
        }
        // The walk's escape links: a first child escapes to its sibling, a
        // second child where its parent does (parents come first).
        out.escape = vec![out.nodes.len() as u32; out.nodes.len()];
        for i in 0..out.nodes.len() {
            if out.nodes[i].prim_count == 0 {
                let c = out.nodes[i].first_index as usize;
                out.escape[c] = c as u32 + 1;
                out.escape[c + 1] = out.escape[i];
            }
        }
        // Inner ranges from their children (children come after parents).
        for i in (0..out.nodes.len()).rev() {
            if out.nodes[i].prim_count == 0 {
                let c = out.nodes[i].first_index as usize;
                out.ranges[i] = [out.ranges[c][0], out.ranges[c + 1][1]];
            }
        }
        out.refit(world, triangles);
        out
    }

    /// New boxes for new vertex positions, the topology kept: each node's box
    /// is the union of its triangles' boxes (the GPU's `refit_nodes`).
    pub fn refit(&mut self, world: &[DVec3], triangles: &[[u32; 3]]) {
        let mut boxes = vec![Aabb::EMPTY; self.nodes.len()];
        for i in (0..self.nodes.len()).rev() {
            let n = self.nodes[i];
            boxes[i] = if n.prim_count > 0 {
                let [a, b] = self.ranges[i];
                self.prims[a as usize..b as usize]
                    .iter()
                    .fold(Aabb::EMPTY, |acc, &t| acc.union(&triangle_box(world, triangles[t as usize])))
            } else {
                let c = n.first_index as usize;
                boxes[c].union(&boxes[c + 1])
            };
            (self.nodes[i].min, self.nodes[i].max) = outward(&boxes[i]);
        }
    }

    /// Candidate triangles whose boxes the ray `o + t·d` (`t > 0`) meets, by
    /// the stackless walk the GPU uses (`hull.wgsl`).
    pub fn candidates(&self, o: DVec3, d: DVec3, mut visit: impl FnMut(u32)) {
        let inv = d.recip();
        let mut i = 0;
        while i < self.nodes.len() {
            let n = &self.nodes[i];
            let lo = DVec3::from_array(n.min.map(f64::from));
            let hi = DVec3::from_array(n.max.map(f64::from));
            let (ta, tb) = ((lo - o) * inv, (hi - o) * inv);
            let (t0, t1) = (ta.min(tb).max_element(), ta.max(tb).min_element());
            // NaN (a ray in a box's face plane) counts as a hit: candidates only.
            if t0 > t1 || t1 <= 0.0 {
                i = self.escape[i] as usize;
                continue;
            }
            if n.prim_count == 0 {
                i = n.first_index as usize;
                continue;
            }
            let first = n.first_index as usize;
            for &p in &self.prims[first..first + n.prim_count as usize] {
                visit(p);
            }
            i = self.escape[i] as usize;
        }
    }
}
