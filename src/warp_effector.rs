//! Twist and bend warps as entities: the warp's frame is the entity's pose
//! in its shape's space, so a warp can be placed, turned, parented to a
//! joint or a prop and animated like any entity (as a
//! [`crate::effector::KelvinletEffector`] is for a brush).

use bevy::prelude::*;
use nlst::deform::{BendRegion, BendWarp, Deformer, TwistWarp};
use nlst::glam::DVec3;

use crate::components::{DeformerOf, SdfDeformer};
use crate::effector::pose_in_shape;
use crate::hull_update::{EffectorTimes, ms_since};

/// A twist about the entity's local Y axis through its origin, in its
/// shape's space ([`TwistWarp`]): turn the entity to turn the axis.
///
/// ```
/// # use bevy::prelude::*;
/// # use bevy_nlst::prelude::*;
/// fn setup(mut commands: Commands, bar: Entity) {
///     // Twists the bar about its x axis, 1.5 radians per unit.
///     let along_x = Transform::from_rotation(Quat::from_rotation_z(-std::f32::consts::FRAC_PI_2));
///     commands.spawn((TwistEffector { rate: 1.5 }, along_x, DeformerOf(bar), ChildOf(bar)));
/// }
/// ```
#[derive(Component, Reflect, Clone, Debug, PartialEq)]
#[reflect(Component, Default, Clone, Debug, PartialEq)]
#[require(SdfDeformer = SdfDeformer::new(Deformer::Twist(TwistWarp { origin: DVec3::ZERO, axis: DVec3::Y, rate: 0.0 }), 0))]
#[require(Transform)]
pub struct TwistEffector {
    /// Radians of turn per unit length along the axis (the shape's units).
    pub rate: f32,
}

impl Default for TwistEffector {
    fn default() -> Self {
        TwistEffector { rate: 1.0 }
    }
}

/// A bend of the line through the entity's origin along its local Y axis,
/// toward its local X axis, in its shape's space ([`BendWarp`]).
#[derive(Component, Reflect, Clone, Debug, PartialEq)]
#[reflect(Component, Default, Clone, Debug, PartialEq)]
#[require(SdfDeformer = SdfDeformer::new(Deformer::Bend(BendWarp { origin: DVec3::ZERO, axis: DVec3::Y, toward: DVec3::X, curvature: 0.0, region: None }), 0))]
#[require(Transform)]
pub struct BendEffector {
    /// Curvature, 1 over the bend's radius (the shape's units); 0 is no bend.
    pub curvature: f32,
    /// Where along the axis it bends; `None`: the whole line.
    pub region: Option<BendSpan>,
}

impl Default for BendEffector {
    fn default() -> Self {
        BendEffector { curvature: 1.0, region: None }
    }
}

/// The part of a [`BendEffector`]'s axis that bends, in distances along the
/// axis from the entity's origin: full curvature from `start` to `end`,
/// fading to none over `ramp` beyond each end ([`BendRegion`]).
#[derive(Reflect, Clone, Copy, Debug, PartialEq)]
#[reflect(Clone, Debug, PartialEq)]
pub struct BendSpan {
    /// Where full curvature begins.
    pub start: f32,
    /// Where it ends (`start < end`).
    pub end: f32,
    /// The length over which it fades beyond each end (`> 0`).
    pub ramp: f32,
}

/// Writes each warp effector's layer from its pose in its shape's space.
/// A pose that is not finite keeps the last layer, with a warning; invalid
/// parameters reach the hull update, which reports them and skips the object.
pub fn update_warp_effectors(
    mut twists: Query<(Entity, &TwistEffector, &GlobalTransform, &DeformerOf, &mut SdfDeformer), Without<BendEffector>>,
    mut bends: Query<(Entity, &BendEffector, &GlobalTransform, &DeformerOf, &mut SdfDeformer), Without<TwistEffector>>,
    globals: Query<&GlobalTransform>,
    mut warned: Local<bevy::platform::collections::HashSet<Entity>>,
    mut times: ResMut<EffectorTimes>,
) {
    let start = std::time::Instant::now();
    // The entity's pose in its shape's space; a warning (once) where it has none.
    let mut pose = |entity: Entity, global: &GlobalTransform, shape: &DeformerOf, kind: &str| {
        let pose = globals.get(shape.0).ok().and_then(|s| pose_in_shape(global, s));
        if pose.is_none() && warned.insert(entity) {
            warn!("{kind} {entity}: its pose in its shape's space is not finite; the layer keeps its last warp");
        }
        pose
    };
    for (entity, twist, global, shape, mut layer) in &mut twists {
        let Some(pose) = pose(entity, global, shape, "TwistEffector") else { continue };
        let warp = TwistWarp {
            origin: pose.translation,
            axis: pose.matrix3.y_axis.normalize_or_zero(),
            rate: twist.rate as f64,
        };
        set_layer(&mut layer, Deformer::Twist(warp));
    }
    for (entity, bend, global, shape, mut layer) in &mut bends {
        let Some(pose) = pose(entity, global, shape, "BendEffector") else { continue };
        let warp = BendWarp {
            origin: pose.translation,
            axis: pose.matrix3.y_axis.normalize_or_zero(),
            toward: pose.matrix3.x_axis.normalize_or_zero(),
            curvature: bend.curvature as f64,
            region: bend.region.map(|r| BendRegion { start: r.start as f64, end: r.end as f64, ramp: r.ramp as f64 }),
        };
        set_layer(&mut layer, Deformer::Bend(warp));
    }
    times.warp = ms_since(start);
}

/// Writes the layer only when it changed (the hull update follows changes).
fn set_layer(layer: &mut Mut<SdfDeformer>, deformer: Deformer) {
    if layer.deformer != deformer {
        layer.deformer = deformer;
    }
}
