//! `Deformer::image_bound` and `DeformStack::image_bound` against the
//! deformation itself: every point of a box, its corners, faces and inside,
//! lands in the bound, for every kind of layer with strong parameters, and
//! each layer's bound is not much larger than the image it holds.

use glam::{DAffine3, DQuat, DVec3, UVec3};
use nlst::deform::*;
use nlst::math::Aabb;
#[path = "common/random_lattice.rs"]
mod random_lattice;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use random_lattice::random_lattice;

const POINTS: usize = 4000;

/// The box the tests deform: off the origin, not a cube.
fn rest_box() -> Aabb {
    let (c, h) = (DVec3::new(0.1, 0.2, -0.1), DVec3::new(0.8, 1.0, 0.6));
    Aabb { min: c - h, max: c + h }
}

/// Points of `b`: its corners, then random points of which a third lie on a face.
fn points_of(b: &Aabb) -> Vec<DVec3> {
    let mut rng = SmallRng::seed_from_u64(17);
    let mut out = b.corners().to_vec();
    for i in 0..POINTS {
        let mut x = DVec3::new(
            rng.random_range(b.min.x..=b.max.x),
            rng.random_range(b.min.y..=b.max.y),
            rng.random_range(b.min.z..=b.max.z),
        );
        if i % 3 == 0 {
            let axis = rng.random_range(0..3);
            x[axis] = if rng.random_bool(0.5) { b.min[axis] } else { b.max[axis] };
        }
        out.push(x);
    }
    out
}

/// Checks that `bound` holds `d`'s image of every point of `rest`; returns
/// (the bound's diagonal over the image's, how many images left `rest`).
fn check(name: &str, d: &impl Deformation, bound: Aabb, rest: &Aabb) -> (f64, usize) {
    assert!(bound.is_bounded(), "{name}: a bound for finite parameters, got {bound:?}");
    let tolerance = 1e-9 * bound.diagonal();
    let images: Vec<DVec3> = points_of(rest).into_iter().map(|x| d.apply(x)).collect();
    for p in &images {
        let inside = p.cmpge(bound.min - tolerance).all() && p.cmple(bound.max + tolerance).all();
        assert!(inside, "{name}: image {p} outside the bound {bound:?}");
    }
    let left = images.iter().filter(|p| p.cmplt(rest.min).any() || p.cmpgt(rest.max).any()).count();
    (bound.diagonal() / Aabb::from_points(images.iter().copied()).diagonal(), left)
}

fn layers() -> Vec<(String, Deformer)> {
    // The brushes' centre on the box's +x face, where what they move most
    // leaves the box.
    let c = DVec3::new(0.9, 0.5, 0.0);
    let mut out = Vec::new();
    for falloff in [KelvinletFalloff::Single, KelvinletFalloff::BiScale, KelvinletFalloff::TriScale] {
        for steps in [1, 5] {
            let brushes = [
                ("grab", Kelvinlet::grab(c, 0.3, DVec3::new(0.6, -0.4, 0.5))),
                ("twist", Kelvinlet::twist(c, 0.4, DVec3::new(0.3, 1.2, -0.4))),
                ("scale", Kelvinlet::scale(c, 0.4, 0.8)),
                ("pinch", Kelvinlet::pinch(c, 0.4, DVec3::new(1.0, 1.0, 0.0), -0.6)),
            ];
            for (brush, k) in brushes {
                let k = k.with_falloff(falloff).with_steps(steps);
                out.push((format!("{brush} {falloff:?} in {steps}"), Deformer::Kelvinlet(k)));
            }
        }
    }
    let axis = DVec3::new(0.3, 1.0, 0.2);
    out.push(("twist".into(), Deformer::Twist(TwistWarp { origin: DVec3::new(0.1, 0.0, 0.2), axis, rate: 2.5 })));
    let bend = |curvature, region| BendWarp {
        origin: DVec3::new(-0.1, -0.6, 0.05),
        axis,
        toward: DVec3::new(1.0, 0.0, 0.3),
        curvature,
        region,
    };
    out.push(("bend".into(), Deformer::Bend(bend(1.4, None))));
    out.push(("bend backward".into(), Deformer::Bend(bend(-2.0, None))));
    let region = BendRegion { start: 0.3, end: 0.9, ramp: 0.2 };
    out.push(("bend of a region past a half turn".into(), Deformer::Bend(bend(6.0, Some(region)))));
    // A lattice around part of the box only: beyond it the basis continues.
    let lattice = random_lattice(DVec3::new(-0.5, -0.4, -0.5), DVec3::new(0.6, 0.9, 0.3), UVec3::new(3, 4, 2), 0.3, 5);
    out.push(("lattice partly around the box".into(), Deformer::Lattice(lattice.clone())));
    let around = FfdLattice { min: DVec3::splat(-1.5), max: DVec3::splat(1.5), ..lattice };
    out.push(("lattice around the box".into(), Deformer::Lattice(around)));
    // Only an inner point moved: the box's image leaves it there alone.
    let mut inner = FfdLattice::new(DVec3::splat(-1.0), DVec3::splat(1.0), UVec3::new(3, 3, 4));
    inner.displace(UVec3::new(1, 1, 2), DVec3::new(1.5, -0.8, 0.0));
    out.push(("lattice with an inner point moved".into(), Deformer::Lattice(inner)));
    let skin = arm();
    let bake = skin.clone();
    let volume = WeightVolume::bake(DVec3::new(-1.0, -1.0, -0.8), DVec3::new(1.0, 1.4, 0.6), 12, |x| {
        bake.bone_weights(x).into_iter().map(|(j, w, _)| (j as u32, w)).collect()
    });
    let volume_skin = LinearBlendSkin { weights: SkinWeights::Volume(std::sync::Arc::new(volume)), ..skin.clone() };
    out.push(("skin".into(), Deformer::Skin(skin)));
    out.push(("skin with a weight volume".into(), Deformer::Skin(volume_skin)));
    let turn = DQuat::from_euler(glam::EulerRot::XYZ, 0.4, -0.7, 1.1);
    let affine = DAffine3::from_scale_rotation_translation(DVec3::new(1.3, 0.6, 2.0), turn, DVec3::new(0.2, -3.0, 1.0));
    out.push(("affine".into(), Deformer::Affine(affine)));
    out
}

/// Two bones, the second bent 80 degrees at the elbow and the first
/// lifted, bone weights from their segments.
fn arm() -> LinearBlendSkin {
    let elbow = DVec3::new(0.0, 0.3, 0.0);
    let lift = rotation_about(DVec3::ZERO, DQuat::from_rotation_z(0.3), DVec3::new(0.0, 0.1, 0.0));
    let bend = lift * rotation_about(elbow, DQuat::from_rotation_x(80f64.to_radians()), DVec3::ZERO);
    LinearBlendSkin::from_bones(
        vec![
            SkinJoint { head: DVec3::new(0.0, -0.8, 0.0), tail: elbow, matrix: lift },
            SkinJoint { head: elbow, tail: DVec3::new(0.0, 1.2, 0.0), matrix: bend },
        ],
        0.6,
    )
}

#[test]
fn every_layer_maps_a_box_into_its_bound() {
    let rest = rest_box();
    for (name, layer) in layers() {
        layer.validate("layer").unwrap_or_else(|e| panic!("{name}: {e}"));
        let (looseness, left) = check(&name, &layer, layer.image_bound(&rest), &rest);
        println!(
            "{name}: bound {looseness:.2} times the image's diagonal; {left} of {} images beyond the box",
            POINTS + 8
        );
        // The test is not vacuous: the layer moves points out of the box.
        assert!(left > 0, "{name}: nothing left the rest box");
        // Loosest: a multi-scale grab, whose terms are bounded one by one
        // though they cancel (5.6 times at three scales).
        assert!(looseness < 6.5, "{name}: the bound is {looseness:.2} times the image's diagonal");
    }
}

#[test]
fn a_stack_maps_a_box_into_the_bound_of_its_layers_in_turn() {
    let rest = rest_box();
    let all = layers();
    let pick = |names: &[&str]| -> DeformStack {
        DeformStack::new(names.iter().map(|n| all.iter().find(|(m, _)| m == n).unwrap().1.clone()).collect())
    };
    for names in [
        &["skin", "grab Single in 1", "lattice partly around the box"][..],
        &["twist", "bend", "pinch TriScale in 5", "affine"],
        &["lattice around the box", "skin with a weight volume", "scale BiScale in 1"],
    ] {
        let stack = pick(names);
        // Each layer bounds the box the one before gave, so the looseness
        // compounds (up to 23 times here): the bound holds, that is all.
        let (looseness, _) = check(&format!("{names:?}"), &stack, stack.image_bound(&rest), &rest);
        println!("{names:?}: bound {looseness:.2} times the image's diagonal");
    }
}

#[test]
fn a_bound_of_nothing_or_of_unbounded_input_is_safe() {
    let grab = Deformer::Kelvinlet(Kelvinlet::grab(DVec3::ZERO, 0.5, DVec3::X));
    assert!(grab.image_bound(&Aabb::EMPTY).is_empty());
    let nan = Aabb { min: DVec3::splat(f64::NAN), max: DVec3::ONE };
    assert_eq!(grab.image_bound(&nan), Aabb::EVERYTHING);
    assert_eq!(grab.image_bound(&Aabb::EVERYTHING), Aabb::EVERYTHING);
    // Parameters that give no finite bound: no culling rather than a wrong one.
    let wild = Deformer::Affine(DAffine3::from_translation(DVec3::splat(f64::INFINITY)));
    assert_eq!(wild.image_bound(&rest_box()), Aabb::EVERYTHING);
    // An empty stack's bound is the box itself.
    assert_eq!(DeformStack::default().image_bound(&rest_box()), rest_box());
}
