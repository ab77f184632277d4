//! The paths that keep a frame cheap, on the CPU, against the reference:
//! hulls whose triangles were chosen for another pose (the GPU re-deforms them
//! each frame instead of subdividing anew), their refit BVH, objects placed
//! by a transform applied to the rays instead of to the hull, and the
//! decimated hull of an undeformed shape.

use glam::{DAffine3, DMat3, DQuat, DVec3};
use nlst::deform::{DeformStack, Deformer};
use nlst::frame::{ErrorMetrics, Frame, compare};
use nlst::hull::{ChosenFor, DeformedHull};
use nlst::math::{EDGE_SLACK, ray_triangle};
use nlst::scene::{PreparedScene, Scene};
use nlst::trace::{Method, Outcome, Placement, TraceTarget};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

const SIZE: u32 = 160;

fn scene(name: &str) -> PreparedScene {
    Scene::load(format!("{}/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR"))).unwrap().prepare().unwrap()
}

/// The pose part way (`s` of the way) from rest for the layers that have an
/// amount; other layers unchanged.
fn partial_pose(stack: &DeformStack, s: f64) -> DeformStack {
    use nlst::deform::KelvinletBrush;
    DeformStack::new(
        stack
            .layers
            .iter()
            .map(|l| match l {
                Deformer::Twist(t) => Deformer::Twist(nlst::deform::TwistWarp { rate: t.rate * s, ..*t }),
                Deformer::Bend(b) => Deformer::Bend(nlst::deform::BendWarp { curvature: b.curvature * s, ..b.clone() }),
                Deformer::Kelvinlet(k) => {
                    let mut k = k.clone();
                    match &mut k.brush {
                        KelvinletBrush::Grab { displacement } => *displacement *= s,
                        KelvinletBrush::Twist { rotation } => *rotation *= s,
                        KelvinletBrush::Scale { rate } => *rate *= s,
                        KelvinletBrush::Pinch { strain } => *strain *= s,
                    }
                    Deformer::Kelvinlet(k)
                }
                Deformer::Lattice(f) => {
                    let mut f = f.clone();
                    f.displacements.iter_mut().for_each(|d| *d *= s);
                    Deformer::Lattice(f)
                }
                Deformer::Skin(skin) => {
                    // Each joint turned part of the way about its bone's head,
                    // the head moved part of the way to where the pose takes it.
                    let mut skin = skin.clone();
                    for joint in &mut skin.joints {
                        let (scale, rotation, _) = joint.matrix.to_scale_rotation_translation();
                        let rotation = DQuat::IDENTITY.slerp(rotation, s);
                        let linear = DMat3::from_quat(rotation) * DMat3::from_diagonal(DVec3::ONE.lerp(scale, s));
                        let head = joint.head.lerp(joint.matrix.transform_point3(joint.head), s);
                        joint.matrix = DAffine3::from_mat3_translation(linear, head - linear * joint.head);
                    }
                    Deformer::Skin(skin)
                }
                other => other.clone(),
            })
            .collect(),
    )
}

#[test]
fn a_refit_bvh_finds_every_crossing_of_its_triangles() {
    let s = scene("twisted_bar");
    let earlier = DeformedHull::new(&s.rest_hull, &partial_pose(&s.scene.deformations, 0.3), &s.scene.hull);
    let hull = earlier.redeform(&s.scene.deformations);
    let mut rng = SmallRng::seed_from_u64(7);
    let (mut rays, mut crossings) = (0, 0);
    for _ in 0..3000 {
        let o = s.scene.camera.eye;
        let aim = DVec3::new(rng.random_range(-1.5..1.5), rng.random_range(-1.6..1.6), rng.random_range(-1.5..1.5));
        let d = (aim - o).normalize();
        let mut brute: Vec<f64> = hull
            .triangles
            .iter()
            .filter_map(|t| ray_triangle(o, d, t.map(|i| hull.world[i as usize]), EDGE_SLACK).map(|h| h.t))
            .collect();
        brute.sort_by(f64::total_cmp);
        brute.dedup_by(|b, a| (*b - *a).abs() <= 1e-9 * (1.0 + o.length()));
        let found: Vec<f64> = hull.crossings(o, d).iter().map(|c| c.t).collect();
        rays += usize::from(!brute.is_empty());
        crossings += found.len();
        assert_eq!(found.len(), brute.len(), "ray {d}: the refit BVH misses crossings");
        for (a, b) in found.iter().zip(&brute) {
            assert!((a - b).abs() < 1e-9, "ray {d}: {a} vs {b}");
        }
    }
    println!("{rays} rays met the hull, {crossings} crossings, all found through the refit BVH");
    assert!(rays > 500);
}

#[test]
fn nlst_through_a_hull_chosen_for_another_pose_matches_the_reference() {
    println!("| scene | triangles chosen at | hit/miss % | depth p99 | budget exhausted (own hull: n) |");
    for name in ["twisted_bar", "grabbed_sphere", "layered_stack", "pinched_torus"] {
        let s = scene(name);
        let reference = s.render(Method::Reference, SIZE);
        let own = s.render(Method::Nlst, SIZE).summary().budget_exhausted;
        for at in [0.0, 0.5] {
            let earlier = DeformedHull::new(&s.rest_hull, &partial_pose(&s.scene.deformations, at), &s.scene.hull);
            let hull = earlier.redeform(&s.scene.deformations);
            let target = TraceTarget { hull: &hull, ..s.target() };
            let frame = Frame::render(&target, &s.scene.camera, SIZE, SIZE, Method::Nlst, &s.scene.trace);
            let m = compare(&reference.image(), &frame.image(), s.object_size());
            let summary = frame.summary();
            println!(
                "| {name} | {at} of the pose | {:.4} | {:.2e} | {} ({own}) |",
                m.hit_miss_pct, m.depth_err_p99, summary.budget_exhausted
            );
            assert!(m.both_hit > 1000, "{name}: on screen");
            assert!(m.hit_miss_pct <= 0.1, "{name} from {at}: hit/miss {}%", m.hit_miss_pct);
            assert!(m.depth_err_p99 <= 1e-3, "{name} from {at}: p99 {}", m.depth_err_p99);
            // Budget-exhausted pixels count in hit/miss above; here they are
            // not to be more common than through the pose's own hull.
            assert!(summary.budget_exhausted <= own + 2, "{name} from {at}: {} exhausted", summary.budget_exhausted);
        }
    }
}

#[test]
fn a_placed_object_looks_as_if_its_transform_were_a_deformer() {
    let s = scene("twisted_bar");
    let placement = Placement {
        world_from_object: DAffine3::from_scale_rotation_translation(
            DVec3::splat(1.3),
            DQuat::from_euler(glam::EulerRot::YXZ, 0.7, -0.3, 0.2),
            DVec3::new(0.4, -0.2, 0.3),
        ),
    };
    // The old way: the transform as the stack's last layer, baked into the hull.
    let mut baked = s.scene.deformations.clone();
    baked.layers.push(Deformer::Affine(placement.world_from_object));
    let baked_hull = DeformedHull::new(&s.rest_hull, &baked, &s.scene.hull);
    let baked_target = TraceTarget { deformation: &baked, hull: &baked_hull, ..s.target() };
    let camera = &s.scene.camera;
    let expected = Frame::render(&baked_target, camera, SIZE, SIZE, Method::Reference, &s.scene.trace);
    let placed = Frame::render_placed(&s.target(), &placement, camera, SIZE, SIZE, Method::Nlst, &s.scene.trace);
    let m = compare(&expected.image(), &placed.image(), s.object_size() * 1.3);
    println!(
        "placed NLST against the baked reference: hit/miss {:.4}%, p99 {:.2e}, normal median {:.4}°",
        m.hit_miss_pct, m.depth_err_p99, m.normal_err_median_deg
    );
    assert!(m.both_hit > 2000);
    assert!(m.hit_miss_pct <= 0.1 && m.depth_err_p99 <= 1e-3 && m.normal_err_median_deg <= 1.0);
    // And the placement is not a no-op: unplaced, the image differs.
    let unplaced = Frame::render(&s.target(), camera, SIZE, SIZE, Method::Nlst, &s.scene.trace);
    assert!(compare(&expected.image(), &unplaced.image(), s.object_size()).hit_miss_pct > 5.0);
}

#[test]
fn an_undeformed_shape_draws_through_its_decimated_hull_what_it_draws_through_the_meshed_one() {
    let mut rng = SmallRng::seed_from_u64(11);
    println!("| scene | triangles meshed | decimated | margin meshed | decimated | hit/miss % | depth p99 |");
    for name in ["twisted_bar", "grabbed_sphere", "pinched_torus", "lbs_chain", "ffd_box", "layered_stack", "reentry"] {
        let s = scene(name);
        let coarse = s.rest_hull.simplified(&s.sdf, &s.scene.hull);
        assert!(
            coarse.triangles.len() * 4 <= s.rest_hull.triangles.len(),
            "{name}: {} of {} triangles kept",
            coarse.triangles.len(),
            s.rest_hull.triangles.len()
        );
        // The margin is a lower bound of the distance anywhere on the hull.
        assert!(coarse.margin > 0.0 && coarse.margin <= s.rest_hull.margin, "{name}: margin {}", coarse.margin);
        for _ in 0..20_000 {
            let t = coarse.triangles[rng.random_range(0..coarse.triangles.len())];
            let [a, b, c] = t.map(|i| coarse.positions[i as usize]);
            let (mut u, mut v): (f64, f64) = (rng.random(), rng.random());
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            let p = a + (b - a) * u + (c - a) * v;
            let f = s.sdf.distance(p);
            assert!(f >= coarse.margin, "{name}: f = {f} at {p} on the hull, below its margin {}", coarse.margin);
        }
        // Drawn as the plugin draws an object without layers: NLST, no stack.
        let none = DeformStack::default();
        let hull = DeformedHull::new(&coarse, &none, &s.scene.hull);
        let draw = |hull: &DeformedHull| {
            let target = TraceTarget { deformation: &none, hull, rest_hull: hull, ..s.target() };
            Frame::render(&target, &s.scene.camera, SIZE, SIZE, Method::Nlst, &s.scene.trace).image()
        };
        let m = compare(&draw(&s.undeformed_hull), &draw(&hull), s.object_size());
        println!(
            "| {name} | {} | {} | {:.4} | {:.4} | {:.4} | {:.2e} |",
            s.rest_hull.triangles.len(),
            coarse.triangles.len(),
            s.rest_hull.margin,
            coarse.margin,
            m.hit_miss_pct,
            m.depth_err_p99
        );
        assert!(m.both_hit > 1000, "{name}: on screen");
        assert!(m.hit_miss_pct <= 0.1, "{name}: hit/miss {}%", m.hit_miss_pct);
        assert!(m.depth_err_p99 <= 1e-3, "{name}: p99 {}", m.depth_err_p99);
    }
}

/// Every scene, main and stability, by its path under `scenes/`.
const ALL_SCENES: [&str; 17] = [
    "twisted_bar",
    "grabbed_sphere",
    "layered_stack",
    "pinched_torus",
    "lbs_chain",
    "ffd_box",
    "reentry",
    "foldover",
    "stability/abrupt_bend",
    "stability/bend_past_half_turn",
    "stability/bones_apart",
    "stability/elbow_150",
    "stability/grazing",
    "stability/large_grab",
    "stability/strong_twist",
    "stability/thin_feature",
    "stability/tight_lattice",
];

/// Renders `s` at its full pose through `chosen` and, as the plugin chose
/// them before, through the meshed hull's triangles `own` chosen at the same
/// pose; asserts the first is as accurate against `reference` as the second
/// (the goal's bounds, or the second's own figure where a scene is past
/// them); returns both figures.
fn drawn_as_before(
    label: &str,
    s: &PreparedScene,
    reference: &Frame,
    chosen: &DeformedHull,
    own: &DeformedHull,
) -> (ErrorMetrics, ErrorMetrics) {
    let render = |chosen: &DeformedHull| {
        let hull = chosen.redeform(&s.scene.deformations);
        let target = TraceTarget { hull: &hull, ..s.target() };
        Frame::render(&target, &s.scene.camera, SIZE, SIZE, Method::Nlst, &s.scene.trace)
    };
    let (frame, before) = (render(chosen), render(own));
    // Where a tracer met a fold-over (several rest points on the ray's way,
    // also in the creases of some valid scenes, inside the hull) it flags the
    // pixel instead of drawing it, and what either draws there is not
    // defined: pixels either flags are left out of both comparisons. Which
    // rays meet a fold depends on where they start (lbs_chain's meshed hull
    // at rest and decimated triangles flagged 26 and 14 pixels, 5 of them
    // the same; a fold off the surface that the rays no longer cross flags
    // none). The flags are not to grow past twice as many, or the goal's
    // 0.1% of the pixels.
    let (folds, folds_before) = (frame.summary().fold_overs, before.summary().fold_overs);
    let allowed = (2 * folds_before).max(frame.pixels.len() / 1000);
    assert!(folds <= allowed, "{label}: {folds} fold-overs flagged, {folds_before} before");
    let folded: Vec<bool> = frame
        .pixels
        .iter()
        .zip(&before.pixels)
        .map(|(a, b)| a.outcome == Outcome::FoldOver || b.outcome == Outcome::FoldOver)
        .collect();
    let unfolded = |frame: &Frame| {
        let mut image = frame.image();
        image.depth.iter_mut().zip(&folded).filter(|(_, f)| **f).for_each(|(d, _)| *d = f64::NAN);
        image
    };
    let reference_unfolded = unfolded(reference);
    let m = compare(&reference_unfolded, &unfolded(&frame), s.object_size());
    let mb = compare(&reference_unfolded, &unfolded(&before), s.object_size());
    assert!(m.hit_miss_pct <= mb.hit_miss_pct.max(0.1), "{label}: hit/miss {}%", m.hit_miss_pct);
    assert!(m.depth_err_p99 <= mb.depth_err_p99.max(1e-3), "{label}: p99 {}", m.depth_err_p99);
    let (exhausted, exhausted_before) = (frame.summary().budget_exhausted, before.summary().budget_exhausted);
    assert!(exhausted <= exhausted_before + 2, "{label}: {exhausted} exhausted ({exhausted_before} before)");
    (m, mb)
}

#[test]
fn the_fewest_triangles_for_any_pose_draw_what_the_meshed_hull_draws() {
    // As the plugin chooses an animated object's triangles: at its first pose
    // (here rest and half way), then deformed by the GPU to every later one
    // (here the full pose); and a settled object's, at its pose.
    // In brackets: through the meshed hull chosen at the same pose, and at the
    // full pose (the last not masked by fold-overs).
    println!("| scene | meshed | chosen for | at | triangles | hit/miss % (meshed) | depth p99 (meshed) |");
    let mut coarse_scenes = 0;
    for name in ALL_SCENES {
        let s = scene(name);
        let reference = s.render(Method::Reference, SIZE);
        let meshed = s.render(Method::Nlst, SIZE);
        let mm = compare(&reference.image(), &meshed.image(), s.object_size());
        let decimated = s.rest_hull.simplified(&s.sdf, &s.scene.hull);
        let settings = &s.scene.hull;
        for (chosen_for, at) in [(ChosenFor::AnyPose, 0.0), (ChosenFor::AnyPose, 0.5), (ChosenFor::ThisPose, 1.0)] {
            let pose = partial_pose(&s.scene.deformations, at);
            let chosen = DeformedHull::on_fewest(&s.rest_hull, Some(&decimated), &pose, settings, chosen_for);
            if !DeformedHull::tries_decimated(&pose, chosen_for) {
                // The plugin then leaves the decimated hull unbuilt.
                let without = DeformedHull::on_fewest(&s.rest_hull, None, &pose, settings, chosen_for);
                assert_eq!(without.triangles, chosen.triangles, "{name}: on_fewest read the decimated hull");
            }
            let own = DeformedHull::new(&s.rest_hull, &pose, settings);
            let coarse = chosen.triangles.len() != own.triangles.len();
            let skinned = pose.layers.iter().any(|l| matches!(l, Deformer::Skin(_)));
            assert!(
                !(coarse && skinned && chosen_for == ChosenFor::AnyPose),
                "{name}: a moving skin on decimated triangles"
            );
            if coarse {
                // Decimated triangles, held within every edge's bound.
                assert!(chosen.is_within_bound(), "{name}: {:?}", chosen.stats);
                assert_eq!(chosen.margin, decimated.margin);
                if chosen_for == ChosenFor::AnyPose {
                    let cap = settings.max_edge_cells * decimated.cell_size;
                    for t in &chosen.triangles {
                        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                            let l = chosen.rest[a as usize].distance(chosen.rest[b as usize]);
                            assert!(l <= cap * (1.0 + 1e-9), "{name}: a rest edge of {l}, past {cap}");
                        }
                    }
                }
                coarse_scenes += usize::from(at == 0.0);
            } else {
                // Not within the bound on the decimated hull: the meshed one's.
                assert_eq!(chosen.rest, own.rest, "{name}: the meshed hull's triangles");
            }
            let (m, mb) = drawn_as_before(&format!("{name} {chosen_for:?} at {at}"), &s, &reference, &chosen, &own);
            println!(
                "| {name} | {} | {chosen_for:?} | {at} | {}{} | {:.4} ({:.4}, {:.4}) | {:.2e} ({:.2e}, {:.2e}) |",
                s.hull.triangles.len(),
                chosen.triangles.len(),
                if coarse { "" } else { " (meshed)" },
                m.hit_miss_pct,
                mb.hit_miss_pct,
                mm.hit_miss_pct,
                m.depth_err_p99,
                mb.depth_err_p99,
                mm.depth_err_p99
            );
        }
    }
    // Most scenes take the decimated hull; the three skins do not.
    assert!(coarse_scenes >= 12, "{coarse_scenes} scenes on the decimated hull");
}

#[test]
fn triangles_chosen_before_a_brush_pulls_hold_it_anywhere_on_the_shape() {
    // An effector moved over the shape: each Kelvinlet's centre moved at
    // random, the triangles chosen at rest (as for an object spawned with its
    // brush at zero), then deformed by the GPU to the brush's full pull there.
    println!("| scene | centre moved by | triangles (meshed) | hit/miss % (meshed) | depth p99 (meshed) |");
    let mut rng = SmallRng::seed_from_u64(23);
    for name in ["grabbed_sphere", "pinched_torus", "layered_stack", "stability/large_grab"] {
        let base = scene(name);
        let decimated = base.rest_hull.simplified(&base.sdf, &base.scene.hull);
        let reach = base.object_size() * 0.25;
        for _ in 0..4 {
            let offset =
                DVec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
                    * reach;
            let mut moved = base.scene.clone();
            for layer in &mut moved.deformations.layers {
                if let Deformer::Kelvinlet(k) = layer {
                    k.center += offset;
                }
            }
            let s = moved.prepare().unwrap();
            let rest = partial_pose(&s.scene.deformations, 0.0);
            let chosen =
                DeformedHull::on_fewest(&s.rest_hull, Some(&decimated), &rest, &s.scene.hull, ChosenFor::AnyPose);
            let own = DeformedHull::new(&s.rest_hull, &rest, &s.scene.hull);
            assert!(chosen.triangles.len() < own.triangles.len(), "{name}: on the decimated hull");
            let reference = s.render(Method::Reference, SIZE);
            let (m, mb) = drawn_as_before(&format!("{name} moved by {offset:.2}"), &s, &reference, &chosen, &own);
            println!(
                "| {name} | {offset:.2} | {} ({}) | {:.4} ({:.4}) | {:.2e} ({:.2e}) |",
                chosen.triangles.len(),
                own.triangles.len(),
                m.hit_miss_pct,
                mb.hit_miss_pct,
                m.depth_err_p99,
                mb.depth_err_p99
            );
            assert!(m.both_hit > 1000, "{name}: on screen");
        }
    }
}

#[test]
fn a_weight_volume_is_the_fixed_part_of_its_stacks_encoding() {
    use nlst::deform::{LinearBlendSkin, SkinJoint, SkinWeights, TwistWarp, WeightVolume};
    use nlst::gpu::GpuStack;
    use std::sync::Arc;
    let joint = |x: f64| SkinJoint {
        head: nlst::glam::DVec3::X * x,
        tail: nlst::glam::DVec3::X * (x + 1.0),
        matrix: nlst::glam::DAffine3::IDENTITY,
    };
    let bones = LinearBlendSkin::from_bones(vec![joint(0.0), joint(1.0)], 0.5);
    let volume =
        Arc::new(WeightVolume::bake(nlst::glam::DVec3::splat(-0.5), nlst::glam::DVec3::new(2.5, 0.5, 0.5), 6, |x| {
            bones.bone_weights(x).into_iter().map(|(j, w, _)| (j as u32, w)).collect()
        }));
    let twist = Deformer::Twist(TwistWarp { origin: nlst::glam::DVec3::ZERO, axis: nlst::glam::DVec3::Y, rate: 0.5 });
    let stack = |v: Arc<WeightVolume>| {
        let skin =
            LinearBlendSkin { joints: vec![joint(0.0), joint(1.0)], support: 1.0, weights: SkinWeights::Volume(v) };
        DeformStack::new(vec![twist.clone(), Deformer::Skin(skin), twist.clone()])
    };
    let a = stack(volume.clone());
    let encoded = GpuStack::encode(&a);
    // One fixed span: the volume's entries, a joint and a weight per slot.
    assert_eq!(encoded.fixed.len(), 1);
    let (start, end) = encoded.fixed[0];
    let entries: Vec<f32> = volume.weights.iter().flatten().flat_map(|&(j, w)| [j as f32, w]).collect();
    assert_eq!(&encoded.floats[start as usize..end as usize], entries.as_slice());
    // The posed spans are the rest, in order: both twists and the joints.
    let posed = encoded.posed_spans();
    assert_eq!(posed.len(), 2, "{posed:?}");
    assert_eq!((posed[0].0, posed[0].1, posed[1].0, posed[1].1), (0, start, end, encoded.floats.len() as u32));
    // Without a volume nothing is fixed.
    let plain = GpuStack::encode(&DeformStack::new(vec![twist.clone()]));
    assert!(plain.fixed.is_empty());
    assert_eq!(plain.posed_spans(), vec![(0, plain.floats.len() as u32)]);
    // The same volume is kept; another one, even equal, is not.
    assert!(stack(volume.clone()).keeps_volumes_of(&a));
    assert!(!stack(Arc::new((*volume).clone())).keeps_volumes_of(&a));
    assert!(DeformStack::new(vec![twist]).keeps_volumes_of(&a), "no volume to keep");
}

#[test]
fn a_rebased_skin_keeps_its_moved_weight_volume_from_pose_to_pose() {
    // A shape far from its origin is traced in a space moved near it, its
    // layers with it: a skin's weight volume is then a moved copy. Moved
    // anew for each pose, the copy was a new volume every time: checked and
    // written whole. `moved_by_reusing` moves each volume once.
    use nlst::deform::{LinearBlendSkin, MovedVolumes, SkinWeights, WeightVolume};
    use nlst::glam::DVec3;
    use std::sync::Arc;
    let joint = chain_joint;
    let volume = chain_volume(6);
    let posed = |v: &Arc<WeightVolume>, turn: f64| {
        let skin = LinearBlendSkin {
            joints: vec![joint(0.0, 0.0), joint(1.0, turn)],
            support: 1.0,
            weights: SkinWeights::Volume(v.clone()),
        };
        DeformStack::new(vec![Deformer::Skin(skin)])
    };
    let by = DVec3::new(-4.0e5, 2.0, 1.0);
    let mut volumes = MovedVolumes::default();
    let first = posed(&volume, 0.1).moved_by_reusing(by, &mut volumes);
    // The same as moving it outright.
    assert_eq!(first, posed(&volume, 0.1).moved_by(by));
    // A new pose of the same volume keeps the moved one; `moved_by` does not.
    let second = posed(&volume, 0.4).moved_by_reusing(by, &mut volumes);
    assert_eq!(second, posed(&volume, 0.4).moved_by(by));
    assert!(second.keeps_volumes_of(&first));
    assert!(!posed(&volume, 0.4).moved_by(by).keeps_volumes_of(&first));
    // Another volume, even equal, or another offset: moved anew.
    let other = Arc::new((*volume).clone());
    let third = posed(&other, 0.4).moved_by_reusing(by, &mut volumes);
    assert!(!third.keeps_volumes_of(&second));
    assert!(posed(&other, 0.7).moved_by_reusing(by, &mut volumes).keeps_volumes_of(&third));
    let elsewhere = posed(&other, 0.7).moved_by_reusing(by * 2.0, &mut volumes);
    assert!(!elsewhere.keeps_volumes_of(&third));
    assert_eq!(elsewhere, posed(&other, 0.7).moved_by(by * 2.0));
    // It holds the last stack's volumes alone: a stack without one empties it.
    DeformStack::default().moved_by_reusing(by * 2.0, &mut volumes);
    assert!(!posed(&other, 0.7).moved_by_reusing(by * 2.0, &mut volumes).keeps_volumes_of(&elsewhere));
}

#[test]
fn a_new_pose_is_encoded_in_place_but_for_its_weight_volume() {
    // `GpuStack::repose` writes a new pose over an encoding of the same
    // weight volumes: every float but the volumes' entries, which it leaves
    // (a glTF character's are hundreds of kilobytes, encoded and allocated
    // again at every pose before).
    use nlst::deform::{LinearBlendSkin, SkinWeights, TwistWarp, WeightVolume};
    use nlst::glam::DVec3;
    use nlst::gpu::GpuStack;
    use std::sync::Arc;
    let joint = chain_joint;
    let bake = chain_volume;
    let volume = bake(6);
    let stack = |v: &Arc<WeightVolume>, turn: f64, rate: f64| {
        let twist = Deformer::Twist(TwistWarp { origin: DVec3::ZERO, axis: DVec3::Y, rate });
        let skin = LinearBlendSkin {
            joints: vec![joint(0.0, 0.0), joint(1.0, turn)],
            support: 1.0,
            weights: SkinWeights::Volume(v.clone()),
        };
        DeformStack::new(vec![twist.clone(), Deformer::Skin(skin), twist])
    };
    let mut encoded = GpuStack::encode(&stack(&volume, 0.1, 0.5));
    let (start, end) = encoded.fixed[0];
    // Marked, to show the entries are not written.
    encoded.floats[start as usize..end as usize].fill(-7.0);
    let pose = stack(&volume, 0.6, 0.8);
    assert!(encoded.repose(&pose));
    let fresh = GpuStack::encode(&pose);
    let (s, e) = (start as usize, end as usize);
    assert_eq!(encoded.headers, fresh.headers);
    assert_eq!(encoded.fixed, fresh.fixed);
    assert_eq!(encoded.floats[..s], fresh.floats[..s], "the first twist and the joints");
    assert_eq!(encoded.floats[e..], fresh.floats[e..], "the twist after the skin");
    assert!(encoded.floats[s..e].iter().all(|&f| f == -7.0), "the entries are left as they were");
    assert_ne!(encoded.floats[..s], GpuStack::encode(&stack(&volume, 0.1, 0.5)).floats[..s], "the pose changed them");
    // Another layout: refused, nothing written.
    let before = encoded.clone();
    assert!(!encoded.repose(&stack(&bake(9), 0.6, 0.8)), "a volume of another grid");
    let mut fewer = stack(&volume, 0.6, 0.8);
    fewer.layers.pop();
    assert!(!encoded.repose(&fewer), "a layer fewer");
    assert_eq!(encoded, before);
}

/// Joint `x` of a chain of unit bones along x, turned `turn` about z.
fn chain_joint(x: f64, turn: f64) -> nlst::deform::SkinJoint {
    nlst::deform::SkinJoint {
        head: nlst::glam::DVec3::X * x,
        tail: nlst::glam::DVec3::X * (x + 1.0),
        matrix: nlst::glam::DAffine3::from_rotation_z(turn),
    }
}

/// The two-bone chain's bone weights baked into a volume of `resolution`.
fn chain_volume(resolution: u32) -> std::sync::Arc<nlst::deform::WeightVolume> {
    use nlst::glam::DVec3;
    let bones = nlst::deform::LinearBlendSkin::from_bones(vec![chain_joint(0.0, 0.0), chain_joint(1.0, 0.0)], 0.5);
    std::sync::Arc::new(nlst::deform::WeightVolume::bake(
        DVec3::splat(-0.5),
        DVec3::new(2.5, 0.5, 0.5),
        resolution,
        |x| bones.bone_weights(x).into_iter().map(|(j, w, _)| (j as u32, w)).collect(),
    ))
}
