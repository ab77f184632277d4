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

/// Below this total influence `Σφ` a point counts as out of every bone's
/// reach and moves with the nearest bone (the same threshold on the GPU, where
/// smaller sums are not representable in f32).
pub const MIN_INFLUENCE: f64 = 1e-30;

/// One bone: its rest-space segment (for the weight field) and its joint
/// matrix `Mⱼ = world(joint) · inverse_bind_pose`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
pub enum SkinWeights {
    /// Automatic, from the bone segments: bone `j` has influence
    /// `φⱼ = (1 − dⱼ²/R²)₊³`, `dⱼ` the distance to its segment, `R` the skin's
    /// `support`, and `wⱼ = φⱼ / Σφ`. Only bones within `R` blend; far from every
    /// bone the nearest one moves the point rigidly, which is the continuous
    /// limit of the weights. Costs a distance test per bone per sample.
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
    pub fn bone_weights(&self, x: DVec3) -> Vec<(usize, f64, DVec3)> {
        let r2 = self.support * self.support;
        let mut active: Vec<(usize, f64, DVec3)> = Vec::new();
        let mut sum = 0.0;
        let mut sum_grad = DVec3::ZERO;
        let mut nearest = (usize::MAX, f64::INFINITY);
        for (i, j) in self.joints.iter().enumerate() {
            let (d2, c) = j.closest(x);
            if d2 < nearest.1 {
                nearest = (i, d2);
            }
            if d2 < r2 {
                let g = 1.0 - d2 / r2;
                let phi = g * g * g;
                // ∇(d²) = 2(x − c) is continuous, even where c moves along the segment.
                let grad = (x - c) * (-6.0 * g * g / r2);
                sum += phi;
                sum_grad += grad;
                active.push((i, phi, grad));
            }
        }
        if sum <= MIN_INFLUENCE {
            return if nearest.0 == usize::MAX { Vec::new() } else { vec![(nearest.0, 1.0, DVec3::ZERO)] };
        }
        for (_, phi, grad) in active.iter_mut() {
            let w = *phi / sum;
            *grad = (*grad - sum_grad * w) / sum;
            *phi = w;
        }
        active
    }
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
