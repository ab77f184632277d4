//! Regularized Kelvinlets (de Goes & James 2017): closed-form elastic brushes.
//!
//! Regularized Kelvinlet brushes are subject to US patent 10,586,401.
//!
//! Each brush is normalised to the user's number at its centre (tip
//! displacement, rotation, scale rate or strain), so the shear modulus cancels
//! and only the Poisson ratio shapes the response; this file uses `a = 1`
//! (`μ = 1/(4π)`), `b = a / (4(1 − ν))`.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

use super::Deformation;
use super::error::{DeformError, require};
use crate::math::{frobenius, outer, skew};

/// What a Kelvinlet brush does at its centre.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "reflect", derive(bevy_reflect::Reflect), reflect(Clone, Debug, PartialEq))]
#[serde(deny_unknown_fields)]
pub enum KelvinletBrush {
    /// Moves the centre by `displacement`, dragging space elastically.
    Grab {
        /// The displacement of the brush centre.
        displacement: DVec3,
    },
    /// Rotates space about the centre: `rotation` is axis × angle (radians) at
    /// the centre, fading with distance.
    Twist {
        /// Axis-angle rotation vector at the centre.
        rotation: DVec3,
    },
    /// Expands (`rate > 0`) or shrinks space about the centre: `u ≈ rate · r`
    /// near it. Needs a Poisson ratio below 0.5 (an incompressible medium does
    /// not scale).
    Scale {
        /// Relative growth per unit length at the centre.
        rate: f64,
    },
    /// Squeezes along some axes and stretches along others: `u ≈ S r` near the
    /// centre, `S` symmetric and traceless.
    Pinch {
        /// The strain `S` at the centre (column-major), symmetric, traceless.
        strain: DMat3,
    },
}

/// How fast a brush fades with distance `d` from its centre.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "reflect", derive(bevy_reflect::Reflect), reflect(Clone, Debug, PartialEq))]
pub enum KelvinletFalloff {
    /// One Kelvinlet of radius `ε`: fades as `1/d` (grab) or `1/d²`.
    #[default]
    Single,
    /// `u_ε − u_2ε`: the far field cancels to the next order (grab `1/d³`).
    BiScale,
    /// `5u_ε − 8u_2ε + 3u_3ε`: two orders cancel (grab `1/d⁵`).
    TriScale,
}

impl KelvinletFalloff {
    /// The radius multiples and weights of the combination.
    fn terms(self) -> &'static [(f64, f64)] {
        match self {
            KelvinletFalloff::Single => &[(1.0, 1.0)],
            KelvinletFalloff::BiScale => &[(1.0, 1.0), (2.0, -1.0)],
            // Weights with Σw = 0 and Σw·εᵢ² = 0 for εᵢ = ε, 2ε, 3ε.
            KelvinletFalloff::TriScale => &[(1.0, 5.0), (2.0, -8.0), (3.0, 3.0)],
        }
    }
}

fn default_poisson() -> f64 {
    0.4
}

fn one() -> u32 {
    1
}

/// A regularized Kelvinlet brush.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "reflect", derive(bevy_reflect::Reflect), reflect(Clone, Debug, PartialEq))]
#[serde(deny_unknown_fields)]
pub struct Kelvinlet {
    /// The brush centre (rest space of this layer).
    pub center: DVec3,
    /// The regularization radius `ε` > 0: the brush's size.
    pub radius: f64,
    /// Poisson ratio `ν` in `[0, 0.5]`; 0.5 is incompressible.
    #[serde(default = "default_poisson")]
    pub poisson_ratio: f64,
    /// Distance falloff.
    #[serde(default)]
    pub falloff: KelvinletFalloff,
    /// Applies the brush as this many small steps (each `x + u/k`, a grab's
    /// centre following its tip), which keeps large motions fold-free; 1 to 64.
    #[serde(default = "one")]
    pub steps: u32,
    /// What the brush does.
    pub brush: KelvinletBrush,
}

/// Largest `steps` accepted.
pub const MAX_KELVINLET_STEPS: u32 = 64;

/// The radii a brush accepts.
pub const KELVINLET_RADIUS_RANGE: std::ops::RangeInclusive<f64> = 1e-6..=1e6;

const A: f64 = 1.0;

impl Kelvinlet {
    /// A grab brush moving `center` by `displacement`.
    pub fn grab(center: DVec3, radius: f64, displacement: DVec3) -> Self {
        Self::new(center, radius, KelvinletBrush::Grab { displacement })
    }
    /// A twist brush rotating by the axis-angle vector `rotation` at `center`.
    pub fn twist(center: DVec3, radius: f64, rotation: DVec3) -> Self {
        Self::new(center, radius, KelvinletBrush::Twist { rotation })
    }
    /// A scale brush with growth `rate` at `center`.
    pub fn scale(center: DVec3, radius: f64, rate: f64) -> Self {
        Self::new(center, radius, KelvinletBrush::Scale { rate })
    }
    /// A pinch brush: strain `amount·(3 a aᵀ − I)/2` along unit `axis`
    /// (`amount < 0` squeezes along the axis and pushes out across it).
    pub fn pinch(center: DVec3, radius: f64, axis: DVec3, amount: f64) -> Self {
        let a = axis.normalize_or_zero();
        let strain = (outer(a, a) * 3.0 - DMat3::IDENTITY) * (0.5 * amount);
        Self::new(center, radius, KelvinletBrush::Pinch { strain })
    }
    /// A brush with default material (ν = 0.4), single falloff and one step.
    pub fn new(center: DVec3, radius: f64, brush: KelvinletBrush) -> Self {
        Kelvinlet {
            center,
            radius,
            poisson_ratio: default_poisson(),
            falloff: KelvinletFalloff::Single,
            steps: 1,
            brush,
        }
    }
    /// The same brush with another falloff.
    pub fn with_falloff(mut self, falloff: KelvinletFalloff) -> Self {
        self.falloff = falloff;
        self
    }
    /// The same brush applied in `steps` steps.
    pub fn with_steps(mut self, steps: u32) -> Self {
        self.steps = steps;
        self
    }

    fn b(&self) -> f64 {
        A / (4.0 * (1.0 - self.poisson_ratio))
    }

    /// The response at the centre of one Kelvinlet of radius `eps` per unit of
    /// its raw parameter (force, twist vector, scale or pinch matrix).
    fn center_response(&self, eps: f64) -> f64 {
        let b = self.b();
        match self.brush {
            KelvinletBrush::Grab { .. } => (3.0 * A - 2.0 * b) / (2.0 * eps),
            KelvinletBrush::Twist { .. } => -5.0 * A / (2.0 * eps.powi(3)),
            KelvinletBrush::Scale { .. } => 5.0 * (2.0 * b - A) / (2.0 * eps.powi(3)),
            KelvinletBrush::Pinch { .. } => (2.0 * b - 2.5 * A) / eps.powi(3),
        }
    }

    /// `Σ wᵢ c(εᵢ)`: divides the user's number into the raw parameter.
    fn normalisation(&self) -> f64 {
        self.falloff.terms().iter().map(|&(m, w)| w * self.center_response(m * self.radius)).sum()
    }

    /// `Σ wᵢ c(εᵢ)`, for the GPU encoding.
    pub(crate) fn gpu_normalisation(&self) -> f64 {
        self.normalisation()
    }

    /// `(εᵢ, wᵢ)` of the falloff, for the GPU encoding.
    pub(crate) fn gpu_terms(&self) -> Vec<(f64, f64)> {
        self.falloff.terms().iter().map(|&(m, w)| (m * self.radius, w)).collect()
    }

    /// `b = a / (4(1 − ν))` with `a = 1`, for the GPU encoding.
    pub(crate) fn gpu_b(&self) -> f64 {
        self.b()
    }

    /// Checks the parameters; `path` prefixes the error location.
    pub fn validate(&self, path: &str) -> Result<(), DeformError> {
        require(self.center.is_finite(), path, "center", || format!("must be finite, got {}", self.center))?;
        // The GPU evaluates r_ε³ in f32: radii are kept where that is finite.
        require(KELVINLET_RADIUS_RANGE.contains(&self.radius), path, "radius", || {
            format!(
                "must be in [{:e}, {:e}] (its cube must stay finite in f32), got {:e}",
                KELVINLET_RADIUS_RANGE.start(),
                KELVINLET_RADIUS_RANGE.end(),
                self.radius
            )
        })?;
        require((0.0..=0.5).contains(&self.poisson_ratio), path, "poisson_ratio", || {
            format!("must be in [0, 0.5], got {}", self.poisson_ratio)
        })?;
        require((1..=MAX_KELVINLET_STEPS).contains(&self.steps), path, "steps", || {
            format!("must be in 1..={MAX_KELVINLET_STEPS}, got {}", self.steps)
        })?;
        let brush = format!("{path}.brush");
        match &self.brush {
            KelvinletBrush::Grab { displacement } => {
                require(displacement.is_finite(), &brush, "Grab.displacement", || {
                    format!("must be finite, got {displacement}")
                })
            }
            KelvinletBrush::Twist { rotation } => {
                require(rotation.is_finite(), &brush, "Twist.rotation", || format!("must be finite, got {rotation}"))
            }
            KelvinletBrush::Scale { rate } => {
                require(rate.is_finite(), &brush, "Scale.rate", || format!("must be finite, got {rate}"))?;
                require(self.poisson_ratio < 0.499, path, "poisson_ratio", || {
                    format!(
                        "a Scale brush needs a compressible medium (poisson_ratio < 0.499), got {}",
                        self.poisson_ratio
                    )
                })
            }
            KelvinletBrush::Pinch { strain } => {
                let n = frobenius(strain).max(1e-300);
                require(strain.is_finite(), &brush, "Pinch.strain", || "must be finite".to_string())?;
                require(frobenius(&(*strain - strain.transpose())) <= 1e-9 * n, &brush, "Pinch.strain", || {
                    "must be symmetric".to_string()
                })?;
                let trace = strain.x_axis.x + strain.y_axis.y + strain.z_axis.z;
                require(trace.abs() <= 1e-9 * n, &brush, "Pinch.strain", || {
                    format!("must be traceless (trace {trace})")
                })
            }
        }
    }

    /// One step: `x + u(x)/k` about `center`, with its Jacobian.
    fn step(&self, x: DVec3, center: DVec3, fraction: f64) -> (DVec3, DMat3) {
        let r = x - center;
        let b = self.b();
        let scale = fraction / self.normalisation();
        let r2 = r.length_squared();
        let mut u = DVec3::ZERO;
        let mut du = DMat3::ZERO;
        for &(m, w) in self.falloff.terms() {
            let eps = m * self.radius;
            let e2 = eps * eps;
            // 1/r_ε and its powers (deform.wgsl writes the step the same way).
            let i1 = 1.0 / (r2 + e2).sqrt();
            let i2 = i1 * i1;
            let i3 = i2 * i1;
            let i5 = i3 * i2;
            let ws = w * scale;
            match &self.brush {
                KelvinletBrush::Grab { displacement } => {
                    let f = *displacement * ws;
                    let aa = (A - b) * i1 + 0.5 * A * e2 * i3;
                    let da = -(A - b) * i2 - 1.5 * A * e2 * i2 * i2;
                    let bb = b * i3;
                    let rf = r.dot(f);
                    u += f * aa + r * (bb * rf);
                    du += outer(f, r) * (da * i1)
                        + (DMat3::from_diagonal(DVec3::splat(rf)) + outer(r, f)) * bb
                        + outer(r, r) * (rf * (-3.0 * b * i5));
                }
                KelvinletBrush::Twist { rotation } => {
                    let q = *rotation * ws;
                    let (alpha, beta) = alpha_beta(i1, e2);
                    let qr = q.cross(r);
                    u += qr * (-A * alpha);
                    du += (skew(q) * alpha - outer(qr, r) * beta) * (-A);
                }
                KelvinletBrush::Scale { rate } => {
                    let s = rate * ws;
                    let (alpha, beta) = alpha_beta(i1, e2);
                    let c = (2.0 * b - A) * s;
                    u += r * (c * alpha);
                    du += (DMat3::from_diagonal(DVec3::splat(alpha)) - outer(r, r) * beta) * c;
                }
                KelvinletBrush::Pinch { strain } => {
                    let f = *strain * ws;
                    let fr = f * r;
                    let rfr = r.dot(fr);
                    let i6 = i5 * i1;
                    let p = (2.0 * b - A) * i3 - 1.5 * A * e2 * i5;
                    let dp = -3.0 * (2.0 * b - A) * i2 * i2 + 7.5 * A * e2 * i6;
                    let q = -3.0 * b * i5;
                    let dq = 15.0 * b * i6;
                    u += fr * p + r * (q * rfr);
                    du += f * p
                        + outer(fr, r) * (dp * i1)
                        + (DMat3::from_diagonal(DVec3::splat(rfr)) + outer(r, fr * 2.0)) * q
                        + outer(r, r) * (rfr * dq * i1);
                }
            }
        }
        (x + u, DMat3::IDENTITY + du)
    }
}

/// `α = 1/r_ε³ + 3ε²/(2r_ε⁵)` and `β = 3/r_ε⁵ + 15ε²/(2r_ε⁷)`, so that
/// `∇α = −β r`, from `i1 = 1/r_ε`.
fn alpha_beta(i1: f64, e2: f64) -> (f64, f64) {
    let i2 = i1 * i1;
    let i5 = i2 * i2 * i1;
    (i2 * i1 + 1.5 * e2 * i5, 3.0 * i5 + 7.5 * e2 * i5 * i2)
}

impl Deformation for Kelvinlet {
    fn apply_with_jacobian(&self, x: DVec3) -> (DVec3, DMat3) {
        let k = self.steps.max(1);
        let fraction = 1.0 / k as f64;
        let mut p = x;
        let mut j = DMat3::IDENTITY;
        for i in 0..k {
            // A grab's centre follows the tip, so each step pulls from where it is.
            let center = match self.brush {
                KelvinletBrush::Grab { displacement } => self.center + displacement * (i as f64 * fraction),
                _ => self.center,
            };
            let (q, js) = self.step(p, center, fraction);
            p = q;
            j = js * j;
        }
        (p, j)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brushes_do_the_users_number_at_the_centre() {
        let c = DVec3::new(0.2, -0.1, 0.3);
        for falloff in [KelvinletFalloff::Single, KelvinletFalloff::BiScale, KelvinletFalloff::TriScale] {
            let d = DVec3::new(0.3, -0.2, 0.1);
            let g = Kelvinlet::grab(c, 0.5, d).with_falloff(falloff);
            assert!((g.apply(c) - (c + d)).length() < 1e-12, "{falloff:?}");
            // A twist's Jacobian at the centre is I + [θ]×.
            let rot = DVec3::new(0.0, 0.2, 0.0);
            let t = Kelvinlet::twist(c, 0.5, rot).with_falloff(falloff);
            assert!(frobenius(&(t.jacobian(c) - DMat3::IDENTITY - skew(rot))) < 1e-12, "{falloff:?}");
            let s = Kelvinlet::scale(c, 0.5, 0.1).with_falloff(falloff);
            assert!(frobenius(&(s.jacobian(c) - DMat3::IDENTITY * 1.1)) < 1e-12, "{falloff:?}");
            let p = Kelvinlet::pinch(c, 0.5, DVec3::Y, -0.2).with_falloff(falloff);
            let KelvinletBrush::Pinch { strain } = p.brush else { unreachable!() };
            assert!(frobenius(&(p.jacobian(c) - DMat3::IDENTITY - strain)) < 1e-12, "{falloff:?}");
        }
    }

    #[test]
    fn multi_scale_falloff_is_faster() {
        let d = DVec3::new(0.0, 0.5, 0.0);
        let far = DVec3::new(6.0, 0.0, 0.0);
        let u = |f| (Kelvinlet::grab(DVec3::ZERO, 0.5, d).with_falloff(f).apply(far) - far).length();
        let (u1, u2, u3) = (u(KelvinletFalloff::Single), u(KelvinletFalloff::BiScale), u(KelvinletFalloff::TriScale));
        assert!(u1 > 5.0 * u2 && u2 > 5.0 * u3, "{u1} {u2} {u3}");
    }

    #[test]
    fn stepped_grab_still_reaches_its_tip() {
        let d = DVec3::new(0.0, 0.6, 0.0);
        let g = Kelvinlet::grab(DVec3::ZERO, 0.4, d).with_steps(8);
        assert!((g.apply(DVec3::ZERO) - d).length() < 1e-12);
    }

    #[test]
    fn bad_parameters_name_the_field() {
        let mut k = Kelvinlet::grab(DVec3::ZERO, -1.0, DVec3::X);
        assert!(k.validate("deformations[0].Kelvinlet").unwrap_err().path.ends_with(".radius"));
        k.radius = 1.0;
        k.brush = KelvinletBrush::Grab { displacement: DVec3::new(f64::NAN, 0.0, 0.0) };
        assert!(k.validate("k").unwrap_err().path.contains("displacement"));
        let mut s = Kelvinlet::scale(DVec3::ZERO, 1.0, 0.1);
        s.poisson_ratio = 0.5;
        assert!(s.validate("k").is_err());
        let p = Kelvinlet::new(DVec3::ZERO, 1.0, KelvinletBrush::Pinch { strain: DMat3::IDENTITY });
        assert!(p.validate("k").unwrap_err().message.contains("traceless"));
    }
}
