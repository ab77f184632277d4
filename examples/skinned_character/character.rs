//! The skinned-character scene: the generated worm (assets/character/worm.gltf)
//! as Bevy's triangle mesh, and beside it its SDF body (worm.sdf.ron) bound to
//! the same skeleton by an `SdfSkin`, both moved by the same `AnimationPlayer`.

use bevy::mesh::skinning::{SkinnedMesh, SkinnedMeshInverseBindposes};
use bevy::prelude::*;
use bevy::world_serialization::WorldInstanceReady;
use bevy_nlst::prelude::*;

/// Where each worm stands.
pub const MESH_AT: Vec3 = Vec3::new(-0.8, 0.0, 0.0);
pub const SDF_AT: Vec3 = Vec3::new(0.8, 0.0, 0.0);

/// The SDF worm, waiting for the mesh's skeleton.
#[derive(Component)]
pub struct SdfWorm;

pub fn setup(
    mut commands: Commands,
    assets: Res<AssetServer>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut materials: ResMut<Assets<StandardMaterial>>,
) {
    commands
        .spawn((
            WorldAssetRoot(assets.load(GltfAssetLabel::Scene(0).from_asset("character/worm.gltf"))),
            Transform::from_translation(MESH_AT),
        ))
        .observe(bind_skeleton);
    // The glTF material's base colour factor is linear.
    let material =
        SdfMaterial { base_color: Color::linear_rgb(0.85, 0.45, 0.35), perceptual_roughness: 0.6, ..default() };
    commands.spawn((
        SdfShape(assets.load("character/worm.sdf.ron")),
        material,
        Transform::from_translation(SDF_AT),
        SdfWorm,
    ));
    commands.spawn((
        Mesh3d(meshes.add(Plane3d::default().mesh().size(6.0, 6.0))),
        MeshMaterial3d(materials.add(Color::srgb(0.55, 0.55, 0.6))),
    ));
    // Both worms cast shadows onto the floor (one cascade of 1024² over the scene).
    commands.spawn((
        DirectionalLight { illuminance: 8_000.0, shadow_maps_enabled: true, ..default() },
        Transform::from_xyz(2.0, 6.0, 5.0).looking_at(Vec3::ZERO, Vec3::Y),
        bevy::light::CascadeShadowConfigBuilder { num_cascades: 1, maximum_distance: 12.0, ..default() }.build(),
    ));
    commands.insert_resource(bevy::light::DirectionalLightShadowMap { size: 1024 });
    commands.insert_resource(GlobalAmbientLight { brightness: 500.0, ..default() });
}

/// Once the glTF scene is spawned: play its animation, and bind the SDF worm
/// to its skeleton, with the mesh's vertex weights baked into a volume.
#[allow(clippy::too_many_arguments)]
pub fn bind_skeleton(
    ready: On<WorldInstanceReady>,
    mut commands: Commands,
    assets: Res<AssetServer>,
    children: Query<&Children>,
    players: Query<Entity, With<AnimationPlayer>>,
    skinned: Query<(Entity, &SkinnedMesh, &Mesh3d)>,
    parents: Query<&ChildOf>,
    bindposes: Res<Assets<SkinnedMeshInverseBindposes>>,
    meshes: Res<Assets<Mesh>>,
    worms: Query<Entity, With<SdfWorm>>,
    mut graphs: ResMut<Assets<AnimationGraph>>,
) {
    let descendants: Vec<Entity> = children.iter_descendants(ready.entity).collect();
    let clip = assets.load(GltfAssetLabel::Animation(0).from_asset("character/worm.gltf"));
    let (graph, node) = AnimationGraph::from_clip(clip);
    for player in descendants.iter().filter_map(|&e| players.get(e).ok()) {
        let mut animation = AnimationPlayer::default();
        animation.play(node).repeat();
        commands.entity(player).insert((animation, AnimationGraphHandle(graphs.add(graph.clone()))));
    }
    let Some((mesh_entity, skin, mesh)) = descendants.iter().find_map(|&e| skinned.get(e).ok()) else {
        warn!("worm.gltf has no skinned mesh");
        return;
    };
    let Some(inverse_bindposes) = bindposes.get(&skin.inverse_bindposes) else { return };
    let weights = meshes
        .get(&mesh.0)
        .and_then(|m| SdfSkinWeights::from_mesh(m, 24, 0.4).ok())
        .unwrap_or(SdfSkinWeights::Bones { support: 0.6 });
    let mut sdf_skin =
        SdfSkin::from_skinned_mesh(skin, inverse_bindposes, |e| parents.get(e).ok().map(|p| p.parent()), weights);
    // Posed relative to the mesh, so the SDF worm moves beside it, not onto it.
    sdf_skin.root = Some(mesh_entity);
    for worm in &worms {
        commands.spawn((sdf_skin.clone(), DeformerOf(worm)));
    }
}
