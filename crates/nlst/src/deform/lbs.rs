//! Linear blend skinning over space: `D(x̂) = Σⱼ wⱼ(x̂) Mⱼ x̂` with a continuous
//! weight field, so the map is defined everywhere, not only at mesh vertices.
//! The field is automatic (from the bone segments) or a baked [`WeightVolume`].

use std::sync::Arc;

use glam::{DAffine3, DMat3, DVec3};
use serde::{Deserialize, Serialize};

use super::Deformation;
use super::error::{DeformError, require};
use super::weight_volume::WeightVolume;
use crate::math::outer;

/// Below this total influence `S = Σφ` of the bones' compact falloffs a point
/// is near the end of every bone's reach, and the weights blend, smoothly, into
/// the fallback weights ([`LinearBlendSkin::bone_weights`]); at and above it
/// they are exactly `φⱼ/S`. `S ≥ 1/64` wherever a bone is nearer than
/// `0.866·support`.
pub const FALLBACK_INFLUENCE: f64 = 1.0 / 64.0;

/// The power `k` of the fallback weights `ψⱼ = (R² + dⱼ²)^−k`: high enough
/// that the nearest bone dominates out of reach, low enough that the
/// hand-over between two bones stays gentle.
pub const FALLBACK_POWER: f64 = 4.0;

/// Most joints a skin accepts.
pub const MAX_SKIN_JOINTS: usize = 1024;

/// One bone: its rest-space segment (for the weight field) and its joint
/// matrix `Mⱼ = world(joint) · inverse_bind_pose`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "reflect", derive(bevy_reflect::Reflect), reflect(Clone, Debug, PartialEq))]
#[serde(deny_unknown_fields)]
pub struct SkinJoint {
    /// Rest-space start of the bone.
    pub head: DVec3,
    /// Rest-space end of the bone (may equal `head` for a point joint).
    pub tail: DVec3,
    /// Joint matrix: rest space to deformed space for points bound to this bone.
    pub matrix: DAffine3,
}

/// Where a skin's weights come from.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
// One value to reflection: a baked grid is data, not something to edit by hand.
#[cfg_attr(feature = "reflect", derive(bevy_reflect::Reflect), reflect(opaque, Clone, Debug, PartialEq))]
pub enum SkinWeights {
    /// Automatic, from the bone segments: bone `j` has influence
    /// `φⱼ = (1 − dⱼ²/R²)₊³`, `dⱼ` the distance to its segment, `R` the skin's
    /// `support`, and `wⱼ = φⱼ / Σφ`. Only bones within `R` blend; where
    /// every bone is near or past the end of its reach the weights blend into
    /// smooth fallback weights that favour the nearest bone (see
    /// [`LinearBlendSkin::bone_weights`]), so `D` and `J` are continuous
    /// everywhere, also between two bones out of reach. Costs a distance test
    /// per bone per sample.
    /// Choose `support` above the shape's distance from its bones plus the
    /// hull margin: where several supports end together the weight gradients
    /// grow steep, which f32 GPU tracing resolves worse than the CPU.
    #[default]
    Bones,
    /// Baked into a grid (e.g. from a skinned mesh's vertex weights): a fixed
    /// cost per sample whatever the skeleton's size. Shared, so a skin posed
    /// every frame neither copies nor (when unchanged) compares the grid.
    Volume(Arc<WeightVolume>),
}

impl PartialEq for SkinWeights {
    fn eq(&self, other: &Self) -> bool {
        match (self, other) {
            (SkinWeights::Bones, SkinWeights::Bones) => true,
            (SkinWeights::Volume(a), SkinWeights::Volume(b)) => Arc::ptr_eq(a, b) || a == b,
            _ => false,
        }
    }
}

/// Linear blend skinning with a weight field over space ([`SkinWeights`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "reflect", derive(bevy_reflect::Reflect), reflect(Clone, Debug, PartialEq))]
#[serde(deny_unknown_fields)]
pub struct LinearBlendSkin {
    /// The bones.
    pub joints: Vec<SkinJoint>,
    /// The falloff radius `R` > 0 of automatic weights: how far a bone's
    /// influence reaches, and so how wide the blend at a joint is.
    pub support: f64,
    /// The weight field.
    #[serde(default)]
    pub weights: SkinWeights,
}

impl SkinJoint {
    /// Squared distance from `x` to the segment and the closest point on it.
    fn closest(&self, x: DVec3) -> (f64, DVec3) {
        let ba = self.tail - self.head;
        let len2 = ba.length_squared();
        let h = if len2 > 0.0 { ((x - self.head).dot(ba) / len2).clamp(0.0, 1.0) } else { 0.0 };
        let c = self.head + ba * h;
        ((x - c).length_squared(), c)
    }
}

impl LinearBlendSkin {
    /// Checks the parameters; `path` prefixes the error location.
    pub fn validate(&self, path: &str) -> Result<(), DeformError> {
        require(!self.joints.is_empty(), path, "joints", || "needs at least one joint".to_string())?;
        // Every sample visits every joint (automatic weights): a bound on the work.
        require(self.joints.len() <= MAX_SKIN_JOINTS, path, "joints", || {
            format!("at most {MAX_SKIN_JOINTS} joints, got {}", self.joints.len())
        })?;
        require(self.support.is_finite() && self.support > 0.0, path, "support", || {
            format!("must be a finite number > 0, got {}", self.support)
        })?;
        for (i, j) in self.joints.iter().enumerate() {
            let at = format!("{path}.joints[{i}]");
            require(j.head.is_finite(), &at, "head", || format!("must be finite, got {}", j.head))?;
            require(j.tail.is_finite(), &at, "tail", || format!("must be finite, got {}", j.tail))?;
            require(j.matrix.is_finite(), &at, "matrix", || "must be finite".to_string())?;
            require(j.matrix.matrix3.determinant() > 0.0, &at, "matrix", || {
                "must not mirror or collapse space (det > 0)".to_string()
            })?;
        }
        if let SkinWeights::Volume(v) = &self.weights {
            v.validate(&format!("{path}.weights.Volume"), self.joints.len())?;
        }
        Ok(())
    }

    /// Whether both skins' weights are one weight volume (the same `Arc`)
    /// over as many joints: checked for one, it holds for the other
    /// ([`super::DeformStack::validate_pose_of`]).
    pub fn shares_volume_with(&self, other: &LinearBlendSkin) -> bool {
        match (&self.weights, &other.weights) {
            (SkinWeights::Volume(a), SkinWeights::Volume(b)) => {
                std::sync::Arc::ptr_eq(a, b) && self.joints.len() == other.joints.len()
            }
            _ => false,
        }
    }

    /// A skin of `joints` with automatic weights of falloff radius `support`.
    pub fn from_bones(joints: Vec<SkinJoint>, support: f64) -> Self {
        LinearBlendSkin { joints, support, weights: SkinWeights::Bones }
    }

    /// The weights at `x` as `(joint, wⱼ, ∇wⱼ)` for the joints that influence it.
    pub fn weights(&self, x: DVec3) -> Vec<(usize, f64, DVec3)> {
        match &self.weights {
            SkinWeights::Bones => self.bone_weights(x),
            SkinWeights::Volume(v) => v.weights_at(x),
        }
    }

    /// The automatic weights of the bone segments at `x`.
    ///
    /// With `S = Σφ` the compact influences: for `S ≥ T` ([`FALLBACK_INFLUENCE`])
    /// `wⱼ = φⱼ/S`; below, `wⱼ = (φⱼ + β qⱼ)/(S + β)` with `β = T(1 − S/T)³`
    /// and `qⱼ = ψⱼ/Σψ` the fallback weights, `ψⱼ = (R² + dⱼ²)^−k`
    /// ([`FALLBACK_POWER`]), which never vanish. `β` and its derivative vanish
    /// at `S = T` and `S + β ≥ 0.6 T`, so the weights are C¹ everywhere, sum
    /// to one, and far from every bone follow the nearest one (docs/method.md,
    /// "C¹ deformers").
    pub fn bone_weights(&self, x: DVec3) -> Vec<(usize, f64, DVec3)> {
        let r2 = self.support * self.support;
        let mut influence: Vec<(usize, f64, DVec3)> = Vec::new();
        let (mut sum, mut sum_grad) = (0.0, DVec3::ZERO);
        let closest: Vec<(f64, DVec3)> = self.joints.iter().map(|j| j.closest(x)).collect();
        for (i, &(d2, c)) in closest.iter().enumerate() {
            if d2 < r2 {
                let g = 1.0 - d2 / r2;
                // ∇(d²) = 2(x − c) is continuous, even where c moves along the segment.
                let grad = (x - c) * (-6.0 * g * g / r2);
                sum += g * g * g;
                sum_grad += grad;
                influence.push((i, g * g * g, grad));
            }
        }
        if sum >= FALLBACK_INFLUENCE {
            for (_, phi, grad) in influence.iter_mut() {
                let w = *phi / sum;
                *grad = (*grad - sum_grad * w) / sum;
                *phi = w;
            }
            return influence;
        }
        let t = FALLBACK_INFLUENCE;
        let (beta, dbeta) = ((1.0 - sum / t).powi(3) * t, -3.0 * (1.0 - sum / t).powi(2));
        let fallback = fallback_weights(x, &closest, r2);
        let total = sum + beta;
        let total_grad = sum_grad * (1.0 + dbeta);
        let mut out = fallback;
        for (j, q, dq) in out.iter_mut() {
            let (phi, dphi) = influence.iter().find(|e| e.0 == *j).map_or((0.0, DVec3::ZERO), |e| (e.1, e.2));
            let w = (phi + beta * *q) / total;
            *dq = (dphi + sum_grad * (dbeta * *q) + *dq * beta - total_grad * w) / total;
            *q = w;
        }
        out
    }
}

/// `qⱼ = ψⱼ/Σψ`, `ψⱼ = (R² + dⱼ²)^−k`, and `∇qⱼ`, from each bone's squared
/// distance and closest point to `x`; computed relative to the nearest bone,
/// whose `ψ` is largest, so nothing underflows however far `x` is.
fn fallback_weights(x: DVec3, closest: &[(f64, DVec3)], r2: f64) -> Vec<(usize, f64, DVec3)> {
    let nearest = closest.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
    let psi: Vec<f64> = closest.iter().map(|&(d2, _)| ((r2 + nearest) / (r2 + d2)).powf(FALLBACK_POWER)).collect();
    let sum: f64 = psi.iter().sum();
    // ∇ ln ψⱼ = −2k(x − cⱼ)/(R² + dⱼ²); ∇qⱼ = qⱼ(∇ ln ψⱼ − Σᵢ qᵢ ∇ ln ψᵢ).
    let log_grad = |&(d2, c): &(f64, DVec3)| (x - c) * (-2.0 * FALLBACK_POWER / (r2 + d2));
    let mean: DVec3 = closest.iter().zip(&psi).map(|(c, p)| log_grad(c) * (p / sum)).sum();
    closest.iter().zip(&psi).enumerate().map(|(i, (c, p))| (i, p / sum, (log_grad(c) - mean) * (p / sum))).collect()
}

impl Deformation for LinearBlendSkin {
    fn apply_with_jacobian(&self, x: DVec3) -> (DVec3, DMat3) {
        let mut p = DVec3::ZERO;
        let mut j = DMat3::ZERO;
        let weights = self.weights(x);
        if weights.is_empty() {
            return (x, DMat3::IDENTITY);
        }
        for (i, w, grad) in weights {
            let Some(joint) = self.joints.get(i) else { continue };
            let m = &joint.matrix;
            let mx = m.transform_point3(x);
            p += mx * w;
            j += m.matrix3 * w + outer(mx, grad);
        }
        (p, j)
    }
}

/// A rigid joint matrix: rotate by `rotation` about `pivot`, then translate.
pub fn rotation_about(pivot: DVec3, rotation: glam::DQuat, translation: DVec3) -> DAffine3 {
    DAffine3::from_translation(pivot + translation) * DAffine3::from_quat(rotation) * DAffine3::from_translation(-pivot)
}
