//! Skeletal animation for SDF objects: [`SdfSkin`] binds a deformer layer to a
//! skeleton's joint entities (a glTF `SkinnedMesh`'s, animated by Bevy's
//! `AnimationPlayer`, or joints built in code). Every frame, after transform
//! propagation, the layer's joint matrices are set as Bevy's own skinning sets
//! them, `Mⱼ = GlobalTransform(jointⱼ) · inverse_bindposeⱼ`, relative to the
//! skin's frame (the shape itself, or [`SdfSkin::root`]).

use std::sync::Arc;

use bevy::mesh::skinning::SkinnedMesh;
use bevy::mesh::{Mesh, VertexAttributeValues};
use bevy::prelude::*;
use nlst::deform::{Deformer, LinearBlendSkin, SkinJoint, SkinWeights, WeightVolume};
use nlst::glam::{DAffine3, DVec3};

use crate::NlstDiagnostics;
use crate::components::{DeformerOf, SdfDeformer};

/// Where an [`SdfSkin`]'s weights over space come from.
#[derive(Reflect, Clone, Debug)]
#[reflect(opaque)]
#[reflect(Clone, Debug)]
pub enum SdfSkinWeights {
    /// Automatic, from the bone segments: normalised smooth falloff of the
    /// distance to each bone, reaching `support` (rest-space units).
    Bones {
        /// Falloff radius.
        support: f32,
    },
    /// Baked into a volume, e.g. from a skinned mesh's vertex weights
    /// ([`SdfSkinWeights::from_mesh`]): a fixed cost per sample.
    Volume(Arc<WeightVolume>),
}

impl SdfSkinWeights {
    /// Bakes the vertex weights of a skinned `mesh` (positions, joint indices
    /// and joint weights, in the bind pose) into a volume of `resolution`
    /// vertices along its longest axis, reaching `padding` beyond the mesh.
    pub fn from_mesh(mesh: &Mesh, resolution: u32, padding: f32) -> Result<Self, String> {
        let positions = match mesh.attribute(Mesh::ATTRIBUTE_POSITION) {
            Some(VertexAttributeValues::Float32x3(p)) => p,
            _ => return Err("the mesh has no Float32x3 positions".to_string()),
        };
        let joints: Vec<[u32; 4]> = match mesh.attribute(Mesh::ATTRIBUTE_JOINT_INDEX) {
            Some(VertexAttributeValues::Uint16x4(j)) => j.iter().map(|j| j.map(u32::from)).collect(),
            _ => return Err("the mesh has no Uint16x4 joint indices".to_string()),
        };
        let weights = match mesh.attribute(Mesh::ATTRIBUTE_JOINT_WEIGHT) {
            Some(VertexAttributeValues::Float32x4(w)) => w,
            _ => return Err("the mesh has no Float32x4 joint weights".to_string()),
        };
        let positions: Vec<DVec3> = positions.iter().map(|p| Vec3::from_array(*p).as_dvec3()).collect();
        WeightVolume::from_mesh(&positions, &joints, weights, resolution, padding as f64)
            .map(|v| SdfSkinWeights::Volume(Arc::new(v)))
            .ok_or_else(|| "the mesh's attributes are empty, of different lengths or not finite".to_string())
    }
}

/// Binds the [`SdfDeformer`] layer on the same entity to a skeleton. Spawn it
/// with [`DeformerOf`] like any deformer; its layer order is the
/// `SdfDeformer`'s. The shape's rest space is the skeleton's bind space.
#[derive(Component, Reflect, Clone, Debug)]
#[reflect(Component, Clone, Debug)]
#[require(SdfDeformer = SdfDeformer::new(Deformer::Affine(DAffine3::IDENTITY), 0))]
pub struct SdfSkin {
    /// The joint entities, as in [`SkinnedMesh::joints`].
    pub joints: Vec<Entity>,
    /// Per joint: bind (rest) space to joint space.
    pub inverse_bindposes: Vec<Mat4>,
    /// Per joint: its bone's rest-space segment `[head, tail]` (automatic weights).
    pub bones: Vec<[Vec3; 2]>,
    /// The weight field.
    pub weights: SdfSkinWeights,
    /// The frame the skeleton is posed in: joint matrices are taken relative to
    /// this entity's `GlobalTransform`. `None`: the shape's own, so the SDF
    /// moves exactly where Bevy would draw the skinned mesh. Set it to the
    /// mesh's entity to draw the SDF wherever the shape is placed instead.
    pub root: Option<Entity>,
}

impl SdfSkin {
    /// A skin of `joints` with their inverse bind poses; `parents[j]` is joint
    /// `j`'s parent joint, if any. Each bone runs from its joint to its first
    /// child's; a leaf's bone continues its parent's by the same length (glTF
    /// has no bone tails), and a lone joint's is a point.
    pub fn new(
        joints: Vec<Entity>,
        inverse_bindposes: Vec<Mat4>,
        parents: &[Option<usize>],
        weights: SdfSkinWeights,
    ) -> Self {
        let heads: Vec<Vec3> = inverse_bindposes.iter().map(|m| m.inverse().transform_point3(Vec3::ZERO)).collect();
        let bones = (0..heads.len())
            .map(|j| {
                let child = (0..heads.len()).find(|&c| parents.get(c).copied().flatten() == Some(j));
                let parent = parents.get(j).copied().flatten().filter(|&p| p < heads.len());
                let tail = match (child, parent) {
                    (Some(c), _) => heads[c],
                    (None, Some(p)) => heads[j] * 2.0 - heads[p],
                    (None, None) => heads[j],
                };
                [heads[j], tail]
            })
            .collect();
        SdfSkin { joints, inverse_bindposes, bones, weights, root: None }
    }

    /// The skeleton of a spawned `SkinnedMesh` (its inverse bind poses
    /// `inverse_bindposes`), parents found through `parent_of`.
    pub fn from_skinned_mesh(
        skinned: &SkinnedMesh,
        inverse_bindposes: &[Mat4],
        parent_of: impl Fn(Entity) -> Option<Entity>,
        weights: SdfSkinWeights,
    ) -> Self {
        let parents: Vec<Option<usize>> = skinned
            .joints
            .iter()
            .map(|&j| parent_of(j).and_then(|p| skinned.joints.iter().position(|&k| k == p)))
            .collect();
        SdfSkin::new(skinned.joints.clone(), inverse_bindposes.to_vec(), &parents, weights)
    }

    /// The core skin for joint transforms `joint_globals` seen from `frame`
    /// (`None` when the skeleton is malformed).
    pub fn pose(&self, frame: &GlobalTransform, joint_globals: &[GlobalTransform]) -> Option<LinearBlendSkin> {
        let n = self.joints.len();
        if n == 0 || self.inverse_bindposes.len() != n || self.bones.len() != n || joint_globals.len() != n {
            return None;
        }
        // In f64, as the core works: the product of three transforms loses less.
        let f64_affine = |m: bevy::math::Affine3A| DAffine3::from_cols_array(&m.to_cols_array().map(f64::from));
        let to_frame = f64_affine(frame.affine()).inverse();
        let joints = (0..n)
            .map(|j| SkinJoint {
                head: self.bones[j][0].as_dvec3(),
                tail: self.bones[j][1].as_dvec3(),
                matrix: to_frame
                    * f64_affine(joint_globals[j].affine())
                    * DAffine3::from_mat4(self.inverse_bindposes[j].as_dmat4()),
            })
            .collect();
        Some(match &self.weights {
            SdfSkinWeights::Bones { support } => LinearBlendSkin::from_bones(joints, *support as f64),
            SdfSkinWeights::Volume(v) => {
                LinearBlendSkin { joints, support: 1.0, weights: SkinWeights::Volume(Arc::clone(v)) }
            }
        })
    }
}

/// Poses every [`SdfSkin`]'s layer from its joints' transforms.
pub fn update_skins(
    mut skins: Query<(Entity, &SdfSkin, &DeformerOf, &mut SdfDeformer)>,
    globals: Query<&GlobalTransform>,
    mut warned: Local<bevy::platform::collections::HashSet<Entity>>,
    mut diagnostics: ResMut<NlstDiagnostics>,
) {
    let start = std::time::Instant::now();
    for (entity, skin, shape, mut layer) in &mut skins {
        let frame = globals.get(skin.root.unwrap_or(shape.0));
        let joints: Result<Vec<GlobalTransform>, _> = skin.joints.iter().map(|&j| globals.get(j).copied()).collect();
        let posed = match (frame, joints) {
            (Ok(frame), Ok(joints)) => skin.pose(frame, &joints),
            _ => None,
        };
        let Some(posed) = posed else {
            if warned.insert(entity) {
                warn!(
                    "SdfSkin {entity}: a joint or its frame has no GlobalTransform, or joints, inverse bind poses and bones differ in number; the layer keeps its last pose"
                );
            }
            continue;
        };
        let deformer = Deformer::Skin(posed);
        if layer.deformer != deformer {
            layer.deformer = deformer;
        }
    }
    diagnostics.skin_update_ms = crate::hull_update::ms_since(start);
}
