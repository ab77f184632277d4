//! Free-form deformation (Sederberg & Parry 1986): a trivariate Bernstein
//! lattice over a box.

use glam::{DMat3, DVec3, UVec3};
use serde::{Deserialize, Serialize};

use super::Deformation;
use super::error::{DeformError, require};

/// A Bernstein lattice of `resolution` control points over the box
/// `[min, max]`. Each control point is offset from its regular position by a
/// displacement; inside the box `D(x̂) = x̂ + Σ Bᵢ(s)Bⱼ(t)Bₖ(u) dᵢⱼₖ` (the
/// regular lattice reproduces the identity). Outside, each axis's basis
/// continues along its tangent at the box face, so `D` and `J` are
/// continuous everywhere, and a lattice may be fitted as tightly around its
/// shape as an artist likes.
///
/// In RON only the moved control points are listed:
/// `(min: (-1,-1,-1), max: (1,1,1), resolution: (3,3,3), moves: [(index: (2,2,1), offset: (0.5,0,0))])`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "reflect", derive(bevy_reflect::Reflect), reflect(Clone, Debug, PartialEq))]
#[serde(try_from = "FfdSpec", into = "FfdSpec")]
pub struct FfdLattice {
    /// Lower corner of the lattice box.
    pub min: DVec3,
    /// Upper corner.
    pub max: DVec3,
    /// Control points per axis, each in `2..=16` (degree + 1).
    pub resolution: UVec3,
    /// One displacement per control point, `x` fastest, then `y`, then `z`.
    pub displacements: Vec<DVec3>,
}

/// Largest number of control points per axis.
pub const MAX_FFD_RESOLUTION: u32 = 16;

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FfdSpec {
    min: DVec3,
    max: DVec3,
    resolution: UVec3,
    #[serde(default)]
    moves: Vec<LatticeMove>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LatticeMove {
    index: UVec3,
    offset: DVec3,
}

impl TryFrom<FfdSpec> for FfdLattice {
    type Error = DeformError;
    fn try_from(s: FfdSpec) -> Result<Self, DeformError> {
        let mut lattice = FfdLattice { min: s.min, max: s.max, resolution: s.resolution, displacements: Vec::new() };
        lattice.check_box("Lattice")?;
        lattice.displacements = vec![DVec3::ZERO; lattice.len()];
        for (i, m) in s.moves.iter().enumerate() {
            let at = format!("Lattice.moves[{i}]");
            require(m.index.cmplt(s.resolution).all(), &at, "index", || {
                format!("must be below resolution {}, got {}", s.resolution, m.index)
            })?;
            require(m.offset.is_finite(), &at, "offset", || format!("must be finite, got {}", m.offset))?;
            let k = lattice.index(m.index);
            lattice.displacements[k] += m.offset;
        }
        Ok(lattice)
    }
}

impl From<FfdLattice> for FfdSpec {
    fn from(l: FfdLattice) -> Self {
        let r = l.resolution;
        let mut moves = Vec::new();
        for z in 0..r.z {
            for y in 0..r.y {
                for x in 0..r.x {
                    let index = UVec3::new(x, y, z);
                    let offset = l.displacements[l.index(index)];
                    if offset != DVec3::ZERO {
                        moves.push(LatticeMove { index, offset });
                    }
                }
            }
        }
        FfdSpec { min: l.min, max: l.max, resolution: l.resolution, moves }
    }
}

impl FfdLattice {
    /// A regular (identity) lattice.
    pub fn new(min: DVec3, max: DVec3, resolution: UVec3) -> Self {
        let n = (resolution.x * resolution.y * resolution.z) as usize;
        FfdLattice { min, max, resolution, displacements: vec![DVec3::ZERO; n] }
    }

    fn len(&self) -> usize {
        (self.resolution.x * self.resolution.y * self.resolution.z) as usize
    }

    /// The storage index of control point `(i, j, k)`.
    pub fn index(&self, ijk: UVec3) -> usize {
        (ijk.x + self.resolution.x * (ijk.y + self.resolution.y * ijk.z)) as usize
    }

    /// The rest position of control point `(i, j, k)`.
    pub fn rest_point(&self, ijk: UVec3) -> DVec3 {
        Self::grid_point(self.min, self.max, self.resolution, ijk)
    }

    /// The rest position of control point `(i, j, k)` of a lattice over
    /// `min..max` with `resolution` points per axis (each at least 2).
    pub fn grid_point(min: DVec3, max: DVec3, resolution: UVec3, ijk: UVec3) -> DVec3 {
        let t = ijk.as_dvec3() / (resolution - UVec3::ONE).as_dvec3();
        min + (max - min) * t
    }

    /// Moves control point `(i, j, k)` by `offset` (adds to its displacement).
    pub fn displace(&mut self, ijk: UVec3, offset: DVec3) {
        let k = self.index(ijk);
        self.displacements[k] += offset;
    }

    fn check_box(&self, path: &str) -> Result<(), DeformError> {
        require(self.min.is_finite() && self.max.is_finite() && self.max.cmpgt(self.min).all(), path, "max", || {
            format!("the box must be finite with max > min on every axis, got {} .. {}", self.min, self.max)
        })?;
        require(
            self.resolution.cmpge(UVec3::splat(2)).all()
                && self.resolution.cmple(UVec3::splat(MAX_FFD_RESOLUTION)).all(),
            path,
            "resolution",
            || format!("each axis needs 2..={MAX_FFD_RESOLUTION} control points, got {}", self.resolution),
        )
    }

    /// Checks the parameters; `path` prefixes the error location.
    pub fn validate(&self, path: &str) -> Result<(), DeformError> {
        self.check_box(path)?;
        require(self.displacements.len() == self.len(), path, "displacements", || {
            format!("needs {} entries (one per control point), got {}", self.len(), self.displacements.len())
        })?;
        require(self.displacements.iter().all(|d| d.is_finite()), path, "displacements", || {
            "must be finite".to_string()
        })
    }
}

/// Bernstein basis values and derivatives (w.r.t. `s`) of degree `n` at `s`.
fn bernstein(n: usize, s: f64, values: &mut [f64], derivs: &mut [f64]) {
    // Values of degree n−1 give the derivatives: B'ᵢⁿ = n(Bᵢ₋₁ⁿ⁻¹ − Bᵢⁿ⁻¹).
    let mut lower = [0.0f64; MAX_FFD_RESOLUTION as usize];
    basis(n - 1, s, &mut lower);
    basis(n, s, values);
    for i in 0..=n {
        let left = if i > 0 { lower[i - 1] } else { 0.0 };
        let right = if i < n { lower[i] } else { 0.0 };
        derivs[i] = n as f64 * (left - right);
    }
}

/// de Casteljau-style recurrence: stable and exact for the basis.
fn basis(n: usize, s: f64, out: &mut [f64]) {
    out[0] = 1.0;
    for d in 1..=n {
        let mut prev = 0.0;
        for v in out.iter_mut().take(d) {
            let old = *v;
            *v = prev + (1.0 - s) * old;
            prev = s * old;
        }
        out[d] = prev;
    }
}

impl Deformation for FfdLattice {
    fn apply_with_jacobian(&self, x: DVec3) -> (DVec3, DMat3) {
        let size = self.max - self.min;
        let raw = (x - self.min) / size;
        let st = raw.clamp(DVec3::ZERO, DVec3::ONE);
        // Outside the box each axis's basis continues along its tangent at the
        // face, `Bᵢ(s) ≈ Bᵢ(s₀) + Bᵢ′(s₀)(s − s₀)`: the tensor product of C¹
        // functions is C¹, so J is continuous across faces, edges and corners
        // (keeping the face's displacement instead makes J jump there, where
        // NLST's error control cannot step: docs/method.md, "C¹ deformers").
        let beyond = raw - st;
        const N: usize = MAX_FFD_RESOLUTION as usize;
        let (mut b, mut db) = ([[0.0; N]; 3], [[0.0; N]; 3]);
        let r = self.resolution;
        for axis in 0..3 {
            let n = r[axis] as usize;
            bernstein(n - 1, st[axis], &mut b[axis], &mut db[axis]);
            for i in 0..n {
                b[axis][i] += db[axis][i] * beyond[axis];
            }
        }
        let mut u = DVec3::ZERO;
        let mut du = DMat3::ZERO;
        let mut k = 0;
        for iz in 0..r.z as usize {
            for iy in 0..r.y as usize {
                for ix in 0..r.x as usize {
                    let d = self.displacements[k];
                    k += 1;
                    if d == DVec3::ZERO {
                        continue;
                    }
                    let w = b[0][ix] * b[1][iy] * b[2][iz];
                    u += d * w;
                    let g = DVec3::new(
                        db[0][ix] * b[1][iy] * b[2][iz],
                        b[0][ix] * db[1][iy] * b[2][iz],
                        b[0][ix] * b[1][iy] * db[2][iz],
                    ) / size;
                    du += crate::math::outer(d, g);
                }
            }
        }
        (x + u, DMat3::IDENTITY + du)
    }
}
