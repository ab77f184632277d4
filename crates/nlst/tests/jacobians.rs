//! Every deformation's Jacobian against central finite differences, in f64, at
//! 1,000 random points: relative error below 1e-4.

use glam::{DAffine3, DMat3, DQuat, DVec3, UVec3};
use nlst::deform::*;
use nlst::math::frobenius;
use nlst::trace::{Outcome, entry_start};
#[path = "common/random_lattice.rs"]
mod random_lattice;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use random_lattice::random_lattice;

const POINTS: usize = 1000;
const H: f64 = 1e-6;

fn finite_difference(d: &impl Deformation, x: DVec3) -> DMat3 {
    let col = |e: DVec3| (d.apply(x + e * H) - d.apply(x - e * H)) / (2.0 * H);
    DMat3::from_cols(col(DVec3::X), col(DVec3::Y), col(DVec3::Z))
}

/// Checks `d` at random points of the box `center ± half`; returns the worst error.
fn check(name: &str, d: &impl Deformation, center: DVec3, half: f64) -> f64 {
    let mut rng = SmallRng::seed_from_u64(7);
    let mut worst: f64 = 0.0;
    for _ in 0..POINTS {
        let x = center
            + DVec3::new(rng.random_range(-half..half), rng.random_range(-half..half), rng.random_range(-half..half));
        let (p, j) = d.apply_with_jacobian(x);
        assert!((p - d.apply(x)).length() < 1e-12, "{name}: apply and apply_with_jacobian disagree at {x}");
        let fd = finite_difference(d, x);
        let err = frobenius(&(j - fd)) / frobenius(&fd).max(1e-12);
        assert!(err < 1e-4, "{name}: Jacobian relative error {err:.3e} at {x}\nanalytic {j}\nfinite difference {fd}");
        worst = worst.max(err);
    }
    worst
}

fn kelvinlets() -> Vec<(String, Kelvinlet)> {
    let c = DVec3::new(0.1, 0.3, -0.2);
    let mut out = Vec::new();
    for falloff in [KelvinletFalloff::Single, KelvinletFalloff::BiScale, KelvinletFalloff::TriScale] {
        let brushes = [
            ("grab", Kelvinlet::grab(c, 0.5, DVec3::new(0.4, 0.3, -0.2))),
            ("twist", Kelvinlet::twist(c, 0.5, DVec3::new(0.2, 0.6, 0.1))),
            ("scale", Kelvinlet::scale(c, 0.5, 0.3)),
            ("pinch", Kelvinlet::pinch(c, 0.5, DVec3::new(1.0, 1.0, 0.0), -0.4)),
        ];
        for (name, k) in brushes {
            out.push((format!("{name} {falloff:?}"), k.clone().with_falloff(falloff)));
            out.push((format!("{name} {falloff:?} in 4 steps"), k.with_falloff(falloff).with_steps(4)));
        }
    }
    out
}

#[test]
fn kelvinlet_jacobians() {
    for (name, k) in kelvinlets() {
        k.validate("k").unwrap();
        check(&name, &k, DVec3::ZERO, 1.5);
    }
}

fn skin() -> LinearBlendSkin {
    let r = |axis: DVec3, deg: f64| DQuat::from_axis_angle(axis.normalize(), deg.to_radians());
    LinearBlendSkin::from_bones(
        vec![
            SkinJoint { head: DVec3::new(-1.0, 0.0, 0.0), tail: DVec3::ZERO, matrix: DAffine3::IDENTITY },
            SkinJoint {
                head: DVec3::ZERO,
                tail: DVec3::new(1.0, 0.0, 0.0),
                matrix: rotation_about(DVec3::ZERO, r(DVec3::Z, 70.0), DVec3::ZERO),
            },
            SkinJoint {
                head: DVec3::new(1.0, 0.0, 0.0),
                tail: DVec3::new(1.0, 1.0, 0.0),
                matrix: rotation_about(DVec3::X, r(DVec3::new(1.0, 1.0, 0.0), 40.0), DVec3::new(0.0, 0.2, 0.1)),
            },
            // A point joint with a scaling matrix.
            SkinJoint {
                head: DVec3::new(0.0, 1.0, 0.5),
                tail: DVec3::new(0.0, 1.0, 0.5),
                matrix: DAffine3::from_scale(DVec3::splat(1.2)),
            },
        ],
        0.7,
    )
}

/// The same skeleton with its bone weights baked into a volume.
fn volume_skin() -> LinearBlendSkin {
    let bones = skin();
    let volume = WeightVolume::bake(DVec3::new(-1.6, -1.1, -1.1), DVec3::new(1.6, 1.6, 1.1), 23, |x| {
        bones.bone_weights(x).into_iter().map(|(j, w, _)| (j as u32, w)).collect()
    });
    LinearBlendSkin { weights: SkinWeights::Volume(std::sync::Arc::new(volume)), ..bones }
}

#[test]
fn skinning_jacobian_with_weight_gradients() {
    let s = skin();
    s.validate("skin").unwrap();
    check("skin", &s, DVec3::new(0.0, 0.3, 0.0), 1.5);
    // The weights are a partition of unity wherever any bone reaches.
    let mut rng = SmallRng::seed_from_u64(3);
    for _ in 0..200 {
        let x = DVec3::new(rng.random_range(-1.5..1.5), rng.random_range(-1.0..1.5), rng.random_range(-1.0..1.0));
        let w = s.weights(x);
        let sum: f64 = w.iter().map(|(_, w, _)| w).sum();
        let grad: DVec3 = w.iter().map(|(_, _, g)| *g).sum();
        assert!((sum - 1.0).abs() < 1e-12 && grad.length() < 1e-9, "at {x}: Σw = {sum}, Σ∇w = {grad}");
    }
}

#[test]
fn skinning_jacobian_with_baked_weight_volume() {
    let s = volume_skin();
    s.validate("skin").unwrap();
    let SkinWeights::Volume(v) = &s.weights else { unreachable!() };
    // The B-spline field is C¹ inside the box: test points everywhere but on
    // its faces (outside, the weights are constant along the clamped axes).
    let mut rng = SmallRng::seed_from_u64(5);
    let mut tested = 0;
    let mut worst: f64 = 0.0;
    while tested < POINTS {
        let x = DVec3::new(rng.random_range(-2.0..2.0), rng.random_range(-1.5..2.0), rng.random_range(-1.5..1.5));
        let q = (x - v.min) / v.cell;
        let hi = UVec3::from_array(v.dims).as_dvec3() - 1.0;
        if q.abs().min_element() < 1e-4 || (q - hi).abs().min_element() < 1e-4 {
            continue;
        }
        tested += 1;
        let (p, j) = s.apply_with_jacobian(x);
        assert!((p - s.apply(x)).length() < 1e-12);
        let fd = finite_difference(&s, x);
        let err = frobenius(&(j - fd)) / frobenius(&fd).max(1e-12);
        assert!(err < 1e-4, "volume skin: Jacobian relative error {err:.3e} at {x}\nanalytic {j}\nfd {fd}");
        worst = worst.max(err);
        let w = s.weights(x);
        let sum: f64 = w.iter().map(|(_, w, _)| w).sum();
        let grad: DVec3 = w.iter().map(|(_, _, g)| *g).sum();
        assert!((sum - 1.0).abs() < 1e-6 && grad.length() < 1e-5, "at {x}: Σw = {sum}, Σ∇w = {grad}");
        assert!(w.len() <= 27 * VOLUME_JOINTS);
    }
    println!("volume skin: worst Jacobian error {worst:.2e} over {tested} points");
    // The bake follows the bone weights it was baked from, up to the
    // interpolation error of its cells (0.145 here).
    let bones = skin();
    let mut sum = 0.0;
    for _ in 0..500 {
        let x = DVec3::new(rng.random_range(-1.0..1.0), rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3));
        let e = (s.apply(x) - bones.apply(x)).length();
        assert!(e < 0.1, "at {x}: {e}");
        sum += e;
    }
    assert!(sum / 500.0 < 0.02, "mean difference {}", sum / 500.0);
}

#[test]
fn mesh_weights_bake_into_a_volume() {
    // A bar of vertices along x, weighted to joint 0 on the left and 1 on the right.
    let mut positions = Vec::new();
    let mut joints = Vec::new();
    let mut weights = Vec::new();
    for i in 0..41 {
        for (y, z) in [(-0.2, -0.2), (0.2, -0.2), (-0.2, 0.2), (0.2, 0.2)] {
            let x = -1.0 + i as f64 * 0.05;
            let w1 = ((x + 0.3) / 0.6).clamp(0.0, 1.0) as f32;
            positions.push(DVec3::new(x, y, z));
            joints.push([0, 1, 0, 0]);
            weights.push([1.0 - w1, w1, 0.0, 0.0]);
        }
    }
    let v = WeightVolume::from_mesh(&positions, &joints, &weights, 24, 0.3).unwrap();
    v.validate("v", 2).unwrap();
    let at = |x: f64, j: usize| v.weights_at(DVec3::new(x, 0.0, 0.0)).iter().find(|e| e.0 == j).map_or(0.0, |e| e.1);
    assert!(at(-0.9, 0) > 0.99 && at(0.9, 1) > 0.99);
    assert!((at(0.0, 0) - 0.5).abs() < 0.1 && (at(0.0, 1) - 0.5).abs() < 0.1);
    assert!(WeightVolume::from_mesh(&positions, &joints[1..], &weights, 24, 0.3).is_none());
    // A volume naming a joint the skeleton lacks is refused, with its path.
    let e = v.validate("deformations[0].Skin.weights.Volume", 1).unwrap_err();
    assert!(e.path.starts_with("deformations[0].Skin.weights.Volume.weights["), "{e}");
}

fn lattice() -> FfdLattice {
    random_lattice(DVec3::splat(-1.0), DVec3::new(1.0, 1.5, 1.0), UVec3::new(3, 4, 2), 0.2, 11)
}

#[test]
fn lattice_jacobian_inside_and_outside() {
    let l = lattice();
    l.validate("lattice").unwrap();
    // Inside the box, and well outside it (clamped coordinates).
    check("lattice inside", &l, DVec3::new(0.0, 0.25, 0.0), 0.95);
    check("lattice outside", &l, DVec3::new(3.0, 0.25, 0.0), 0.9);
}

#[test]
fn lattice_with_no_moves_is_the_identity() {
    let l = FfdLattice::new(DVec3::splat(-1.0), DVec3::ONE, UVec3::splat(4));
    let x = DVec3::new(0.3, -0.7, 0.2);
    let (p, j) = l.apply_with_jacobian(x);
    assert!((p - x).length() < 1e-15 && frobenius(&(j - DMat3::IDENTITY)) < 1e-15);
}

fn twist() -> TwistWarp {
    TwistWarp { origin: DVec3::new(0.1, 0.0, 0.2), axis: DVec3::new(0.2, 1.0, 0.1), rate: 1.7 }
}

fn bend() -> BendWarp {
    BendWarp {
        origin: DVec3::new(0.0, -0.5, 0.0),
        axis: DVec3::Y,
        toward: DVec3::new(1.0, 0.2, 0.0),
        curvature: 0.6,
        region: None,
    }
}

#[test]
fn warp_jacobians_and_closed_forms() {
    check("twist", &twist(), DVec3::ZERO, 1.5);
    check("bend", &bend(), DVec3::ZERO, 1.5);
    let region = Some(BendRegion { start: -0.2, end: 0.5, ramp: 0.3 });
    check("bend with a region", &BendWarp { region, curvature: 2.0, ..bend() }, DVec3::ZERO, 1.5);
    let flat = BendWarp { curvature: 0.0, ..bend() };
    check("bend with zero curvature", &flat, DVec3::ZERO, 1.0);
    let x = DVec3::new(0.3, 0.8, -0.4);
    assert!((flat.apply(x) - x).length() < 1e-15);
    // det J = 1 for the twist and 1 − κx for the bend.
    assert!((twist().jacobian(x).determinant() - 1.0).abs() < 1e-12);
    let b = BendWarp { origin: DVec3::ZERO, axis: DVec3::Y, toward: DVec3::X, curvature: 0.6, region: None };
    assert!((b.jacobian(x).determinant() - (1.0 - 0.6 * x.x)).abs() < 1e-12);
}

#[test]
fn stack_jacobian_is_the_chain_rule() {
    let layers = vec![
        Deformer::Twist(twist()),
        Deformer::Kelvinlet(
            Kelvinlet::grab(DVec3::new(0.0, 1.0, 0.0), 0.6, DVec3::new(0.3, 0.2, 0.0))
                .with_falloff(KelvinletFalloff::BiScale),
        ),
        Deformer::Lattice(lattice()),
        Deformer::Bend(bend()),
        Deformer::Affine(DAffine3::from_scale_rotation_translation(
            DVec3::new(1.5, 0.8, 1.1),
            DQuat::from_rotation_y(0.4),
            DVec3::new(0.3, -1.0, 2.0),
        )),
        Deformer::Skin(skin()),
        Deformer::Skin(volume_skin()),
    ];
    let stack = DeformStack::new(layers.clone());
    stack.validate().unwrap();
    check("five-layer stack", &stack, DVec3::new(0.0, 0.3, 0.0), 1.2);
    // Layer order matters, and the reversed stack is still differentiated right.
    let reversed = DeformStack::new(layers.into_iter().rev().collect());
    check("reversed stack", &reversed, DVec3::new(0.0, 0.3, 0.0), 1.2);
    let x = DVec3::new(0.2, 0.4, 0.1);
    assert!((stack.apply(x) - reversed.apply(x)).length() > 1e-3);
}

#[test]
fn newton_inverts_a_stack_and_reports_fold_over() {
    let stack = DeformStack::new(vec![Deformer::Twist(twist()), Deformer::Bend(bend())]);
    let x = DVec3::new(0.3, 0.5, -0.2);
    let target = stack.apply(x);
    let mut evals = 0;
    let y = invert(&stack, target, DVec3::ZERO, &InverseSettings::default(), &mut evals).unwrap();
    assert!((stack.apply(y) - target).length() < 1e-9 && evals > 0);
    // The Jacobian Newton hands on (NLST's first sphere step takes it) is
    // the one at the answer, with no evaluation more than `invert` makes.
    let mut with_j = 0;
    let (z, j) = invert_with_jacobian(&stack, target, DVec3::ZERO, &InverseSettings::default(), &mut with_j);
    assert_eq!((z.unwrap(), with_j), (y, evals));
    assert_eq!(j, Some(stack.jacobian(y)));
    // Also where it stops short (one iteration from far off), at its last
    // iterate, and along a continuation.
    let one = InverseSettings { max_iterations: 1, ..Default::default() };
    let (r, j) = invert_with_jacobian(&stack, target, DVec3::new(2.0, -1.0, 0.5), &one, &mut with_j);
    let Err(InverseError::NotConverged { last, .. }) = r else { panic!("one step from far off converged: {r:?}") };
    assert_eq!(j, Some(stack.jacobian(last)));
    let (end, j) = invert_along_with_jacobian(
        &stack,
        stack.apply(DVec3::ZERO),
        DVec3::ZERO,
        target,
        8,
        &InverseSettings::default(),
        &mut with_j,
    )
    .unwrap();
    assert!((stack.apply(end) - target).length() < 1e-9 && j == stack.jacobian(end));
    // Past the centre of curvature the bend folds: Newton says so instead of looping.
    let folding = BendWarp { origin: DVec3::ZERO, axis: DVec3::Y, toward: DVec3::X, curvature: 2.0, region: None };
    let mut evals = 0;
    let r =
        invert(&folding, DVec3::new(0.9, 0.1, 0.0), DVec3::new(0.5, 0.0, 0.0), &InverseSettings::default(), &mut evals);
    assert!(matches!(r, Err(InverseError::Folded) | Err(InverseError::NotConverged { .. })), "{r:?}");
    assert!(evals <= 32 * 8 + 1);
    assert!(is_folded(&folding.jacobian(DVec3::new(0.6, 0.0, 0.0)), DEFAULT_FOLD_DET));
}

/// NLST's start at an entry (docs/method.md section 5): one evaluation of
/// `D` at the hull's rest point and one Newton step from it, not evaluated
/// again, so its error is second order in the rest point's; the step cut to
/// its limit; fold-overs and non-finite points flagged.
#[test]
fn the_entry_start_is_one_newton_step_from_the_hulls_rest_point() {
    let stack = DeformStack::new(vec![Deformer::Twist(twist()), Deformer::Bend(bend())]);
    let x = DVec3::new(0.3, 0.5, -0.2);
    let goal = stack.apply(x);
    let off = DVec3::new(2.0, -1.0, 1.0);
    let start = |guess: DVec3, max_step: f64| {
        let mut evals = 0;
        let (start, j) = entry_start(&stack, goal, guess, max_step, DEFAULT_FOLD_DET, &mut evals).unwrap();
        assert_eq!((evals, j), (1, stack.jacobian(guess)), "one evaluation, J at the rest point");
        start
    };
    let error = |e: f64| (start(x + off * e, 1.0) - x).length();
    let (e1, e2) = (error(1e-3), error(2e-3));
    let before = (off * 1e-3).length();
    assert!(e1 < 1e-2 * before, "one Newton step: {before} -> {e1}");
    assert!((3.5..4.5).contains(&(e2 / e1)), "second order: twice the guess's error, {} times the start's", e2 / e1);
    // Cut to its limit, along the Newton step.
    let guess = x + off * 1e-2;
    let full = start(guess, 1.0) - guess;
    let cut = start(guess, 0.5 * full.length()) - guess;
    assert!((cut - 0.5 * full).length() < 1e-12 * full.length(), "{cut} against half of {full}");
    // Past the bend's centre of curvature J folds; a NaN guess fails.
    let folding = BendWarp { origin: DVec3::ZERO, axis: DVec3::Y, toward: DVec3::X, curvature: 2.0, region: None };
    let mut evals = 0;
    let folded = DVec3::new(0.6, 0.0, 0.0);
    assert_eq!(entry_start(&folding, DVec3::ZERO, folded, 1.0, DEFAULT_FOLD_DET, &mut evals), Err(Outcome::FoldOver));
    assert_eq!(entry_start(&stack, goal, DVec3::NAN, 1.0, DEFAULT_FOLD_DET, &mut evals), Err(Outcome::Failed));
}

/// A deformation moved with its shape (a rebased object, docs/design.md
/// "Rebased objects") is the same map of the moved space: `D′(x + v) =
/// D(x) + v` and `J′(x + v) = J(x)`, for every kind of layer. A skin is that
/// where its weights sum to one: bone weights do to f64's precision, a baked
/// volume's to f32's (its vertices' weights are stored in f32), and there
/// `D′(x + v) = D(x) + v·Σw(x)`, checked as such.
#[test]
fn every_layer_moved_with_its_shape_is_the_same_deformation_there() {
    let mut layers: Vec<(String, Deformer)> =
        kelvinlets().into_iter().map(|(name, k)| (name, Deformer::Kelvinlet(k))).collect();
    layers.push(("skin".into(), Deformer::Skin(skin())));
    layers.push(("lattice".into(), Deformer::Lattice(lattice())));
    layers.push(("twist".into(), Deformer::Twist(twist())));
    let region = Some(BendRegion { start: -0.2, end: 0.5, ramp: 0.3 });
    layers.push(("bend".into(), Deformer::Bend(BendWarp { region, ..bend() })));
    let affine = DAffine3::from_scale_rotation_translation(
        DVec3::new(1.2, 0.9, 1.1),
        DQuat::from_axis_angle(DVec3::new(0.3, 1.0, 0.2).normalize(), 0.7),
        DVec3::new(0.2, -0.1, 0.4),
    );
    layers.push(("affine".into(), Deformer::Affine(affine)));
    let stack = DeformStack::new(layers.iter().map(|(_, l)| l.clone()).collect());
    let v = DVec3::new(4096.0, -2048.0, 1024.5);
    let mut rng = SmallRng::seed_from_u64(12);
    let baked = volume_skin();
    let moved = Deformer::Skin(baked.clone()).moved_by(v);
    let mut off_one = 0.0f64;
    for _ in 0..200 {
        let x = DVec3::new(rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5));
        let sum: f64 = baked.weights(x).iter().map(|w| w.1).sum();
        off_one = off_one.max((sum - 1.0).abs());
        let (p, j) = baked.apply_with_jacobian(x);
        let (q, k) = moved.apply_with_jacobian(x + v);
        assert!((q - v * sum - p).length() <= 1e-9 * v.length(), "skin with a weight volume at {x}");
        let grad: DVec3 = baked.weights(x).iter().map(|w| w.2).sum();
        let expected = j + DMat3::from_cols(v * grad.x, v * grad.y, v * grad.z);
        assert!(frobenius(&(k - expected)) <= 1e-9 * frobenius(&expected).max(1.0), "skin with a weight volume at {x}");
    }
    assert!(off_one < 1e-6, "a baked volume's weights sum to one within f32: {off_one}");
    for (name, d) in
        layers.iter().map(|(n, l)| (n.as_str(), DeformStack::new(vec![l.clone()]))).chain([("the stack", stack)])
    {
        let moved = d.moved_by(v);
        for _ in 0..200 {
            let x = DVec3::new(rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5));
            let (p, j) = d.apply_with_jacobian(x);
            let (q, k) = moved.apply_with_jacobian(x + v);
            assert!((q - v - p).length() <= 1e-9 * v.length(), "{name} at {x}: {} against {p}", q - v);
            assert!(frobenius(&(k - j)) <= 1e-9 * frobenius(&j).max(1.0), "{name} at {x}: J {k} against {j}");
        }
        // Moving it back is the original.
        let back = moved.moved_by(-v);
        let x = DVec3::new(0.3, -0.2, 0.5);
        assert!((back.apply_with_jacobian(x).0 - d.apply_with_jacobian(x).0).length() <= 1e-9 * v.length(), "{name}");
    }
}
