//! Barr's (1984) twist and bend: analytic warps with closed-form Jacobians.

use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

use super::Deformation;
use super::error::{DeformError, require};
use crate::math::outer;

/// Rotates space about an axis by an angle growing linearly along it:
/// `θ = rate · ((x̂ − origin)·axis)`. Volume preserving (`det J = 1`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "reflect", derive(bevy_reflect::Reflect), reflect(Clone, Debug, PartialEq))]
#[serde(deny_unknown_fields)]
pub struct TwistWarp {
    /// A point on the axis.
    pub origin: DVec3,
    /// Axis direction (normalised on use), non-zero.
    pub axis: DVec3,
    /// Radians of twist per unit length along the axis.
    pub rate: f64,
}

impl TwistWarp {
    /// Checks the parameters; `path` prefixes the error location.
    pub fn validate(&self, path: &str) -> Result<(), DeformError> {
        require(self.origin.is_finite(), path, "origin", || format!("must be finite, got {}", self.origin))?;
        require(self.axis.is_finite() && self.axis.length() > 1e-12, path, "axis", || {
            format!("must be a finite non-zero vector, got {}", self.axis)
        })?;
        require(self.rate.is_finite(), path, "rate", || format!("must be finite, got {}", self.rate))
    }
}

impl Deformation for TwistWarp {
    fn apply_with_jacobian(&self, x: DVec3) -> (DVec3, DMat3) {
        let a = self.axis.normalize();
        let r = x - self.origin;
        let theta = self.rate * r.dot(a);
        let rot = DMat3::from_quat(DQuat::from_axis_angle(a, theta));
        let rr = rot * r;
        // ∂(R(θ) r)/∂x̂ = R + (dR/dθ · r) ∇θᵀ, with dR/dθ · r = a × (R r).
        let j = rot + outer(a.cross(rr), a * self.rate);
        (self.origin + rr, j)
    }
}

/// Bends space about an axis: the line through `origin` along `axis` becomes a
/// circular arc of `curvature` bending toward `toward`. In the frame
/// `(e₁ = toward, e₂ = axis, e₃ = e₁ × e₂)`, with `θ = κ s(y)`:
/// `X = x cos θ + (1 − cos θ)/κ + (y − s) sin θ`,
/// `Y = (1/κ − x) sin θ + (y − s) cos θ`, `Z = z`.
///
/// Without a [`BendRegion`], `s = y` (Barr's bend of the whole line) and
/// `det J = 1 − κx`: space folds where `x ≥ 1/κ` (the centre of curvature),
/// and the bent axis overlaps itself once `|κy| > π`. With one, `s` is the
/// arc length bent so far: the curvature acts inside the region, fades
/// linearly over its ramps, and beyond them the line continues straight (a
/// rigid continuation), so `det J = 1 − κ x s′(y)` and a bend of any angle
/// leaves the rest of the shape unbent. `s′` is continuous, so `J` is too.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "reflect", derive(bevy_reflect::Reflect), reflect(Clone, Debug, PartialEq))]
#[serde(deny_unknown_fields)]
pub struct BendWarp {
    /// A point on the bent line (it stays fixed).
    pub origin: DVec3,
    /// Direction of the line, non-zero.
    pub axis: DVec3,
    /// Direction the line bends toward; non-parallel to `axis` (made
    /// perpendicular on use).
    pub toward: DVec3,
    /// Curvature `κ = 1/radius`, finite; 0 is the identity.
    pub curvature: f64,
    /// Where along the axis the bend acts; `None` bends the whole line.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub region: Option<BendRegion>,
}

/// The part of a [`BendWarp`]'s axis that bends, in distances along the axis
/// from its origin: full curvature on `[start, end]`, fading linearly to none
/// over `ramp` beyond each end (a ramp keeps `J` continuous: a curvature that
/// stops at once, as in Barr's bend region, makes `J` jump there).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "reflect", derive(bevy_reflect::Reflect), reflect(Clone, Debug, PartialEq))]
#[serde(deny_unknown_fields)]
pub struct BendRegion {
    /// Where full curvature begins, `start < end`.
    pub start: f64,
    /// Where full curvature ends.
    pub end: f64,
    /// Length over which the curvature fades beyond each end, `> 0`.
    pub ramp: f64,
}

impl BendRegion {
    /// `(s(y), s′(y))`: the length of axis bent between the origin and `y`,
    /// and the curvature fraction at `y` (1 inside, 0 beyond the ramps).
    pub fn bent_length(&self, y: f64) -> (f64, f64) {
        let w = self.ramp;
        // The rise over [start − w, start], the full part, the fall over
        // [end, end + w]: each term is bounded by its own length, so this stays
        // accurate in f32 for ramps far shorter than the region.
        let profile = |y: f64| {
            let rise = (y - self.start + w).clamp(0.0, w);
            let fall = (y - self.end).clamp(0.0, w);
            let full = y.clamp(self.start, self.end) - self.start;
            (rise * rise / (2.0 * w) + full + fall - fall * fall / (2.0 * w), (rise - fall) / w)
        };
        let (s, ds) = profile(y);
        (s - profile(0.0).0, ds)
    }
}

impl BendWarp {
    /// Checks the parameters; `path` prefixes the error location.
    pub fn validate(&self, path: &str) -> Result<(), DeformError> {
        require(self.origin.is_finite(), path, "origin", || format!("must be finite, got {}", self.origin))?;
        require(self.axis.is_finite() && self.axis.length() > 1e-12, path, "axis", || {
            format!("must be a finite non-zero vector, got {}", self.axis)
        })?;
        let a = self.axis.normalize_or_zero();
        require(
            self.toward.is_finite() && (self.toward - a * self.toward.dot(a)).length() > 1e-9,
            path,
            "toward",
            || format!("must be finite and not parallel to axis, got {}", self.toward),
        )?;
        require(self.curvature.is_finite(), path, "curvature", || format!("must be finite, got {}", self.curvature))?;
        if let Some(r) = &self.region {
            let at = format!("{path}.region");
            require(r.start.is_finite() && r.end.is_finite() && r.start < r.end, &at, "end", || {
                format!("start and end must be finite with start < end, got {} .. {}", r.start, r.end)
            })?;
            require(r.ramp.is_finite() && r.ramp > 0.0, &at, "ramp", || {
                format!("must be a finite number > 0 (a curvature that stops at once makes J jump), got {}", r.ramp)
            })?;
        }
        Ok(())
    }

    /// The bend's frame `(e₁ = toward ⊥ axis, e₂ = axis, e₃ = e₁ × e₂)`, as columns.
    pub(crate) fn frame(&self) -> DMat3 {
        let e2 = self.axis.normalize();
        let e1 = (self.toward - e2 * self.toward.dot(e2)).normalize();
        DMat3::from_cols(e1, e2, e1.cross(e2))
    }
}

/// `sin θ / θ` and `(1 − cos θ)/θ`, stable at `θ → 0`.
fn sinc_pair(theta: f64) -> (f64, f64) {
    if theta.abs() < 1e-4 {
        let t2 = theta * theta;
        (1.0 - t2 / 6.0, theta * (0.5 - t2 / 24.0))
    } else {
        (theta.sin() / theta, (1.0 - theta.cos()) / theta)
    }
}

impl Deformation for BendWarp {
    fn apply_with_jacobian(&self, p: DVec3) -> (DVec3, DMat3) {
        let e = self.frame();
        let l = e.transpose() * (p - self.origin);
        let k = self.curvature;
        let (bent, ds) = self.region.map_or((l.y, 1.0), |r| r.bent_length(l.y));
        let theta = k * bent;
        let (s, c) = theta.sin_cos();
        let (sinc, cosc) = sinc_pair(theta);
        // (1 − cos θ)/κ = s·cosc and sin θ/κ = s·sinc keep κ = 0 exact; the
        // straight part beyond the bend runs along the tangent (sin θ, cos θ).
        let straight = l.y - bent;
        let local = DVec3::new(l.x * c + bent * cosc + straight * s, bent * sinc - l.x * s + straight * c, l.z);
        let g = 1.0 - k * l.x * ds;
        let n = k * ds * straight;
        let jl = DMat3::from_cols(DVec3::new(c, -s, 0.0), DVec3::new(g * s + n * c, g * c - n * s, 0.0), DVec3::Z);
        (self.origin + e * local, e * jl * e.transpose())
    }
}
