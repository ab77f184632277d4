//! Every deformer audited for jumps in its Jacobian (docs/method.md, "C¹
//! deformers"): NLST's error control cannot step across a jump in `J`, so
//! each kind must keep `J` continuous everywhere a hull can reach, outside
//! lattice and weight boxes and between out-of-reach bones included.
//!
//! The measure: along random lines through the region, the largest change of
//! `J` between neighbouring samples, at a spacing and at a tenth of it. Where
//! `J` is continuous (and piecewise smooth) the change shrinks with the
//! spacing, about tenfold; across a jump it stays the size of the jump.

use glam::{DAffine3, DMat3, DQuat, DVec3, UVec3};
use nlst::deform::*;
use nlst::math::frobenius;
#[path = "common/random_lattice.rs"]
mod random_lattice;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use random_lattice::random_lattice;

/// Lines per deformer, and samples along each at the coarse spacing.
const LINES: usize = 40;
const SAMPLES: usize = 2000;

/// The largest `‖J(xᵢ₊₁) − J(xᵢ)‖ / ‖J‖` along `a → b` with `n` samples.
fn largest_change(d: &impl Deformation, a: DVec3, b: DVec3, n: usize) -> f64 {
    let mut prev = d.jacobian(a);
    let mut worst: f64 = 0.0;
    for i in 1..=n {
        let j = d.jacobian(a.lerp(b, i as f64 / n as f64));
        worst = worst.max(frobenius(&(j - prev)) / frobenius(&j).max(1e-12));
        prev = j;
    }
    worst
}

/// How a deformer's `J` behaves under refinement: the worst ratio of the
/// change at spacing h/10 to the change at spacing h, over lines whose change
/// is not already negligible, and the largest change at the fine spacing.
#[derive(Debug)]
struct Audit {
    worst_ratio: f64,
    fine_change: f64,
}

fn audit(d: &impl Deformation, centre: DVec3, half: DVec3, seed: u64) -> Audit {
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut point = || {
        centre
            + half * DVec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
    };
    let mut out = Audit { worst_ratio: 0.0, fine_change: 0.0 };
    for _ in 0..LINES {
        let (a, b) = (point(), point());
        let coarse = largest_change(d, a, b, SAMPLES);
        let fine = largest_change(d, a, b, SAMPLES * 10);
        out.fine_change = out.fine_change.max(fine);
        // Changes near f64 noise say nothing about refinement.
        if coarse > 1e-9 {
            out.worst_ratio = out.worst_ratio.max(fine / coarse);
        }
    }
    out
}

/// Continuous: refining tenfold shrinks the change at least fourfold.
const RATIO_BOUND: f64 = 0.25;

fn assert_continuous(name: &str, d: &impl Deformation, centre: DVec3, half: DVec3) {
    let a = audit(d, centre, half, 17);
    println!("{name:>40}: change ratio {:.3}, fine change {:.2e}", a.worst_ratio, a.fine_change);
    assert!(a.worst_ratio < RATIO_BOUND, "{name}: J jumps (the change does not shrink with the spacing): {a:?}");
}

/// Where `J` jumps, the audit says so: a map that is C⁰ only, `x + v·max(x·n, 0)`
/// (the shape of the old clamped lattice and nearest-bone fallback).
struct Kinked;

impl Deformation for Kinked {
    fn apply_with_jacobian(&self, x: DVec3) -> (DVec3, DMat3) {
        let (v, n) = (DVec3::new(0.3, 0.1, 0.0), DVec3::new(1.0, 0.2, 0.0).normalize());
        let s = x.dot(n);
        let j = if s > 0.0 { DMat3::IDENTITY + nlst::math::outer(v, n) } else { DMat3::IDENTITY };
        (x + v * s.max(0.0), j)
    }
}

#[test]
fn continuity_audit_detects_a_jump_in_j() {
    let a = audit(&Kinked, DVec3::ZERO, DVec3::ONE, 17);
    assert!(a.worst_ratio > 0.9 && a.fine_change > 0.1, "the audit missed a kink: {a:?}");
}

/// One sample of each deformer kind; the match makes a new kind a compile
/// error here until it is audited.
fn kind_index(d: &Deformer) -> usize {
    match d {
        Deformer::Kelvinlet(_) => 0,
        Deformer::Skin(_) => 1,
        Deformer::Lattice(_) => 2,
        Deformer::Twist(_) => 3,
        Deformer::Bend(_) => 4,
        Deformer::Affine(_) => 5,
    }
}
const KINDS: usize = 6;

/// Two bones whose supports end apart: between them every point is out of
/// reach, and the fallback weights hand over from one bone to the other.
fn bones_apart() -> LinearBlendSkin {
    let r = |deg: f64| DQuat::from_rotation_z(deg.to_radians());
    LinearBlendSkin::from_bones(
        vec![
            SkinJoint {
                head: DVec3::new(-1.2, 0.0, 0.0),
                tail: DVec3::new(-0.4, 0.0, 0.0),
                matrix: DAffine3::IDENTITY,
            },
            SkinJoint {
                head: DVec3::new(0.4, 0.0, 0.0),
                tail: DVec3::new(1.2, 0.0, 0.0),
                matrix: rotation_about(DVec3::new(0.4, 0.0, 0.0), r(35.0), DVec3::new(0.0, 0.1, 0.0)),
            },
        ],
        0.3,
    )
}

/// Every deformer, with the region its hull could reach.
fn samples() -> Vec<(String, Deformer, DVec3)> {
    let mut out = Vec::new();
    let c = DVec3::new(0.1, 0.2, -0.1);
    for falloff in [KelvinletFalloff::Single, KelvinletFalloff::BiScale, KelvinletFalloff::TriScale] {
        for (name, k) in [
            ("grab", Kelvinlet::grab(c, 0.5, DVec3::new(0.4, 0.3, -0.2))),
            ("twist", Kelvinlet::twist(c, 0.5, DVec3::new(0.2, 0.6, 0.1))),
            ("scale", Kelvinlet::scale(c, 0.5, 0.3)),
            ("pinch", Kelvinlet::pinch(c, 0.5, DVec3::new(1.0, 1.0, 0.0), -0.4)),
        ] {
            for steps in [1, 3] {
                let k = k.clone().with_falloff(falloff).with_steps(steps);
                out.push((
                    format!("kelvinlet {name} {falloff:?} steps {steps}"),
                    Deformer::Kelvinlet(k),
                    DVec3::splat(1.5),
                ));
            }
        }
    }
    let bones = bones_apart();
    out.push((
        "skin, bones out of reach of each other".into(),
        Deformer::Skin(bones.clone()),
        DVec3::new(1.6, 0.8, 0.8),
    ));
    let volume = WeightVolume::bake(DVec3::new(-1.0, -0.3, -0.3), DVec3::new(1.0, 0.3, 0.3), 16, |x| {
        bones.bone_weights(x).into_iter().map(|(j, w, _)| (j as u32, w)).collect()
    });
    let baked = LinearBlendSkin { weights: SkinWeights::Volume(std::sync::Arc::new(volume)), ..bones };
    // The region reaches well past the volume's box on every side.
    out.push(("skin, weight volume, inside and out".into(), Deformer::Skin(baked), DVec3::new(1.6, 0.8, 0.8)));
    let lattice = random_lattice(DVec3::new(-0.5, -1.0, -0.5), DVec3::new(0.5, 1.0, 0.5), UVec3::new(3, 3, 2), 0.2, 3);
    // Past every face, edge and corner of the lattice box.
    out.push(("lattice, inside and out".into(), Deformer::Lattice(lattice), DVec3::new(0.9, 1.4, 0.9)));
    let twist = TwistWarp { origin: DVec3::ZERO, axis: DVec3::new(0.1, 1.0, 0.0), rate: 2.0 };
    out.push(("twist".into(), Deformer::Twist(twist), DVec3::splat(1.0)));
    let bend = BendWarp { origin: DVec3::ZERO, axis: DVec3::Y, toward: DVec3::X, curvature: 0.8, region: None };
    out.push(("bend, whole line".into(), Deformer::Bend(bend.clone()), DVec3::new(0.5, 1.5, 0.5)));
    let region = Some(BendRegion { start: -0.3, end: 0.4, ramp: 0.2 });
    out.push((
        "bend, region with ramps".into(),
        Deformer::Bend(BendWarp { region, curvature: 3.0, ..bend }),
        DVec3::new(0.2, 1.5, 0.5),
    ));
    let affine =
        DAffine3::from_scale_rotation_translation(DVec3::new(1.2, 0.8, 1.0), DQuat::from_rotation_y(0.3), DVec3::X);
    out.push(("affine".into(), Deformer::Affine(affine), DVec3::ONE));
    out
}

#[test]
fn continuity_of_every_deformer_kind() {
    let all = samples();
    let mut covered = [false; KINDS];
    for (name, d, half) in &all {
        d.validate("d").unwrap_or_else(|e| panic!("{name}: {e}"));
        covered[kind_index(d)] = true;
        assert_continuous(name, d, DVec3::ZERO, *half);
    }
    assert!(covered.iter().all(|&c| c), "a deformer kind has no sample: {covered:?}");
    // Layered in any order, the chain rule keeps the continuity.
    let stack =
        DeformStack::new(all.iter().map(|s| s.1.clone()).filter(|d| !matches!(d, Deformer::Kelvinlet(_))).collect());
    assert_continuous("stack of every kind", &stack, DVec3::ZERO, DVec3::new(0.5, 0.8, 0.5));
}

#[test]
fn continuity_of_the_skin_fallback_between_bones() {
    // The weights sum to one and follow the nearest bone far from both; the
    // hand-over between them is smooth, not the old nearest-bone switch.
    let s = bones_apart();
    for x in [-0.3, -0.05, 0.0, 0.05, 0.3, 2.0, 10.0, 1e4] {
        let p = DVec3::new(x, 0.35, 0.1);
        let w = s.bone_weights(p);
        let sum: f64 = w.iter().map(|e| e.1).sum();
        let grad: DVec3 = w.iter().map(|e| e.2).sum();
        assert!((sum - 1.0).abs() < 1e-12 && grad.length() < 1e-9, "at {p}: Σw = {sum}, Σ∇w = {grad}");
        assert!(w.iter().all(|e| e.1.is_finite() && e.1 >= 0.0 && e.2.is_finite()), "{w:?}");
    }
    let w1 = |x: f64| s.bone_weights(DVec3::new(x, 0.0, 0.0)).iter().find(|e| e.0 == 1).map_or(0.0, |e| e.1);
    assert!(w1(-0.1) < 0.5 && (w1(0.0) - 0.5).abs() < 1e-9 && w1(0.1) > 0.5, "{} {} {}", w1(-0.1), w1(0.0), w1(0.1));
    // Just past either end the nearer bone takes over.
    assert!(w1(-1.6) < 1e-3 && w1(1.6) > 1.0 - 1e-3, "{} {}", w1(-1.6), w1(1.6));
    // Inside a bone's reach (S ≥ 1/64) the weights are the bones' own.
    let inside = s.bone_weights(DVec3::new(-0.8, 0.1, 0.0));
    assert_eq!(inside.len(), 1);
    assert!((inside[0].1 - 1.0).abs() < 1e-15);
}

#[test]
fn continuity_of_the_bend_region() {
    // Beyond its ramps the bent bar goes on straight: J is a rotation there,
    // and the angle turned is κ·(end − start + ramp).
    let b = BendWarp {
        origin: DVec3::ZERO,
        axis: DVec3::Y,
        toward: DVec3::X,
        curvature: 4.0,
        region: Some(BendRegion { start: 0.1, end: 0.8, ramp: 0.1 }),
    };
    b.validate("b").unwrap();
    let j = b.jacobian(DVec3::new(0.05, 2.0, 0.0));
    assert!(frobenius(&(j.transpose() * j - DMat3::IDENTITY)) < 1e-12 && j.determinant() > 0.0);
    let turned = j.col(1).angle_between(DVec3::Y);
    let expected = 4.0 * (0.8 - 0.1 + 0.1);
    assert!(
        (turned - (2.0 * std::f64::consts::PI - expected)).abs() < 1e-9 || (turned - expected).abs() < 1e-9,
        "{turned}"
    );
    // Below the origin nothing bends.
    let x = DVec3::new(0.1, -0.5, 0.2);
    assert!((b.apply(x) - x).length() < 1e-15);
    // A region must have a ramp: a curvature that stops at once makes J jump.
    let abrupt = BendWarp { region: Some(BendRegion { start: 0.0, end: 0.8, ramp: 0.0 }), ..b.clone() };
    let e = abrupt.validate("deformations[0].Bend").unwrap_err();
    assert!(e.to_string().contains("region.ramp"), "{e}");
    let inverted = BendWarp { region: Some(BendRegion { start: 0.8, end: 0.0, ramp: 0.1 }), ..b };
    assert!(inverted.validate("b").is_err());
}
