//! A generated snake for the skinning benchmarks: a chain of joints one bone
//! apart along X, its SDF body (one capsule per bone, smooth union) with an
//! [`SdfSkin`], the same body as a Bevy skinned triangle mesh, and the motion
//! that turns every joint each frame.

use std::sync::Arc;

use bevy::asset::RenderAssetUsages;
use bevy::mesh::skinning::{SkinnedMesh, SkinnedMeshInverseBindposes};
use bevy::mesh::{Indices, PrimitiveTopology, VertexAttributeValues};
use bevy::prelude::*;
use bevy_nlst::prelude::*;
use nlst::deform::WeightVolume;
use nlst::glam::DVec3;

/// Bone length.
pub const BONE: f32 = 0.25;
/// Body radius.
pub const RADIUS: f64 = 0.1;

/// A joint of a snake, by its index along the chain.
#[derive(Component, Clone, Copy)]
pub struct SnakeJoint(pub usize);

/// The joint's bend at time `t` (radians about Z; the first joint stays).
pub fn bend(joint: usize, t: f32) -> f32 {
    if joint == 0 { 0.0 } else { 0.25 * (t * 3.0 + joint as f32 * 0.5).sin() }
}

/// Turns every snake joint to its bend at the current time.
pub fn animate(time: Res<Time>, mut joints: Query<(&SnakeJoint, &mut Transform)>) {
    for (joint, mut transform) in &mut joints {
        transform.rotation = Quat::from_rotation_z(bend(joint.0, time.elapsed_secs()));
    }
}

/// The rest-space SDF body: one capsule per bone, smoothly joined.
pub fn body(joints: usize) -> SdfNode {
    (0..joints)
        .map(|j| {
            let head = DVec3::X * (j as f64 * BONE as f64);
            SdfNode::capsule(head, head + DVec3::X * BONE as f64, RADIUS)
        })
        .reduce(|a, b| a.smooth_union(b, 0.03))
        .expect("at least one joint")
}

/// Inverse bind poses: joint `j` rests at `j` bones along X.
pub fn inverse_bindposes(joints: usize) -> Vec<Mat4> {
    (0..joints).map(|j| Mat4::from_translation(-Vec3::X * (j as f32 * BONE))).collect()
}

/// The joint chain under `root`, each a child of the one before.
pub fn spawn_joints(world: &mut World, joints: usize, root: Transform) -> Vec<Entity> {
    let mut chain: Vec<Entity> = Vec::new();
    for j in 0..joints {
        let local = if j == 0 { root } else { Transform::from_translation(Vec3::X * BONE) };
        let mut e = world.spawn((local, SnakeJoint(j)));
        if let Some(&p) = chain.last() {
            e.insert(ChildOf(p));
        }
        chain.push(e.id());
    }
    chain
}

/// The skin of the SDF body on `chain`: automatic bone weights, or the same
/// weights baked into a volume.
pub fn sdf_skin(chain: Vec<Entity>, volume: bool) -> SdfSkin {
    let joints = chain.len();
    let parents: Vec<Option<usize>> = (0..joints).map(|j| j.checked_sub(1)).collect();
    let mut skin = SdfSkin::new(chain, inverse_bindposes(joints), &parents, SdfSkinWeights::Bones { support: 0.2 });
    if volume {
        let bones = skin.pose(&GlobalTransform::IDENTITY, &vec![GlobalTransform::IDENTITY; joints]).expect("skeleton");
        let span = joints as f64 * BONE as f64;
        let baked = WeightVolume::bake(DVec3::splat(-0.3), DVec3::new(span + 0.3, 0.3, 0.3), 96, |x| {
            bones.bone_weights(x).into_iter().map(|(j, w, _)| (j as u32, w)).collect()
        });
        skin.weights = SdfSkinWeights::Volume(Arc::new(baked));
    }
    skin
}

/// An SDF snake: its joints under `root`, the shape at the root, the skin.
pub fn spawn_sdf_snake(world: &mut World, sdf: Handle<Sdf>, joints: usize, volume: bool, root: Transform) -> Entity {
    let chain = spawn_joints(world, joints, root);
    let shape = world.spawn((SdfShape(sdf), root)).id();
    world.spawn((sdf_skin(chain, volume), DeformerOf(shape)));
    shape
}

/// The body as a triangle mesh: a tube of `rings` rings along the chain with
/// round caps' worth of end rings, each vertex bound to its bone and the next.
pub fn mesh(joints: usize, rings: usize, sides: usize) -> Mesh {
    let length = joints as f32 * BONE;
    let (mut positions, mut normals, mut indices) = (Vec::new(), Vec::new(), Vec::new());
    let (mut joint_ids, mut weights) = (Vec::new(), Vec::new());
    for r in 0..=rings {
        let x = length * r as f32 / rings as f32;
        let along = x / BONE - 0.5;
        let j0 = along.floor().clamp(0.0, joints as f32 - 1.0) as u16;
        let j1 = (j0 + 1).min(joints as u16 - 1);
        let w1 = (along - j0 as f32).clamp(0.0, 1.0);
        for s in 0..sides {
            let a = std::f32::consts::TAU * s as f32 / sides as f32;
            let n = Vec3::new(0.0, a.cos(), a.sin());
            positions.push((Vec3::X * x + n * RADIUS as f32).to_array());
            normals.push(n.to_array());
            joint_ids.push([j0, j1, 0, 0]);
            weights.push([1.0 - w1, w1, 0.0, 0.0]);
        }
    }
    for r in 0..rings {
        for s in 0..sides {
            let (a, b) = ((r * sides + s) as u32, (r * sides + (s + 1) % sides) as u32);
            let (c, d) = (a + sides as u32, b + sides as u32);
            indices.extend([a, c, b, b, c, d]);
        }
    }
    Mesh::new(PrimitiveTopology::TriangleList, RenderAssetUsages::RENDER_WORLD)
        .with_inserted_attribute(Mesh::ATTRIBUTE_POSITION, positions)
        .with_inserted_attribute(Mesh::ATTRIBUTE_NORMAL, normals)
        .with_inserted_attribute(Mesh::ATTRIBUTE_JOINT_INDEX, VertexAttributeValues::Uint16x4(joint_ids))
        .with_inserted_attribute(Mesh::ATTRIBUTE_JOINT_WEIGHT, weights)
        .with_inserted_indices(Indices::U32(indices))
}

/// A Bevy skinned-mesh snake: its joints under `root` and the mesh bound to them.
pub fn spawn_mesh_snake(
    world: &mut World,
    mesh: Handle<Mesh>,
    material: Handle<StandardMaterial>,
    inverse_bindposes: Handle<SkinnedMeshInverseBindposes>,
    joints: usize,
    root: Transform,
) -> Entity {
    let chain = spawn_joints(world, joints, root);
    world.spawn((Mesh3d(mesh), MeshMaterial3d(material), root, SkinnedMesh { inverse_bindposes, joints: chain })).id()
}
