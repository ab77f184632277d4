//! What users spawn: a shape, its material, its hull, and deformers.

use bevy::camera::visibility::VisibilityClass;
use bevy::prelude::*;
use nlst::deform::Deformer;

use crate::asset::Sdf;
use crate::hull_update::HullState;

/// An SDF object: the shape to draw. Spawning it adds a [`DeformationHull`], an
/// [`SdfMaterial`], a [`Transform`] and [`Visibility`]. The shape is drawn at its
/// entity's transform, bent by every [`SdfDeformer`] whose [`DeformerOf`] points here.
///
/// Bevy's visibility decides which cameras trace it: its `RenderLayers`, and
/// its bounds against each camera's frustum. The plugin keeps the entity's
/// `Aabb`: the hull's rest bounds without deformer layers, and with layers
/// a box that holds the hull at the current pose
/// ([`nlst::deform::DeformStack::image_bound`]), so deformed objects are
/// culled too (where that bound is not finite the entity has no `Aabb` and
/// is never culled).
#[derive(Component, Reflect, Clone, Debug, Default)]
#[reflect(Component, Default)]
#[require(DeformationHull, SdfMaterial, Transform, Visibility, VisibilityClass)]
#[component(on_add = bevy::camera::visibility::add_visibility_class::<SdfShape>)]
pub struct SdfShape(pub Handle<Sdf>);

/// How an SDF object is lit, with the meaning `StandardMaterial` gives these fields.
#[derive(Component, Reflect, Clone, Debug)]
#[reflect(Component, Default)]
pub struct SdfMaterial {
    /// Albedo.
    pub base_color: Color,
    /// Perceptual roughness in `[0.089, 1]`.
    pub perceptual_roughness: f32,
    /// Metalness in `[0, 1]`.
    pub metallic: f32,
    /// Emitted light, added unlit.
    pub emissive: LinearRgba,
    /// Skip lighting: the colour is `base_color` (for tests and flat looks).
    pub unlit: bool,
}

impl Default for SdfMaterial {
    fn default() -> Self {
        SdfMaterial {
            base_color: Color::srgb(0.8, 0.8, 0.8),
            perceptual_roughness: 0.5,
            metallic: 0.0,
            emissive: LinearRgba::BLACK,
            unlit: false,
        }
    }
}

/// The coarse mesh around the shape that carries the deformation and gives each
/// ray its start points: the user's settings. What is built from them lives in
/// [`ComputedSdfHull`] (added with this component).
///
/// The hull's triangles are chosen (adaptively, where the deformation bends)
/// only when the shape, these settings or the set of deformer layers change;
/// a new pose of the same layers (a moving effector, an animated skin) moves
/// the hull's vertices on the GPU, and a new transform moves nothing at all.
#[derive(Component, Reflect, Clone, Debug, PartialEq)]
#[reflect(Component, Default)]
#[require(ComputedSdfHull)]
pub struct DeformationHull {
    /// Surface-nets cells across the shape's bounds diagonal (the hull's detail).
    pub cells: u32,
    /// Adaptive subdivision rounds at most.
    pub max_levels: u32,
    /// Split an edge when its linearisation error exceeds this fraction of the
    /// hull margin.
    pub error_fraction: f32,
}

impl Default for DeformationHull {
    fn default() -> Self {
        DeformationHull { cells: 32, max_levels: 5, error_fraction: 0.5 }
    }
}

/// What the plugin built from an object's [`SdfShape`], [`DeformationHull`] and
/// deformers: the hull's topology and the GPU encoding, and the encoded stack.
/// Maintained by [`crate::NlstSystems::UpdateHulls`]; read it, don't write it.
#[derive(Component, Reflect, Clone, Debug, Default)]
#[reflect(Component, Default)]
pub struct ComputedSdfHull {
    #[reflect(ignore)]
    pub(crate) state: Option<HullState>,
}

impl ComputedSdfHull {
    /// Triangles of the hull (0 until it is built).
    pub fn triangle_count(&self) -> usize {
        self.state.as_ref().map_or(0, |s| s.triangles)
    }

    /// Why the hull could not be built, if it could not (the object is skipped).
    pub fn error(&self) -> Option<&str> {
        self.state.as_ref().and_then(|s| s.error.as_deref())
    }

    /// How often the hull's triangles have been chosen anew or swapped (the
    /// shape, its detail or its set of deformer layers changed, or a
    /// deformed object settled or moved again: [`Self::is_settled`]). 0
    /// until the object's shape has been meshed (off the main thread for a
    /// shape new to the scene).
    pub fn generation(&self) -> u64 {
        self.state.as_ref().map_or(0, |s| s.generation)
    }

    /// Whether the object's layers have stayed unchanged for
    /// [`crate::SETTLE_FRAMES`] frames, so its triangles were chosen again
    /// for the pose it keeps (fewer to rasterise and walk: no edge split for
    /// being long), off the main thread, and swapped in when done. Its next
    /// change of pose takes back the triangles it moved with (chosen for any
    /// pose, kept meanwhile), in that frame (docs/design.md, "Settled
    /// objects").
    pub fn is_settled(&self) -> bool {
        self.state.as_ref().is_some_and(|s| s.coarse)
    }

    /// How often the deformer parameters have been encoded anew (each frame an
    /// effector moves or a skin is posed; the GPU then re-deforms the hull).
    pub fn stack_generation(&self) -> u64 {
        self.state.as_ref().map_or(0, |s| s.stack_generation)
    }

    /// CPU time of the object's last hull update (its triangles chosen
    /// anew, or a new pose encoded), milliseconds.
    pub fn update_ms(&self) -> f64 {
        self.state.as_ref().map_or(0.0, |s| s.update_ms)
    }
}

/// One layer of a shape's deformation: a Kelvinlet brush, a lattice, a twist, a
/// bend, skinning or an affine map, in the shape's local (rest) space. Layers
/// apply in ascending `order` (ties: entity order, which a world saved and
/// loaded again need not keep: give layers whose order matters their own).
///
/// Reflected field by field (an inspector edits a brush's radius or a
/// lattice's displacements; a skin's baked weight grid is one value), and
/// saved and loaded with a world by serde, in the fields of the core's scene
/// files. A layer made invalid (by an edit or a load) is reported with a
/// warning and in [`ComputedSdfHull::error`], and its object is not drawn
/// until the layer is valid again.
#[derive(Component, Reflect, Clone, Debug, serde::Serialize, serde::Deserialize)]
#[reflect(Component, Clone, Debug, Serialize, Deserialize)]
pub struct SdfDeformer {
    /// The deformation.
    pub deformer: Deformer,
    /// Where in the stack: lower first.
    pub order: i32,
}

impl SdfDeformer {
    /// A layer at `order`.
    pub fn new(deformer: Deformer, order: i32) -> Self {
        SdfDeformer { deformer, order }
    }

    /// A layer at `order` that does nothing until something writes it: spawn
    /// it with an effector (whose system writes its deformation) to give the
    /// effector's layer that place in the stack.
    pub fn identity(order: i32) -> Self {
        SdfDeformer { deformer: Deformer::Affine(nlst::glam::DAffine3::IDENTITY), order }
    }
}

/// Attaches an [`SdfDeformer`] entity to the [`SdfShape`] entity it bends.
#[derive(Component, Reflect, Clone, Copy, Debug, PartialEq, Eq)]
#[reflect(Component)]
#[relationship(relationship_target = ShapeDeformers)]
pub struct DeformerOf(pub Entity);

/// The deformer entities of a shape (maintained by Bevy from [`DeformerOf`]).
#[derive(Component, Reflect, Debug, Default)]
#[reflect(Component)]
#[relationship_target(relationship = DeformerOf)]
pub struct ShapeDeformers(Vec<Entity>);

impl ShapeDeformers {
    /// The deformer entities, in no particular order.
    pub fn entities(&self) -> &[Entity] {
        &self.0
    }

    /// How many deformer entities the shape has.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether the shape has no deformer entities.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}
