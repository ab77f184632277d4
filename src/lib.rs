//! # bevy_nlst
//!
//! Deformable signed-distance-field objects for the Bevy game engine, drawn
//! without meshing by non-linear sphere tracing (Seyb, Jacobson,
//! Nowrouzezahrai, Jarosz 2019).
//!
//! ```no_run
//! use bevy::prelude::*;
//! use bevy_nlst::prelude::*;
//!
//! fn setup(mut commands: Commands, mut sdfs: ResMut<Assets<Sdf>>) {
//!     let shape = sdfs.add(Sdf::new(SdfNode::cylinder(0.3, 1.0)).unwrap());
//!     let worm = commands.spawn((SdfShape(shape), Transform::default())).id();
//!     // A twist about the worm's axis (the effector's local Y), a child of it.
//!     commands.spawn((TwistEffector { rate: 1.0 }, DeformerOf(worm), ChildOf(worm)));
//!     // A grab at its top: move this entity's Transform to pull.
//!     commands.spawn((KelvinletEffector { radius: 0.4, ..default() }, Transform::from_xyz(0.0, 1.0, 0.0), DeformerOf(worm), ChildOf(worm)));
//! }
//! App::new().add_plugins((DefaultPlugins, NlstPlugin)).add_systems(Startup, setup).run();
//! ```
//!
//! The math, the CPU reference every GPU result is judged against, is the
//! engine-free [`nlst`] crate, re-exported here.

#![warn(missing_docs)]

pub mod asset;
pub mod components;
pub mod effector;
#[cfg(feature = "gizmos")]
pub mod gizmos;
pub mod headless;
mod hull_update;
#[cfg(feature = "inspector")]
pub mod inspector;
pub mod lattice_cage;
#[cfg(feature = "picking")]
pub mod picking;
pub mod ray_cast;

pub use hull_update::{EffectorTimes, NlstDiagnostics, SETTLE_FRAMES};
pub mod render;
pub mod settings;
mod settling;
pub mod shaders;
mod shared_hulls;
pub mod skin;
pub mod warp_effector;

pub use nlst;

use bevy::prelude::*;

/// Everything a game needs to spawn and deform SDF objects.
pub mod prelude {
    pub use crate::asset::Sdf;
    pub use crate::components::{
        ComputedSdfHull, DeformationHull, DeformerOf, SdfDeformer, SdfMaterial, SdfShape, ShapeDeformers,
    };
    pub use crate::effector::{EffectorBrush, EffectorFalloff, KelvinletEffector};
    #[cfg(feature = "gizmos")]
    pub use crate::gizmos::{NlstGizmos, NlstGizmosPlugin};
    #[cfg(feature = "inspector")]
    pub use crate::inspector::{NlstInspector, NlstInspectorPlugin};
    pub use crate::lattice_cage::{LatticeCage, LatticePoint};
    #[cfg(feature = "picking")]
    pub use crate::picking::NlstPickingPlugin;
    pub use crate::ray_cast::{SdfRayCast, SdfRayCastSettings, SdfRayHit};
    pub use crate::render::NlstObjectStats;
    pub use crate::settings::{NlstDebugView, NlstMethod, NlstSettings};
    pub use crate::skin::{SdfSkin, SdfSkinWeights};
    pub use crate::warp_effector::{BendEffector, BendSpan, TwistEffector};
    pub use crate::{EffectorTimes, NlstDiagnostics, NlstPlugin, NlstSystems};
    pub use nlst;
    pub use nlst::deform::{
        BendRegion, BendWarp, Deformer, FfdLattice, Kelvinlet, KelvinletBrush, KelvinletFalloff, LinearBlendSkin,
        SkinJoint, TwistWarp,
    };
    pub use nlst::sdf::SdfNode;
}

/// The plugin: the [`asset::Sdf`] asset and its `.sdf.ron` loader, the hull
/// update systems, and the GPU tracer and composite.
#[derive(Default)]
pub struct NlstPlugin;

/// The systems of [`NlstPlugin`] in the main world.
#[derive(SystemSet, Debug, Clone, PartialEq, Eq, Hash)]
pub enum NlstSystems {
    /// [`skin::SdfSkin`] layers posed from their joints, after transform propagation.
    UpdateSkins,
    /// [`effector::KelvinletEffector`], [`warp_effector::TwistEffector`],
    /// [`warp_effector::BendEffector`] and [`lattice_cage::LatticeCage`]
    /// layers from their poses, after the skins.
    UpdateEffectors,
    /// Deformer stacks to hulls, GPU encodings and culling bounds (`Aabb`),
    /// after the effectors and before Bevy's visibility check.
    UpdateHulls,
}

impl Plugin for NlstPlugin {
    fn build(&self, app: &mut App) {
        app.init_asset::<asset::Sdf>()
            .init_asset_loader::<asset::SdfLoader>()
            .init_resource::<settings::NlstSettings>()
            .init_resource::<NlstDiagnostics>()
            .init_resource::<hull_update::EffectorTimes>()
            .init_resource::<shared_hulls::SharedHulls>()
            .init_resource::<settling::SettlingHulls>()
            .init_resource::<hull_update::FirstBuilds>()
            .init_resource::<ray_cast::PosedHulls>()
            .register_type::<components::SdfShape>()
            .register_type::<components::SdfMaterial>()
            .register_type::<components::DeformationHull>()
            .register_type::<components::ComputedSdfHull>()
            .register_type::<components::SdfDeformer>()
            .register_type::<components::DeformerOf>()
            .register_type::<components::ShapeDeformers>()
            .register_type::<settings::NlstSettings>()
            .register_type::<skin::SdfSkin>()
            .register_type::<effector::KelvinletEffector>()
            .register_type::<warp_effector::TwistEffector>()
            .register_type::<warp_effector::BendEffector>()
            .register_type::<lattice_cage::LatticeCage>()
            .register_type::<lattice_cage::LatticePoint>()
            .configure_sets(
                PostUpdate,
                (NlstSystems::UpdateSkins, NlstSystems::UpdateEffectors, NlstSystems::UpdateHulls)
                    .chain()
                    .after(bevy::transform::TransformSystems::Propagate)
                    // The hulls' culling bounds follow each pose in the frame
                    // whose visibility they decide.
                    .before(bevy::camera::visibility::VisibilitySystems::CheckVisibility),
            )
            // A shape's asset changed this frame (a sculpt, a reload) is seen
            // in this frame's hull update, not the next one's: Bevy sends
            // the frame's asset events in `PostUpdate` too.
            .configure_sets(PostUpdate, NlstSystems::UpdateHulls.after(bevy::asset::AssetEventSystems))
            .add_systems(PostUpdate, skin::update_skins.in_set(NlstSystems::UpdateSkins))
            .add_systems(
                PostUpdate,
                (effector::update_effectors, warp_effector::update_warp_effectors, lattice_cage::update_lattice_cages)
                    .in_set(NlstSystems::UpdateEffectors),
            )
            .add_systems(PostUpdate, hull_update::update_hulls.in_set(NlstSystems::UpdateHulls))
            .add_plugins(render::NlstRenderPlugin);
    }
}
