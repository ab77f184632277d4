//! Skeletal animation (issue 4): an SDF bound to the glTF character's skeleton
//! follows Bevy's own skinning, and the GPU traces the animated skin as the CPU
//! does at three animation times, in both weight modes; an elbow at 150° (where
//! linear blend skinning folds) is flagged, finite and ends.

mod support;

use bevy::camera::RenderTarget;
use bevy::mesh::VertexAttributeValues;
use bevy::mesh::skinning::{SkinnedMesh, SkinnedMeshInverseBindposes};
use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use bevy::world_serialization::WorldInstanceReady;
use bevy_nlst::nlst::deform::{DeformStack, Deformation, Deformer, WeightVolume};
use bevy_nlst::nlst::frame::Camera as CoreCamera;
use bevy_nlst::nlst::glam::{DAffine3, DVec3};
use bevy_nlst::nlst::gpu::{GpuObject, GpuStack, GpuTraceParams, trace_method};
use bevy_nlst::nlst::scene::Scene;
use bevy_nlst::nlst::trace::{Method, Outcome, TraceSettings};
use bevy_nlst::prelude::*;
use support::app::{capture, headless_app, pixel, save, spawn_camera};
use support::gpu::Gpu;

const GLTF: &str = "character/worm.gltf";

/// The glTF worm with its animation paused, and an SDF worm at the same place
/// bound to its skeleton with `weights` (`None`: baked from the mesh).
struct Character {
    app: App,
    shape: Entity,
    skin: Entity,
}

#[derive(Resource, Default)]
struct Ready(Option<Entity>);

fn character(volume: bool) -> Character {
    character_with(volume, |_| {})
}

/// As [`character`], with `setup` run on the app before it is finished.
fn character_with(volume: bool, setup: impl FnOnce(&mut App)) -> Character {
    let mut app = support::app::headless_app_with(setup);
    app.init_resource::<Ready>();
    let scene = app.world().resource::<AssetServer>().load(GltfAssetLabel::Scene(0).from_asset(GLTF));
    app.world_mut().spawn(WorldAssetRoot(scene)).observe(|ready: On<WorldInstanceReady>, mut r: ResMut<Ready>| {
        r.0 = Some(ready.entity);
    });
    let sdf = app.world().resource::<AssetServer>().load("character/worm.sdf.ron");
    let shape = app.world_mut().spawn(SdfShape(sdf)).id();
    let mut root = None;
    for _ in 0..300 {
        app.update();
        root = app.world().resource::<Ready>().0;
        if root.is_some() {
            break;
        }
    }
    let root = root.expect("worm.gltf spawned");
    let world = app.world_mut();
    let mut descendants = vec![root];
    let mut i = 0;
    while i < descendants.len() {
        if let Some(children) = world.get::<Children>(descendants[i]) {
            descendants.extend(children.iter());
        }
        i += 1;
    }
    let (mesh_entity, skinned, mesh) = descendants
        .iter()
        .find_map(|&e| {
            let s = world.get::<SkinnedMesh>(e)?;
            Some((e, s.clone(), world.get::<Mesh3d>(e)?.0.clone()))
        })
        .expect("a skinned mesh");
    let ibms =
        world.resource::<Assets<SkinnedMeshInverseBindposes>>().get(&skinned.inverse_bindposes).unwrap().to_vec();
    let weights = if volume {
        SdfSkinWeights::from_mesh(world.resource::<Assets<Mesh>>().get(&mesh).unwrap(), 24, 0.4).unwrap()
    } else {
        // Above the body's radius (0.33 at the head) plus the hull margin (0.19).
        SdfSkinWeights::Bones { support: 0.6 }
    };
    let parents: Vec<Option<Entity>> =
        skinned.joints.iter().map(|&j| world.get::<ChildOf>(j).map(|c| c.parent())).collect();
    let mut skin = SdfSkin::from_skinned_mesh(
        &skinned,
        &ibms,
        |e| skinned.joints.iter().position(|&j| j == e).and_then(|i| parents[i]),
        weights,
    );
    skin.root = Some(mesh_entity);
    let skin = world.spawn((skin, DeformerOf(shape))).id();
    // The animation, paused, so each test picks its times.
    let clip = world.resource::<AssetServer>().load(GltfAssetLabel::Animation(0).from_asset(GLTF));
    let (graph, node) = AnimationGraph::from_clip(clip);
    let graph = world.resource_mut::<Assets<AnimationGraph>>().add(graph);
    let player = descendants.iter().copied().find(|&e| world.get::<AnimationPlayer>(e).is_some()).expect("a player");
    let mut animation = AnimationPlayer::default();
    animation.play(node).pause();
    world.entity_mut(player).insert((animation, AnimationGraphHandle(graph)));
    world.insert_resource(AnimationAt(node, player));
    for _ in 0..30 {
        app.update();
    }
    Character { app, shape, skin }
}

/// Bevy's skinning of the mesh: joint matrices, and the mesh's bind-pose
/// vertices with their joints and weights.
struct BevySkinning {
    matrices: Vec<Mat4>,
    positions: Vec<Vec3>,
    joints: Vec<[u16; 4]>,
    weights: Vec<[f32; 4]>,
}

#[derive(Resource)]
struct AnimationAt(AnimationNodeIndex, Entity);

impl Character {
    /// Poses the skeleton at `t` seconds and returns the SDF's deformation stack.
    fn at(&mut self, t: f32) -> DeformStack {
        let AnimationAt(node, player) = *self.app.world().resource::<AnimationAt>();
        self.app.world_mut().get_mut::<AnimationPlayer>(player).unwrap().animation_mut(node).unwrap().seek_to(t);
        self.app.update();
        self.app.update();
        let layer = self.app.world().get::<SdfDeformer>(self.skin).unwrap().deformer.clone();
        let g = self.app.world().get::<GlobalTransform>(self.shape).unwrap().affine();
        let affine = DAffine3::from_cols_array(&g.to_cols_array().map(f64::from));
        DeformStack::new(vec![layer, Deformer::Affine(affine)])
    }

    /// Every joint's matrix as Bevy's skinning makes it, `GlobalTransform · inverse bind pose`.
    fn bevy_joint_matrices(&mut self) -> BevySkinning {
        let world = self.app.world_mut();
        let (skinned, mesh) = world.query::<(&SkinnedMesh, &Mesh3d)>().single(world).unwrap();
        let (skinned, mesh) = (skinned.clone(), mesh.0.clone());
        let ibms = world.resource::<Assets<SkinnedMeshInverseBindposes>>().get(&skinned.inverse_bindposes).unwrap();
        let matrices = skinned
            .joints
            .iter()
            .zip(ibms.iter())
            .map(|(&j, ibm)| world.get::<GlobalTransform>(j).unwrap().to_matrix() * *ibm)
            .collect();
        let mesh = world.resource::<Assets<Mesh>>().get(&mesh).unwrap();
        let Some(VertexAttributeValues::Float32x3(p)) = mesh.attribute(Mesh::ATTRIBUTE_POSITION) else { panic!() };
        let Some(VertexAttributeValues::Uint16x4(j)) = mesh.attribute(Mesh::ATTRIBUTE_JOINT_INDEX) else { panic!() };
        let Some(VertexAttributeValues::Float32x4(w)) = mesh.attribute(Mesh::ATTRIBUTE_JOINT_WEIGHT) else { panic!() };
        BevySkinning {
            matrices,
            positions: p.iter().map(|v| Vec3::from_array(*v)).collect(),
            joints: j.clone(),
            weights: w.clone(),
        }
    }
}

#[test]
fn sdf_skin_follows_bevys_skinning_of_the_gltf_character() {
    for volume in [false, true] {
        let mut c = character(volume);
        for t in [0.3, 0.9, 1.5] {
            let stack = c.at(t);
            let BevySkinning { matrices, positions, joints, weights } = c.bevy_joint_matrices();
            let Deformer::Skin(skin) = &stack.layers[0] else { panic!("the skin layer comes first") };
            // The shape and the mesh share the glTF root's frame: the joint
            // matrices are Bevy's, and D moves mesh vertices where Bevy's
            // vertex skinning puts them (up to the weight field's difference
            // from the per-vertex weights: bone falloff or the baked volume).
            for (m, ours) in matrices.iter().zip(&skin.joints) {
                let ours = Mat4::from(ours.matrix.as_affine3a());
                assert!(m.abs_diff_eq(ours, 1e-4), "t = {t}: joint matrix {ours} != Bevy's {m}");
            }
            let mut worst: f64 = 0.0;
            for ((p, j), w) in positions.iter().zip(&joints).zip(&weights) {
                let bevy: Vec3 = (0..4).map(|k| matrices[j[k] as usize].transform_point3(*p) * w[k]).sum();
                let sdf = stack.apply(p.as_dvec3());
                worst = worst.max((sdf - bevy.as_dvec3()).length());
            }
            println!("volume {volume}, t = {t}: worst distance of D(vertex) from Bevy's skinned vertex {worst:.4}");
            let bound = if volume { 0.02 } else { 0.08 };
            assert!(worst < bound, "t = {t}: {worst}");
        }
    }
}

#[test]
fn gpu_traces_the_animated_skin_as_the_cpu_does() {
    let gpu = Gpu::shared();
    let body =
        std::fs::read_to_string(format!("{}/assets/character/worm.sdf.ron", env!("CARGO_MANIFEST_DIR"))).unwrap();
    let shape = SdfNode::from_ron(&body, "worm.sdf.ron").unwrap();
    let mut failures = 0;
    for volume in [false, true] {
        let mut c = character(volume);
        let mut moved = Vec::new();
        // The plugin chooses hull triangles once per set of layers; later poses
        // move the vertices on the GPU. The GPU draws every pose from the
        // first pose's triangles, the CPU from a hull built for that pose.
        let mut first: Option<GpuObject> = None;
        for (t, layered) in [(0.3, false), (0.9, false), (1.5, false), (0.9, true)] {
            let mut stack = c.at(t);
            if layered {
                // Skinning among other layers: a grab in rest space before it,
                // a twist of the posed body after it.
                let grab = Kelvinlet::grab(DVec3::new(0.0, 2.6, 0.3), 0.35, DVec3::new(0.0, 0.1, 0.25));
                let twist = TwistWarp { origin: DVec3::ZERO, axis: DVec3::Y, rate: 0.4 };
                stack.layers.insert(0, Deformer::Kelvinlet(grab));
                stack.layers.insert(2, Deformer::Twist(twist));
            }
            if !layered {
                moved.push(stack.apply(DVec3::new(0.0, 2.9, 0.0)));
            }
            let scene = Scene {
                name: format!("worm at {t}"),
                shape: shape.clone(),
                deformations: stack,
                camera: CoreCamera::look_at(DVec3::new(0.0, 1.5, 5.5), DVec3::new(0.0, 1.4, 0.0)),
                hull: Default::default(),
                trace: TraceSettings::default(),
            }
            .prepare()
            .unwrap();
            let cpu = scene.render(Method::Nlst, 96);
            let stack = GpuStack::encode(&scene.scene.deformations);
            let object = match &first {
                Some(base) if base.stack_fits(&stack) => base.with_stack(&stack),
                _ => GpuObject::encode(&scene.sdf, &scene.scene.deformations, &scene.hull),
            };
            first.get_or_insert_with(|| object.clone());
            let params =
                GpuTraceParams::new(&scene.scene.camera, 96, 96, &scene.scene.trace, &scene.sdf, trace_method::NLST);
            let pixels = gpu.trace(&object, &params);
            let nodes = &scene.hull.bvh().nodes;
            let mut depth = vec![0usize; nodes.len()];
            let mut deepest = 0;
            for (i, n) in nodes.iter().enumerate() {
                if n.prim_count == 0 {
                    for c in [n.first_index as usize, n.first_index as usize + 1] {
                        depth[c] = depth[i] + 1;
                        deepest = deepest.max(depth[c]);
                    }
                }
            }
            println!("BVH: {} nodes, depth {deepest}, {} triangles", nodes.len(), scene.hull.triangles.len());
            let (mut differ, mut both, mut within) = (0, 0, 0);
            for (i, (a, b)) in cpu.pixels.iter().zip(&pixels).enumerate() {
                let (ah, bh) = (a.outcome == Outcome::Hit, b.outcome == Outcome::Hit as u32);
                if ah != bh {
                    differ += 1;
                    if differ < 3 {
                        println!(
                            "  differs at ({}, {}): CPU {:?} t {:.4} steps {}, GPU outcome {} t {:.4} steps {}",
                            i % 96,
                            i / 96,
                            a.outcome,
                            a.t,
                            a.stats.steps,
                            b.outcome,
                            b.t,
                            b.steps
                        );
                    }
                } else if ah {
                    both += 1;
                    within += usize::from((b.t as f64 - a.t).abs() <= 1e-3 * scene.object_size());
                }
            }
            let differ_pct = 100.0 * differ as f64 / pixels.len() as f64;
            let within_pct = 100.0 * within as f64 / both.max(1) as f64;
            println!(
                "volume {volume}, t = {t}: masks differ on {differ_pct:.3}%, depth within 1e-3 on {within_pct:.2}% of {both}"
            );
            assert!(both > 300, "the worm is on screen");
            failures += usize::from(!(differ_pct <= 0.2 && within_pct >= 99.5));
            assert!(pixels.iter().all(|p| p.t.is_finite() && p.normal.iter().all(|v| v.is_finite())));
        }
        assert!(moved[0].distance(moved[2]) > 0.3, "the head moves between the three times: {moved:?}");
    }
    assert_eq!(failures, 0, "GPU and CPU differ beyond the thresholds");
}

/// A 64×64 camera on the worm.
fn worm_camera(c: &mut Character) -> (Entity, Handle<Image>) {
    spawn_camera(&mut c.app, 64, 64, Vec3::new(0.0, 1.5, 5.5), Vec3::new(0.0, 1.4, 0.0), TextureFormat::Rgba8UnormSrgb)
}

/// The worm skinned with its mesh's weights baked into a volume, posed at
/// each of `times` in turn, the volume replaced by `swapped` (the same grid,
/// other weights) before the last: the frame drawn at the end.
fn volume_worm_frames(times: &[f32], swapped: Option<&dyn Fn(&WeightVolume) -> WeightVolume>) -> Image {
    let mut c = character(true);
    let (_, image) = worm_camera(&mut c);
    let mut shot = None;
    for (i, &t) in times.iter().enumerate() {
        if i + 1 == times.len()
            && let Some(swap) = swapped
        {
            let mut skin = c.app.world_mut().get_mut::<SdfSkin>(c.skin).unwrap();
            let SdfSkinWeights::Volume(v) = &skin.weights else { panic!("a volume") };
            skin.weights = SdfSkinWeights::Volume(std::sync::Arc::new(swap(v)));
        }
        c.at(t);
        shot = Some(capture(&mut c.app, &image, 4));
    }
    shot.unwrap()
}

#[test]
fn a_new_pose_writes_the_joints_and_a_new_weight_volume_is_written_whole() {
    // A new pose of a skin with a weight volume writes only the posed floats
    // (nlst::gpu::GpuStack::posed_spans): the volume, the same asset, stays
    // on the GPU as it was. Posed at 0.3 then 0.9, the worm draws as a worm
    // posed at 0.9 at once; with its volume replaced by one of the same grid
    // but other weights (every vertex's weights on its strongest joint), the
    // new volume is written whole and draws as it does from the start.
    let differ = |a: &Image, b: &Image| {
        (0..64).flat_map(|y| (0..64).map(move |x| (x, y))).filter(|&(x, y)| pixel(a, x, y) != pixel(b, x, y)).count()
    };
    let direct = volume_worm_frames(&[0.9], None);
    let posed = volume_worm_frames(&[0.3, 0.9], None);
    save(&posed, concat!(env!("CARGO_TARGET_TMPDIR"), "/skin_volume_posed.png"));
    let body =
        (0..64).flat_map(|y| (0..64).map(move |x| (x, y))).filter(|&(x, y)| pixel(&posed, x, y)[2] < 200).count();
    assert!(body > 150, "the worm is drawn: {body} pixels");
    let by_pose = differ(&posed, &direct);
    let swapped = volume_worm_frames(&[0.3, 0.9], Some(&on_strongest_joint));
    let swapped_direct = volume_worm_frames(&[0.9], Some(&on_strongest_joint));
    let by_swap = differ(&swapped, &swapped_direct);
    let by_weights = differ(&swapped_direct, &direct);
    println!(
        "{body} body pixels; posed then posed again against posed at once: {by_pose} differ; a new volume: {by_swap} (the two volumes: {by_weights})"
    );
    assert!(by_pose <= 4, "{by_pose} pixels differ after a new pose");
    assert!(by_weights > 20, "the control: the other weights draw another worm ({by_weights} pixels)");
    assert!(by_swap <= 4, "{by_swap} pixels differ after a new volume");
}

/// Every vertex's weights on its strongest joint: a volume of the same grid
/// as `v`, other weights.
fn on_strongest_joint(v: &WeightVolume) -> WeightVolume {
    let mut out = v.clone();
    for w in &mut out.weights {
        let best = w.iter().copied().fold((0, 0.0f32), |a, e| if e.1 > a.1 { e } else { a });
        *w = [(best.0, 1.0), (0, 0.0), (0, 0.0), (0, 0.0)];
    }
    out
}

/// The worm skinned with a weight volume, seen by a camera with a
/// motion-vector prepass, frame by frame (tag 0 on): posed at 0.3 and 0.35
/// in turn until [`SWAPPED_AT`], at 0.3 until [`MOVED_AT`], at 0.9 from then
/// on; its volume replaced before frame
/// [`SWAPPED_AT`] by the one on each vertex's strongest joint where `swap`,
/// else that one from the start. Returns the motion vectors read back by tag.
fn volume_worm_motion(swap: bool) -> (std::collections::BTreeMap<u32, Vec<[f32; 2]>>, Image) {
    use bevy::core_pipeline::prepass::{DepthPrepass, MotionVectorPrepass};
    use support::prepass_readback;
    let mut buffer = None;
    let mut c = character_with(true, |app| {
        buffer = Some(prepass_readback::add(app, 64, prepass_readback::Read::MotionVectors))
    });
    let set_weights = |c: &mut Character| {
        let mut skin = c.app.world_mut().get_mut::<SdfSkin>(c.skin).unwrap();
        let SdfSkinWeights::Volume(v) = &skin.weights else { panic!("a volume") };
        skin.weights = SdfSkinWeights::Volume(std::sync::Arc::new(on_strongest_joint(v)));
    };
    if !swap {
        set_weights(&mut c);
    }
    let (camera, image) = worm_camera(&mut c);
    c.app.world_mut().entity_mut(camera).insert((DepthPrepass, MotionVectorPrepass));
    let frames = prepass_readback::collect(&mut c.app, buffer.unwrap());
    let AnimationAt(node, player) = *c.app.world().resource::<AnimationAt>();
    let seek = |c: &mut Character, t: f32| {
        c.app.world_mut().get_mut::<AnimationPlayer>(player).unwrap().animation_mut(node).unwrap().seek_to(t);
    };
    // Until the specialised tracer draws (the interpreter draws until then).
    seek(&mut c, 0.3);
    for _ in 0..300 {
        c.app.update();
        let d = c.app.world().resource::<NlstDiagnostics>();
        if d.traces > 0 && d.specialised_traces == d.traces {
            break;
        }
    }
    for tag in 0..MOVED_AT + 6 {
        if swap && tag == SWAPPED_AT {
            set_weights(&mut c);
        }
        // Before the swap, two poses in turn: encodings of the old volume
        // that a later pose must not be written over.
        let t = match tag {
            _ if tag < SWAPPED_AT => 0.3 + 0.05 * (tag % 2) as f32,
            _ if tag < MOVED_AT => 0.3,
            _ => 0.9,
        };
        seek(&mut c, t);
        c.app.world_mut().resource_mut::<prepass_readback::FrameTag>().0 = 100 + tag;
        c.app.update();
    }
    for _ in 0..6 {
        c.app.update();
    }
    // Out of every view for a few frames and back: the render world uploads
    // the object anew, its stack whole from the main world's encoding.
    c.app.world_mut().entity_mut(c.shape).insert(Visibility::Hidden);
    for _ in 0..3 {
        c.app.update();
    }
    c.app.world_mut().entity_mut(c.shape).insert(Visibility::Inherited);
    let shot = capture(&mut c.app, &image, 6);
    let frames = frames.lock().unwrap();
    (frames.iter().filter(|(tag, _)| *tag >= 100).map(|(tag, m)| (tag - 100, m.clone())).collect(), shot)
}

const SWAPPED_AT: u32 = 3;
const MOVED_AT: u32 = 9;

#[test]
fn motion_vectors_of_a_weight_volume_skin_follow_a_new_volume() {
    // The deformation's motion vectors read the stack of the frame before,
    // of which a new pose writes only the posed floats while the weight
    // volume stays the same. A new volume must reach that copy too: the worm
    // whose volume was replaced (frame 3) and then posed anew (frame 9) has,
    // from two frames after the swap on, the motion vectors of the worm that
    // had the new volume from the start, still or moving. (Writing only the
    // posed floats after the swap leaves the old volume in the previous
    // stack: the still worm then moves by the difference of the volumes; a
    // new pose written over an encoding of the old volume draws the old one
    // once the object is uploaded anew, which hiding it and showing it
    // again does.)
    let (swapped, swapped_shot) = volume_worm_motion(true);
    let (direct, direct_shot) = volume_worm_motion(false);
    let moving = |m: &Vec<[f32; 2]>| m.iter().filter(|v| v[0].hypot(v[1]) * 64.0 > 0.25).count();
    let (mut compared, mut moved) = (0, 0);
    for (tag, m) in &direct {
        let Some(s) = swapped.get(tag) else { continue };
        let differ = m.iter().zip(s).filter(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]) * 64.0 > 0.01).count();
        println!(
            "frame {tag}: {} pixels moving by over a quarter pixel, {} after the swap; {differ} differ by over 0.01 px",
            moving(m),
            moving(s)
        );
        if *tag >= SWAPPED_AT + 2 {
            compared += 1;
            moved = moved.max(moving(m));
            assert!(differ <= 2, "frame {tag}: the motion vectors of {differ} pixels differ after a new volume");
        }
    }
    assert!(compared >= 8, "frames compared: {compared}");
    assert!(moved > 100, "the control: the new pose moves the worm ({moved} pixels)");
    // Hidden and shown again, each uploaded whole from the main world's
    // encoding of its last pose: the same worm.
    let pixels = || (0..64).flat_map(|y| (0..64).map(move |x| (x, y)));
    let body = pixels().filter(|&(x, y)| pixel(&direct_shot, x, y)[2] < 200).count();
    let differ = pixels().filter(|&(x, y)| pixel(&swapped_shot, x, y) != pixel(&direct_shot, x, y)).count();
    println!("shown again: {body} body pixels, {differ} differ");
    assert!(body > 150, "the worm is drawn again ({body} pixels)");
    assert!(differ <= 4, "{differ} pixels differ once the worm is uploaded anew");
}

#[test]
fn a_rebased_weight_volume_skin_uploads_its_pose_not_its_volume() {
    // A two-bone arm modelled 300 units out from its shape's origin (the
    // SDF's own translation, not a placement), so it is traced in a space
    // moved near it, its layers moved with it (docs/design.md, "Rebased
    // objects"); its weights baked into a volume around it. Bent a little
    // more every frame and seen by a camera with a motion-vector prepass,
    // each frame writes the pose into the stack and into the previous
    // frame's copy, not the volume: the bytes the plugin uploads a frame
    // stay far below the volume's. The control: a frame that brings a new
    // volume (an equal copy) uploads it.
    use bevy::core_pipeline::prepass::{DepthPrepass, MotionVectorPrepass};
    use bevy_nlst::nlst::deform::{LinearBlendSkin, SkinJoint};
    let far = Vec3::new(300.0, 0.0, 0.0);
    let mut app = headless_app();
    let upper = app.world_mut().spawn(Transform::from_translation(far - Vec3::X * 1.2)).id();
    let fore = app.world_mut().spawn((Transform::from_xyz(1.2, 0.0, 0.0), ChildOf(upper))).id();
    let at = far.as_dvec3();
    let arm = SdfNode::capsule(at - DVec3::X * 1.2, at, 0.25)
        .smooth_union(SdfNode::capsule(at, at + DVec3::X * 1.2, 0.22), 0.1);
    let sdf = Sdf::new(arm).unwrap();
    assert!(sdf.program().rebase_origin().is_some(), "the arm is traced rebased");
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(sdf);
    let shape = app.world_mut().spawn((SdfShape(sdf), SdfMaterial::default())).id();
    let bone = |head: DVec3| SkinJoint { head, tail: head + DVec3::X * 1.2, matrix: DAffine3::IDENTITY };
    let bones = LinearBlendSkin::from_bones(vec![bone(at - DVec3::X * 1.2), bone(at)], 0.6);
    let volume = WeightVolume::bake(at - DVec3::new(1.8, 0.6, 0.6), at + DVec3::new(1.8, 0.6, 0.6), 24, |x| {
        bones.bone_weights(x).into_iter().map(|(j, w, _)| (j as u32, w)).collect()
    });
    // Each grid vertex's four (joint, weight) entries, 4 bytes each.
    let volume_bytes = 32 * volume.weights.len() as u64;
    let ibms = vec![Mat4::from_translation(-(far - Vec3::X * 1.2)), Mat4::from_translation(-far)];
    let weights = SdfSkinWeights::Volume(std::sync::Arc::new(volume));
    let skin = app
        .world_mut()
        .spawn((SdfSkin::new(vec![upper, fore], ibms, &[None, Some(0)], weights), DeformerOf(shape)))
        .id();
    let (camera, image) =
        spawn_camera(&mut app, 64, 64, far + Vec3::new(0.0, 0.5, 4.0), far, TextureFormat::Rgba8UnormSrgb);
    app.world_mut().entity_mut(camera).insert((DepthPrepass, MotionVectorPrepass));
    let mut frame = 0;
    let mut bend = |app: &mut App| {
        frame += 1;
        app.world_mut()
            .entity_mut(fore)
            .insert(Transform::from_xyz(1.2, 0.0, 0.0).with_rotation(Quat::from_rotation_z(0.2 + 0.01 * frame as f32)));
        app.update();
        app.world().resource::<NlstDiagnostics>().clone()
    };
    for _ in 0..300 {
        let d = bend(&mut app);
        if d.traces > 0 && d.specialised_traces == d.traces {
            break;
        }
    }
    let posed: Vec<u64> = (0..8).map(|_| bend(&mut app).uploaded_bytes).collect();
    let shot = capture(&mut app, &image, 4);
    save(&shot, concat!(env!("CARGO_TARGET_TMPDIR"), "/rebased_volume_arm.png"));
    let drawn =
        (0..64).flat_map(|y| (0..64).map(move |x| (x, y))).filter(|&(x, y)| pixel(&shot, x, y)[2] < 200).count();
    // A new volume, equal to the old: written whole, into the stack and (a
    // frame later) into the previous frame's copy.
    let mut skin_layer = app.world_mut().get_mut::<SdfSkin>(skin).unwrap();
    let SdfSkinWeights::Volume(v) = &skin_layer.weights else { panic!("a volume") };
    skin_layer.weights = SdfSkinWeights::Volume(std::sync::Arc::new((**v).clone()));
    let swapped: Vec<u64> = (0..4).map(|_| bend(&mut app).uploaded_bytes).collect();
    println!(
        "volume {volume_bytes} bytes; uploaded per posed frame {posed:?}; after a new volume {swapped:?}; {drawn} pixels drawn"
    );
    assert!(drawn > 100, "the arm is drawn ({drawn} pixels)");
    assert!(
        posed.iter().all(|&b| b > 0 && b < volume_bytes / 10),
        "a new pose uploads {posed:?} bytes, the volume is {volume_bytes}"
    );
    assert!(swapped.iter().sum::<u64>() >= 2 * volume_bytes, "the control: a new volume is uploaded ({swapped:?})");
}

#[test]
fn elbow_at_150_degrees_is_flagged_and_finite() {
    // A generated two-joint arm built in code: the forearm joint turned 150°.
    let mut app = headless_app();
    app.world_mut().resource_mut::<NlstSettings>().debug_view = NlstDebugView::Flags;
    let upper = app.world_mut().spawn(Transform::from_xyz(-1.2, 0.0, 0.0)).id();
    let fore = app
        .world_mut()
        .spawn((
            Transform::from_xyz(1.2, 0.0, 0.0).with_rotation(Quat::from_rotation_z(150f32.to_radians())),
            ChildOf(upper),
        ))
        .id();
    let arm = SdfNode::capsule(DVec3::new(-1.2, 0.0, 0.0), DVec3::ZERO, 0.25)
        .smooth_union(SdfNode::capsule(DVec3::ZERO, DVec3::new(1.2, 0.0, 0.0), 0.22), 0.1);
    let sdf = app.world_mut().resource_mut::<Assets<Sdf>>().add(Sdf::new(arm).unwrap());
    let shape = app.world_mut().spawn((SdfShape(sdf), SdfMaterial::default())).id();
    let ibms = vec![Mat4::from_translation(Vec3::new(1.2, 0.0, 0.0)), Mat4::IDENTITY];
    let skin = SdfSkin::new(vec![upper, fore], ibms, &[None, Some(0)], SdfSkinWeights::Bones { support: 0.6 });
    let layer = app.world_mut().spawn((skin, DeformerOf(shape))).id();
    app.world_mut()
        .spawn((DirectionalLight::default(), Transform::from_xyz(1.0, 2.0, 3.0).looking_at(Vec3::ZERO, Vec3::Y)));
    let image = Image::new_target_texture(96, 96, TextureFormat::Rgba8UnormSrgb, None);
    let handle = app.world_mut().resource_mut::<Assets<Image>>().add(image);
    app.world_mut().spawn((
        Camera3d::default(),
        RenderTarget::Image(handle.clone().into()),
        Transform::from_xyz(-0.4, 0.8, 4.0).looking_at(Vec3::new(-0.4, 0.2, 0.0), Vec3::Y),
    ));
    let shot = capture(&mut app, &handle, 4);
    save(&shot, concat!(env!("CARGO_TARGET_TMPDIR"), "/elbow_150_flags.png"));
    // The layer is the 150° pose, and its Jacobian folds inside the elbow.
    let Deformer::Skin(s) = &app.world().get::<SdfDeformer>(layer).unwrap().deformer else { panic!() };
    let folded = (0..100 * 100).any(|i| {
        let x = DVec3::new(-0.5 + (i % 100) as f64 * 0.01, -0.5 + (i / 100) as f64 * 0.01, 0.0);
        s.jacobian(x).determinant() <= 0.0
    });
    assert!(folded, "150° must fold space inside the elbow");
    // Flagged pixels are linear (1, 0.1, 0.1): sRGB (255, 89, 89).
    let background = pixel(&shot, 0, 0);
    let (mut red, mut lit) = (0, 0);
    for y in 0..96 {
        for x in 0..96 {
            let [r, g, b, _] = pixel(&shot, x, y);
            let flagged = r > 200 && r.abs_diff(g) > 100 && g.abs_diff(b) < 20;
            red += usize::from(flagged);
            lit += usize::from(!flagged && r.abs_diff(background[0]) > 30);
        }
    }
    assert!(red > 0, "fold-over pixels are flagged red in the Flags view");
    assert!(lit > 300, "the rest of the arm is drawn ({lit} pixels)");
}

#[test]
fn gizmos_draw_the_skin_bones_on_the_posed_skeleton() {
    // The worm's skeleton posed at t = 0.9, seen with NlstGizmosPlugin drawing
    // only the skins' bones, in magenta: every magenta pixel lies within 3 px
    // of a bone projected from Bevy's own joint matrices (GlobalTransform ·
    // inverse bind pose, as its vertex skinning uses them) and each bone's
    // head is drawn; with the skin gizmos off (the control), none is.
    let shoot = |skins: bool| {
        let mut c = character_with(false, |app| {
            app.add_plugins(NlstGizmosPlugin);
        });
        *c.app.world_mut().resource_mut::<NlstGizmos>() = NlstGizmos {
            hulls: false,
            bounds: false,
            effectors: false,
            lattices: false,
            skins,
            effector_color: Color::srgb(1.0, 0.0, 1.0),
            ..default()
        };
        // Bones lie inside the body: drawn over it.
        let mut store = c.app.world_mut().resource_mut::<GizmoConfigStore>();
        store.config_mut::<DefaultGizmoConfigGroup>().0.depth_bias = -1.0;
        c.at(0.9);
        let BevySkinning { matrices, .. } = c.bevy_joint_matrices();
        let skin = c.app.world().get::<SdfSkin>(c.skin).unwrap().clone();
        let bones: Vec<(Vec3, Vec3)> = matrices
            .iter()
            .zip(&skin.bones)
            .map(|(m, [h, t])| (m.transform_point3(*h), m.transform_point3(*t)))
            .collect();
        let (lo, hi) =
            bones.iter().fold((Vec3::MAX, Vec3::MIN), |(lo, hi), (h, t)| (lo.min(h.min(*t)), hi.max(h.max(*t))));
        let centre = (lo + hi) / 2.0;
        let n = 96;
        let image = Image::new_target_texture(n, n, TextureFormat::Rgba8UnormSrgb, None);
        let image = c.app.world_mut().resource_mut::<Assets<Image>>().add(image);
        let eye = centre + Vec3::new(0.0, 0.5, 2.5 * (hi - lo).length().max(1.0));
        let camera = c
            .app
            .world_mut()
            .spawn((
                Camera3d::default(),
                Camera { clear_color: ClearColorConfig::Custom(Color::srgb(0.0, 0.0, 1.0)), ..default() },
                RenderTarget::Image(image.clone().into()),
                Transform::from_translation(eye).looking_at(centre, Vec3::Y),
                bevy::core_pipeline::tonemapping::Tonemapping::None,
                Msaa::Off,
            ))
            .id();
        let shot = capture(&mut c.app, &image, 4);
        let world = c.app.world();
        let (view, at) = (world.get::<Camera>(camera).unwrap(), world.get::<GlobalTransform>(camera).unwrap());
        let projected: Vec<(Vec2, Vec2)> = bones
            .iter()
            .filter_map(|(h, t)| Some((view.world_to_viewport(at, *h).ok()?, view.world_to_viewport(at, *t).ok()?)))
            .collect();
        (shot, projected)
    };
    let (shot, bones) = shoot(true);
    save(&shot, concat!(env!("CARGO_TARGET_TMPDIR"), "/skin_gizmo_bones.png"));
    let magenta: Vec<Vec2> = (0..shot.width() * shot.height())
        .filter(|i| pixel(&shot, i % shot.width(), i / shot.width())[..3] == [255, 0, 255])
        .map(|i| Vec2::new((i % shot.width()) as f32 + 0.5, (i / shot.width()) as f32 + 0.5))
        .collect();
    let distance = |p: Vec2, (a, b): (Vec2, Vec2)| {
        let d = b - a;
        let t = ((p - a).dot(d) / d.length_squared().max(1e-9)).clamp(0.0, 1.0);
        (p - (a + d * t)).length()
    };
    let off = magenta.iter().filter(|&&p| bones.iter().all(|&b| distance(p, b) > 3.0)).count();
    let heads_drawn = bones.iter().filter(|(h, _)| magenta.iter().any(|p| (*p - *h).length() < 3.0)).count();
    println!(
        "{} bones; {} magenta pixels, {off} off every bone; {heads_drawn} heads drawn",
        bones.len(),
        magenta.len()
    );
    assert!(bones.len() >= 2 && magenta.len() > 20, "the bones are drawn");
    assert_eq!(off, 0, "every bone pixel lies on a posed bone");
    assert_eq!(heads_drawn, bones.len(), "each bone's head is drawn");
    let (control, _) = shoot(false);
    let none = (0..control.width() * control.height())
        .filter(|i| pixel(&control, i % control.width(), i / control.width())[..3] == [255, 0, 255])
        .count();
    assert_eq!(none, 0, "with the skin gizmos off, no bone is drawn");
}
