//! Forward deformations `D(x̂) = x` with their Jacobians `J = ∂D/∂x̂`.
//!
//! Every deformation implements [`Deformation`]; [`Deformer`] is the closed set
//! both the CPU and the GPU interpret, and [`DeformStack`] layers any of them in
//! order (`D = Dₙ ∘ … ∘ D₁`, `J = Jₙ ⋯ J₁` by the chain rule).

mod error;
mod ffd;
mod image_bound;
mod inverse;
mod kelvinlet;
mod lbs;
mod stack;
mod warp;
mod weight_volume;

pub use error::DeformError;
pub use ffd::{FfdLattice, MAX_FFD_RESOLUTION};
pub use inverse::{
    InverseError, InverseSettings, invert, invert_along, invert_along_with_jacobian, invert_with_jacobian,
};
pub use kelvinlet::{KELVINLET_RADIUS_RANGE, Kelvinlet, KelvinletBrush, KelvinletFalloff, MAX_KELVINLET_STEPS};
pub use lbs::{
    FALLBACK_INFLUENCE, FALLBACK_POWER, LinearBlendSkin, MAX_SKIN_JOINTS, SkinJoint, SkinWeights, rotation_about,
};
pub use stack::{DeformStack, Deformer, MovedVolumes};
pub use warp::{BendRegion, BendWarp, TwistWarp};
pub use weight_volume::{MAX_VOLUME_RESOLUTION, VOLUME_JOINTS, VertexWeights, WeightVolume};

use glam::{DMat3, DVec3};

/// A smooth forward map from rest space to deformed space.
pub trait Deformation {
    /// `D(x̂)` and `J(x̂)` together (most implementations share work).
    fn apply_with_jacobian(&self, x: DVec3) -> (DVec3, DMat3);

    /// `D(x̂)` alone.
    fn apply(&self, x: DVec3) -> DVec3 {
        self.apply_with_jacobian(x).0
    }

    /// `J(x̂)` alone.
    fn jacobian(&self, x: DVec3) -> DMat3 {
        self.apply_with_jacobian(x).1
    }
}

/// The default fold-over threshold on `det J`: below it the map is treated as
/// not locally invertible.
pub const DEFAULT_FOLD_DET: f64 = 1e-3;

/// Whether `j` folds space over (or collapses it): `det J ≤ threshold`, or not finite.
pub fn is_folded(j: &DMat3, threshold: f64) -> bool {
    let d = j.determinant();
    !d.is_finite() || d <= threshold
}
