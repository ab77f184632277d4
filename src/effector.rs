//! Kelvinlet brushes placed as entities: a [`KelvinletEffector`] on an entity
//! with a `Transform` and [`DeformerOf`] bends its shape by how far the
//! entity has moved, turned or scaled from its rest pose, so it can be
//! dragged, parented to a bone or a prop, or animated like any entity.

use bevy::prelude::*;
use nlst::deform::{Deformer, Kelvinlet, KelvinletBrush, KelvinletFalloff};
use nlst::glam::{DAffine3, DMat3, DVec3};

use crate::components::{DeformerOf, SdfDeformer};
use crate::hull_update::{EffectorTimes, ms_since};

/// Which part of the effector's motion from its rest pose drives its brush
/// (docs/method.md, "Kelvinlets").
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[reflect(Default, Clone, Debug, PartialEq)]
pub enum EffectorBrush {
    /// The translation: space is dragged along with the effector.
    #[default]
    Grab,
    /// The rotation: space turns about the rest position.
    Twist,
    /// The uniform scale: space grows (or shrinks) about the rest position.
    Scale,
    /// The non-uniform scale: space is squeezed along some axes and
    /// stretched along the others.
    Pinch,
}

/// How fast a brush fades with distance (see [`KelvinletFalloff`]).
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[reflect(Default, Clone, Debug, PartialEq)]
pub enum EffectorFalloff {
    /// One Kelvinlet: a grab fades as `1/d`.
    #[default]
    Single,
    /// Two radii: a grab fades as `1/d³`.
    BiScale,
    /// Three radii: a grab fades as `1/d⁵`.
    TriScale,
}

impl From<EffectorFalloff> for KelvinletFalloff {
    fn from(f: EffectorFalloff) -> Self {
        match f {
            EffectorFalloff::Single => KelvinletFalloff::Single,
            EffectorFalloff::BiScale => KelvinletFalloff::BiScale,
            EffectorFalloff::TriScale => KelvinletFalloff::TriScale,
        }
    }
}

/// A Kelvinlet brush as an entity. Spawn it with a `Transform` (or as a child
/// of a joint or prop) and [`DeformerOf`] the shape it bends; its layer order
/// is the [`SdfDeformer`]'s on the same entity. The brush is centred where the
/// effector rests and follows its motion since then, in the shape's local
/// space: [`EffectorBrush`] says which part.
///
/// ```no_run
/// # use bevy::prelude::*;
/// # use bevy_nlst::prelude::*;
/// fn setup(mut commands: Commands, shape: Entity) {
///     // Rests at the top of the shape; move its Transform to pull it.
///     commands.spawn((
///         KelvinletEffector { radius: 0.4, ..default() },
///         Transform::from_xyz(0.0, 0.5, 0.0),
///         DeformerOf(shape),
///         ChildOf(shape),
///     ));
/// }
/// ```
#[derive(Component, Reflect, Clone, Debug, PartialEq)]
#[reflect(Component, Default, Clone, Debug, PartialEq)]
#[require(SdfDeformer = SdfDeformer::new(Deformer::Kelvinlet(Kelvinlet::grab(DVec3::ZERO, 1.0, DVec3::ZERO)), 0))]
#[require(Transform)]
pub struct KelvinletEffector {
    /// What the motion does.
    pub brush: EffectorBrush,
    /// The brush's size (the regularization radius), in the shape's units.
    pub radius: f32,
    /// Poisson ratio in `[0, 0.5]`: 0.5 keeps volume (and cannot scale).
    pub poisson_ratio: f32,
    /// Distance falloff.
    pub falloff: EffectorFalloff,
    /// Applied as this many small steps (1 to 64): larger motions stay
    /// fold-free.
    pub steps: u32,
    /// The rest pose in the shape's local space: recorded the first time the
    /// effector is seen when `None`; set it to re-anchor the brush.
    pub rest: Option<Transform>,
}

impl Default for KelvinletEffector {
    fn default() -> Self {
        KelvinletEffector {
            brush: EffectorBrush::Grab,
            radius: 0.5,
            poisson_ratio: 0.4,
            falloff: EffectorFalloff::Single,
            steps: 1,
            rest: None,
        }
    }
}

impl KelvinletEffector {
    /// The Kelvinlet for the effector `now` against `rest`, both in the
    /// shape's local space.
    pub fn kelvinlet(&self, rest: &Transform, now: &Transform) -> Kelvinlet {
        let center = rest.translation.as_dvec3();
        let ratio = (now.scale / rest.scale).as_dvec3();
        let brush = match self.brush {
            EffectorBrush::Grab => {
                KelvinletBrush::Grab { displacement: (now.translation - rest.translation).as_dvec3() }
            }
            EffectorBrush::Twist => {
                let (axis, angle) = (now.rotation * rest.rotation.inverse()).to_axis_angle();
                KelvinletBrush::Twist { rotation: (axis * angle).as_dvec3() }
            }
            EffectorBrush::Scale => KelvinletBrush::Scale { rate: (ratio.x + ratio.y + ratio.z) / 3.0 - 1.0 },
            EffectorBrush::Pinch => {
                // The scale's departure from uniform, along the rest axes.
                let mean = (ratio.x + ratio.y + ratio.z) / 3.0;
                let frame = DMat3::from_quat(rest.rotation.as_dquat());
                let strain = frame * DMat3::from_diagonal(ratio - DVec3::splat(mean)) * frame.transpose();
                KelvinletBrush::Pinch { strain }
            }
        };
        Kelvinlet {
            center,
            radius: self.radius as f64,
            poisson_ratio: self.poisson_ratio as f64,
            falloff: self.falloff.into(),
            steps: self.steps,
            brush,
        }
    }
}

/// Writes each [`KelvinletEffector`]'s layer from its pose in its shape's
/// space (after transform propagation; the hull update reads the layer).
pub fn update_effectors(
    mut effectors: Query<(Entity, &mut KelvinletEffector, &GlobalTransform, &DeformerOf, &mut SdfDeformer)>,
    globals: Query<&GlobalTransform>,
    mut warned: Local<bevy::platform::collections::HashSet<Entity>>,
    mut times: ResMut<EffectorTimes>,
) {
    let start = std::time::Instant::now();
    for (entity, mut effector, global, shape, mut layer) in &mut effectors {
        let Ok(shape_global) = globals.get(shape.0) else { continue };
        let now = pose_in_shape(global, shape_global)
            .map(|local| Transform::from_matrix(nlst::glam::DMat4::from(local).as_mat4()))
            .filter(|now| now.is_finite() && now.scale.min_element() > 0.0);
        let Some(now) = now else {
            if warned.insert(entity) {
                warn!(
                    "KelvinletEffector {entity}: its pose in its shape's space is not finite or not scaled positively; the layer keeps its last brush"
                );
            }
            continue;
        };
        let rest = match effector.rest {
            Some(rest) => rest,
            None => {
                effector.rest = Some(now);
                now
            }
        };
        let deformer = Deformer::Kelvinlet(effector.kelvinlet(&rest, &now));
        if layer.deformer != deformer {
            layer.deformer = deformer;
        }
    }
    times.kelvinlet = ms_since(start);
}

/// An effector's pose in its shape's local space, in f64 (a shape far from
/// the origin keeps its effector's motion); `None` where not finite.
pub(crate) fn pose_in_shape(effector: &GlobalTransform, shape: &GlobalTransform) -> Option<DAffine3> {
    pose_in(effector, &world_to_shape(shape))
}

/// The map from world space into `shape`'s local space, in f64: inverted
/// once for all of a shape's effectors or lattice points.
pub(crate) fn world_to_shape(shape: &GlobalTransform) -> DAffine3 {
    f64_affine(shape).inverse()
}

/// An effector's pose through `world_to_shape`; `None` where not finite.
pub(crate) fn pose_in(effector: &GlobalTransform, world_to_shape: &DAffine3) -> Option<DAffine3> {
    let local = *world_to_shape * f64_affine(effector);
    local.is_finite().then_some(local)
}

fn f64_affine(g: &GlobalTransform) -> DAffine3 {
    DAffine3::from_cols_array(&g.affine().to_cols_array().map(f64::from))
}
