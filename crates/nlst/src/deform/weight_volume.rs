//! Skinning weights baked into a grid: at each grid vertex the few strongest
//! joints, blended by the quadratic B-spline of the 3×3×3 nearest vertices.
//! Per sample this costs 27 vertices × [`VOLUME_JOINTS`] entries whatever the
//! skeleton's size, and the weights can come from anywhere: a skinned mesh's
//! vertex weights, or the bone falloff.
//!
//! The B-spline basis `b_v` sums to one, so `wⱼ(x) = Σ_v b_v(x)·w_{v,j}` does
//! too; `∇wⱼ = Σ_v ∇b_v·w_{v,j}` is exact, and continuous: trilinear weights
//! would make `J` jump on every cell face, where NLST's error control cannot
//! step across (the error per unit length of a jump does not shrink with the step).

use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::error::{DeformError, require};

/// Joints kept per grid vertex (the strongest; the rest is renormalised away).
pub const VOLUME_JOINTS: usize = 4;

/// The finest volume accepted, vertices per axis.
pub const MAX_VOLUME_RESOLUTION: u32 = 128;

/// One grid vertex's joints: `(joint index, weight)`, weights summing to one,
/// unused slots `(0, 0.0)`.
pub type VertexWeights = [(u32, f32); VOLUME_JOINTS];

/// A box-shaped grid of skinning weights in rest space. Outside the box the
/// weights of the nearest face point hold; the field's normal derivative is
/// zero on the faces, so this extension is C¹.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WeightVolume {
    /// The grid's lowest corner.
    pub min: DVec3,
    /// Spacing of grid vertices.
    pub cell: f64,
    /// Vertices per axis, each at least 2.
    pub dims: [u32; 3],
    /// Per vertex, x fastest, then y, then z.
    pub weights: Vec<VertexWeights>,
}

impl WeightVolume {
    /// Checks the grid against a skeleton of `joint_count` joints.
    pub fn validate(&self, path: &str, joint_count: usize) -> Result<(), DeformError> {
        require(self.min.is_finite(), path, "min", || format!("must be finite, got {}", self.min))?;
        require(self.cell.is_finite() && self.cell > 0.0, path, "cell", || {
            format!("must be a finite number > 0, got {}", self.cell)
        })?;
        require(self.dims.iter().all(|&d| (2..=MAX_VOLUME_RESOLUTION).contains(&d)), path, "dims", || {
            format!("each must be in 2..={MAX_VOLUME_RESOLUTION}, got {:?}", self.dims)
        })?;
        let n = self.dims.iter().map(|&d| d as usize).product::<usize>();
        require(self.weights.len() == n, path, "weights", || {
            format!("needs {n} vertices for dims {:?}, got {}", self.dims, self.weights.len())
        })?;
        for (i, v) in self.weights.iter().enumerate() {
            let sum: f32 = v.iter().map(|e| e.1).sum();
            require(
                v.iter().all(|&(j, w)| w.is_finite() && w >= 0.0 && (w == 0.0 || (j as usize) < joint_count))
                    && (sum - 1.0).abs() < 1e-3,
                path,
                &format!("weights[{i}]"),
                || format!("must be non-negative, sum to 1 and name joints below {joint_count}, got {v:?}"),
            )?;
        }
        Ok(())
    }

    /// A grid of `resolution` vertices along the longest axis of `[min, max]`,
    /// each vertex given the strongest joints of `weights_at` there.
    pub fn bake(
        min: DVec3,
        max: DVec3,
        resolution: u32,
        weights_at: impl Fn(DVec3) -> Vec<(u32, f64)> + Sync,
    ) -> WeightVolume {
        let resolution = resolution.clamp(2, MAX_VOLUME_RESOLUTION);
        let extent = (max - min).max(DVec3::splat(1e-9));
        let cell = extent.max_element() / (resolution - 1) as f64;
        let dims = ((extent / cell).ceil().as_uvec3() + 1).max(glam::UVec3::splat(2)).to_array();
        let dims = dims.map(|d| d.min(MAX_VOLUME_RESOLUTION));
        let n = dims.iter().map(|&d| d as usize).product::<usize>();
        let weights = (0..n)
            .into_par_iter()
            .map(|i| {
                let (x, y, z) =
                    (i % dims[0] as usize, (i / dims[0] as usize) % dims[1] as usize, i / (dims[0] * dims[1]) as usize);
                strongest(weights_at(min + DVec3::new(x as f64, y as f64, z as f64) * cell))
            })
            .collect();
        WeightVolume { min, cell, dims, weights }
    }

    /// Bakes a skinned mesh's vertex weights: each grid vertex blends the
    /// weights of its `neighbours` nearest mesh vertices by inverse squared
    /// distance. `joints[i]`/`weights[i]` are vertex `i`'s four influences.
    pub fn from_mesh(
        positions: &[DVec3],
        joints: &[[u32; 4]],
        weights: &[[f32; 4]],
        resolution: u32,
        padding: f64,
    ) -> Option<WeightVolume> {
        if positions.is_empty() || positions.len() != joints.len() || positions.len() != weights.len() {
            return None;
        }
        let (lo, hi) =
            positions.iter().fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
        if !lo.is_finite() || !hi.is_finite() {
            return None;
        }
        const NEIGHBOURS: usize = 8;
        Some(WeightVolume::bake(lo - DVec3::splat(padding), hi + DVec3::splat(padding), resolution, |p| {
            let mut near: Vec<(f64, usize)> =
                positions.iter().enumerate().map(|(i, q)| (p.distance_squared(*q), i)).collect();
            let k = NEIGHBOURS.min(near.len());
            near.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
            let mut out: Vec<(u32, f64)> = Vec::new();
            for &(d2, i) in &near[..k] {
                let s = 1.0 / (d2 + 1e-12);
                for e in 0..4 {
                    if weights[i][e] > 0.0 {
                        out.push((joints[i][e], s * weights[i][e] as f64));
                    }
                }
            }
            out
        }))
    }

    /// The weights at `x` as `(joint, wⱼ, ∇wⱼ)`, one entry per joint.
    pub fn weights_at(&self, x: DVec3) -> Vec<(usize, f64, DVec3)> {
        let dims = self.dims.map(|d| d as usize);
        let q = (x - self.min) / self.cell;
        let hi = DVec3::new(dims[0] as f64 - 1.0, dims[1] as f64 - 1.0, dims[2] as f64 - 1.0);
        let qc = q.clamp(DVec3::ZERO, hi);
        // Outside the box along an axis the weights do not change along it.
        let inside = DVec3::select(q.cmpeq(qc), DVec3::ONE, DVec3::ZERO);
        let centre = qc.round();
        let basis: [[(f64, f64); 3]; 3] = std::array::from_fn(|k| quadratic_bspline(qc[k] - centre[k]));
        let mut out: Vec<(usize, f64, DVec3)> = Vec::with_capacity(8);
        for dz in 0..3 {
            for dy in 0..3 {
                for dx in 0..3 {
                    let d = [dx, dy, dz];
                    let b = basis[0][dx].0 * basis[1][dy].0 * basis[2][dz].0;
                    let gb = DVec3::new(
                        basis[0][dx].1 * basis[1][dy].0 * basis[2][dz].0,
                        basis[0][dx].0 * basis[1][dy].1 * basis[2][dz].0,
                        basis[0][dx].0 * basis[1][dy].0 * basis[2][dz].1,
                    ) * inside
                        / self.cell;
                    let index = |k: usize| mirrored(centre[k] as i64 + d[k] as i64 - 1, dims[k] as i64);
                    let v = index(0) + dims[0] * (index(1) + dims[1] * index(2));
                    for &(j, w) in &self.weights[v] {
                        if w == 0.0 {
                            continue;
                        }
                        let (w, j) = (w as f64, j as usize);
                        match out.iter_mut().find(|e| e.0 == j) {
                            Some(e) => {
                                e.1 += b * w;
                                e.2 += gb * w;
                            }
                            None => out.push((j, b * w, gb * w)),
                        }
                    }
                }
            }
        }
        out
    }
}

/// A tap index past the border mirrors about the border vertex (−1 → 1,
/// n → n − 2): the field's normal derivative is then zero on every face, so
/// the constant extension outside the box is C¹ (repeating the border vertex
/// instead would make `∇w`, and so `J`, jump on the faces).
fn mirrored(i: i64, n: i64) -> usize {
    let top = n - 1;
    (if i < 0 {
        -i
    } else if i > top {
        2 * top - i
    } else {
        i
    })
    .clamp(0, top) as usize
}

/// The quadratic B-spline's three weights and their derivatives at offset
/// `u ∈ [−½, ½]` from the nearest vertex, for the vertices at −1, 0, +1.
fn quadratic_bspline(u: f64) -> [(f64, f64); 3] {
    [(0.5 * (0.5 - u) * (0.5 - u), u - 0.5), (0.75 - u * u, -2.0 * u), (0.5 * (0.5 + u) * (0.5 + u), 0.5 + u)]
}

/// The [`VOLUME_JOINTS`] largest weights (merged per joint), normalised.
fn strongest(mut weights: Vec<(u32, f64)>) -> VertexWeights {
    weights.sort_by_key(|w| w.0);
    let mut merged: Vec<(u32, f64)> = Vec::new();
    for (j, w) in weights {
        match merged.last_mut() {
            Some(last) if last.0 == j => last.1 += w,
            _ => merged.push((j, w)),
        }
    }
    merged.retain(|w| w.1 > 0.0 && w.1.is_finite());
    merged.sort_by(|a, b| b.1.total_cmp(&a.1));
    merged.truncate(VOLUME_JOINTS);
    let sum: f64 = merged.iter().map(|w| w.1).sum();
    let mut out = [(0u32, 0.0f32); VOLUME_JOINTS];
    if sum <= 0.0 {
        out[0] = (0, 1.0);
        return out;
    }
    // Round in f32, then put the rounding error on the strongest joint so the
    // stored weights sum to one.
    for (slot, (j, w)) in out.iter_mut().zip(&merged) {
        *slot = (*j, (w / sum) as f32);
    }
    let err: f32 = 1.0 - out.iter().map(|e| e.1).sum::<f32>();
    out[0].1 += err;
    out
}
