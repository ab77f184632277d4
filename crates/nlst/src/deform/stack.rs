//! Layering: any deformers in any order, composed by the chain rule.

use std::sync::Arc;

use glam::{DAffine3, DMat3, DVec3};
use serde::{Deserialize, Serialize};

use super::{
    BendWarp, DeformError, Deformation, FfdLattice, Kelvinlet, LinearBlendSkin, SkinJoint, SkinWeights, TwistWarp,
    WeightVolume,
};

/// One layer of a deformation stack: the closed set both the CPU and the GPU
/// interpret.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "reflect", derive(bevy_reflect::Reflect), reflect(Clone, Debug, PartialEq))]
pub enum Deformer {
    /// A regularized Kelvinlet brush.
    Kelvinlet(Kelvinlet),
    /// Linear blend skinning over space.
    Skin(LinearBlendSkin),
    /// A free-form deformation lattice.
    Lattice(FfdLattice),
    /// Barr's twist.
    Twist(TwistWarp),
    /// Barr's bend.
    Bend(BendWarp),
    /// An affine map, e.g. the object's transform as the last layer. Its linear
    /// part must be invertible with positive determinant.
    Affine(DAffine3),
}

impl Deformer {
    /// The same deformation of space moved by `by`: `D′(x) = D(x − by) + by`,
    /// computed in f64. A shape far from its own origin is traced on the GPU
    /// in a space whose origin is near it (docs/design.md, "Rebased
    /// objects"); its layers move with it.
    pub fn moved_by(&self, by: DVec3) -> Deformer {
        self.moved_with(by, &mut |v| moved_volume(v, by))
    }

    /// [`Self::moved_by`], a skin's weight volume moved by `move_volume`.
    fn moved_with(&self, by: DVec3, move_volume: &mut dyn FnMut(&Arc<WeightVolume>) -> Arc<WeightVolume>) -> Deformer {
        // x ↦ A·x + t, moved: A·(x − by) + t + by.
        let affine = |m: &DAffine3| DAffine3 { matrix3: m.matrix3, translation: m.translation + by - m.matrix3 * by };
        match self {
            Deformer::Kelvinlet(k) => Deformer::Kelvinlet(Kelvinlet { center: k.center + by, ..k.clone() }),
            Deformer::Skin(skin) => Deformer::Skin(LinearBlendSkin {
                joints: skin
                    .joints
                    .iter()
                    .map(|j| SkinJoint { head: j.head + by, tail: j.tail + by, matrix: affine(&j.matrix) })
                    .collect(),
                support: skin.support,
                weights: match &skin.weights {
                    SkinWeights::Bones => SkinWeights::Bones,
                    SkinWeights::Volume(v) => SkinWeights::Volume(move_volume(v)),
                },
            }),
            Deformer::Lattice(l) => Deformer::Lattice(FfdLattice { min: l.min + by, max: l.max + by, ..l.clone() }),
            Deformer::Twist(t) => Deformer::Twist(TwistWarp { origin: t.origin + by, ..*t }),
            Deformer::Bend(b) => Deformer::Bend(BendWarp { origin: b.origin + by, ..b.clone() }),
            Deformer::Affine(m) => Deformer::Affine(affine(m)),
        }
    }

    /// The variant's name as written in RON.
    pub fn kind(&self) -> &'static str {
        match self {
            Deformer::Kelvinlet(_) => "Kelvinlet",
            Deformer::Skin(_) => "Skin",
            Deformer::Lattice(_) => "Lattice",
            Deformer::Twist(_) => "Twist",
            Deformer::Bend(_) => "Bend",
            Deformer::Affine(_) => "Affine",
        }
    }

    /// Checks the parameters; `path` prefixes the error location.
    pub fn validate(&self, path: &str) -> Result<(), DeformError> {
        let path = format!("{path}.{}", self.kind());
        match self {
            Deformer::Kelvinlet(d) => d.validate(&path),
            Deformer::Skin(d) => d.validate(&path),
            Deformer::Lattice(d) => d.validate(&path),
            Deformer::Twist(d) => d.validate(&path),
            Deformer::Bend(d) => d.validate(&path),
            Deformer::Affine(m) => {
                if !m.is_finite() || m.matrix3.determinant() <= 0.0 {
                    return Err(DeformError::at(path, "must be finite, invertible and not mirroring (det > 0)"));
                }
                Ok(())
            }
        }
    }
}

impl Deformation for Deformer {
    fn apply_with_jacobian(&self, x: DVec3) -> (DVec3, DMat3) {
        match self {
            Deformer::Kelvinlet(d) => d.apply_with_jacobian(x),
            Deformer::Skin(d) => d.apply_with_jacobian(x),
            Deformer::Lattice(d) => d.apply_with_jacobian(x),
            Deformer::Twist(d) => d.apply_with_jacobian(x),
            Deformer::Bend(d) => d.apply_with_jacobian(x),
            Deformer::Affine(m) => (m.transform_point3(x), m.matrix3),
        }
    }
}

/// A copy of `v` moved by `by` (its grid's origin; the weights stay).
fn moved_volume(v: &WeightVolume, by: DVec3) -> Arc<WeightVolume> {
    Arc::new(WeightVolume { min: v.min + by, ..v.clone() })
}

/// Weight volumes moved with their rebased shape, kept from pose to pose by
/// [`DeformStack::moved_by_reusing`]: each source volume, the offset it was
/// moved by and its moved copy.
#[derive(Clone, Debug, Default)]
pub struct MovedVolumes(Vec<(Arc<WeightVolume>, DVec3, Arc<WeightVolume>)>);

/// `D = Dₙ ∘ … ∘ D₁`: layers applied first to last; empty is the identity.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct DeformStack {
    /// The layers, first applied first.
    pub layers: Vec<Deformer>,
}

impl DeformStack {
    /// A stack of these layers.
    pub fn new(layers: Vec<Deformer>) -> Self {
        DeformStack { layers }
    }

    /// Every layer moved by `by` ([`Deformer::moved_by`]).
    pub fn moved_by(&self, by: DVec3) -> DeformStack {
        DeformStack { layers: self.layers.iter().map(|l| l.moved_by(by)).collect() }
    }

    /// [`Self::moved_by`], with each skin's weight volume moved once: the
    /// moved copy `volumes` holds of the same volume (the same `Arc`) moved
    /// by the same `by` is reused, so each new pose of a rebased shape keeps
    /// its volume as an unmoved one does ([`Self::keeps_volumes_of`]) and is
    /// checked and written as cheaply (docs/design.md, "Rebased objects").
    /// `volumes` then holds this stack's moved volumes alone.
    pub fn moved_by_reusing(&self, by: DVec3, volumes: &mut MovedVolumes) -> DeformStack {
        let before = std::mem::take(&mut volumes.0);
        let mut move_volume = |v: &Arc<WeightVolume>| {
            let moved = before
                .iter()
                .find(|(source, at, _)| Arc::ptr_eq(source, v) && *at == by)
                .map(|(_, _, moved)| moved.clone())
                .unwrap_or_else(|| moved_volume(v, by));
            volumes.0.push((v.clone(), by, moved.clone()));
            moved
        };
        DeformStack { layers: self.layers.iter().map(|l| l.moved_with(by, &mut move_volume)).collect() }
    }

    /// Checks every layer; errors name `deformations[i].Kind.field`.
    pub fn validate(&self) -> Result<(), DeformError> {
        self.layers.iter().enumerate().try_for_each(|(i, l)| validate_layer(l, i))
    }

    /// [`Self::validate`] for a new pose of `validated`, a stack that passed
    /// it: a skin's weight volume that is `validated`'s layer's own (the same
    /// `Arc`, as many joints) is not checked again, every other parameter
    /// is. A volume is fixed once baked, and checking its every vertex took
    /// 0.64 ms a pose for a 96-vertex snake's (16,000 vertices), most of what
    /// a posed glTF character cost the plugin's CPU.
    pub fn validate_pose_of(&self, validated: &DeformStack) -> Result<(), DeformError> {
        self.layers.iter().enumerate().try_for_each(|(i, l)| match (l, validated.layers.get(i)) {
            (Deformer::Skin(skin), Some(Deformer::Skin(before))) if skin.shares_volume_with(before) => {
                let joints_only = LinearBlendSkin { weights: SkinWeights::Bones, ..skin.clone() };
                validate_layer(&Deformer::Skin(joints_only), i)
            }
            _ => validate_layer(l, i),
        })
    }

    /// Whether every skin of this stack with a weight volume has `before`'s
    /// layer's own (the same `Arc`): its encoding's
    /// [`crate::gpu::GpuStack::fixed`] floats are then `before`'s.
    pub fn keeps_volumes_of(&self, before: &DeformStack) -> bool {
        self.layers.iter().enumerate().all(|(i, l)| match l {
            Deformer::Skin(skin) if matches!(skin.weights, SkinWeights::Volume(_)) => {
                matches!(before.layers.get(i), Some(Deformer::Skin(b)) if skin.shares_volume_with(b))
            }
            _ => true,
        })
    }
}

/// Checks layer `i` of a stack, also in the precision the GPU evaluates it in.
fn validate_layer(l: &Deformer, i: usize) -> Result<(), DeformError> {
    let path = format!("deformations[{i}]");
    l.validate(&path)?;
    let mut floats = Vec::new();
    let _ = crate::gpu::encode_layer(l, &mut floats);
    if floats.iter().any(|v| !v.is_finite()) {
        return Err(DeformError::at(
            format!("{path}.{}", l.kind()),
            "a parameter is beyond f32's range (|v| > 3.4e38), where the GPU evaluates it",
        ));
    }
    Ok(())
}

impl Deformation for DeformStack {
    fn apply_with_jacobian(&self, x: DVec3) -> (DVec3, DMat3) {
        self.layers.iter().fold((x, DMat3::IDENTITY), |(p, j), layer| {
            let (q, jl) = layer.apply_with_jacobian(p);
            (q, jl * j)
        })
    }

    fn apply(&self, x: DVec3) -> DVec3 {
        self.layers.iter().fold(x, |p, layer| layer.apply(p))
    }
}
