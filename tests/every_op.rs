//! Differential tests of every operation on the GPU against the CPU (lavapipe
//! in CI): every SDF opcode, and every deformer kind, Kelvinlet brush,
//! falloff and step count, evaluated at random points by the shaders' own
//! functions (`tests/support/sdf_points.wgsl`, `deform_points.wgsl`) and by
//! the core, comparing value, gradient, position and Jacobian.
//!
//! A new opcode, deformer kind, brush or falloff is a compile error here (the
//! matches are exhaustive) until it has a sample; nothing else to remember.

mod support;

use bevy_nlst::nlst::deform::*;
use bevy_nlst::nlst::glam::{DAffine3, DMat3, DQuat, DVec3, UVec3};
use bevy_nlst::nlst::gpu::{GpuObject, gpu_gradient_step};
use bevy_nlst::nlst::hull::{DeformedHull, HullSettings, RestHull};
use bevy_nlst::nlst::sdf::{Op, SdfNode, SdfProgram};
#[path = "../crates/nlst/tests/common/random_lattice.rs"]
mod random_lattice;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use random_lattice::random_lattice;
use support::points::GpuPoints;

const POINTS: usize = 512;

/// Random points in the box `±half` about the origin.
fn points(half: DVec3, seed: u64) -> Vec<DVec3> {
    let mut rng = SmallRng::seed_from_u64(seed);
    (0..POINTS)
        .map(|_| {
            half * DVec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
        })
        .collect()
}

/// An object to evaluate: the shape and stack given, any hull (points are
/// evaluated, not traced).
fn object(sdf: &SdfProgram, stack: &DeformStack) -> GpuObject {
    static HULL: std::sync::OnceLock<DeformedHull> = std::sync::OnceLock::new();
    let hull = HULL.get_or_init(|| {
        let sphere = SdfProgram::compile(&SdfNode::sphere(1.0)).unwrap();
        let rest = RestHull::build(&sphere, &HullSettings::default()).unwrap();
        DeformedHull::new(&rest, &DeformStack::default(), &HullSettings::default())
    });
    GpuObject::encode(sdf, stack, hull)
}

fn f32s(p: DVec3) -> [f32; 3] {
    p.as_vec3().to_array()
}

/// A node whose program holds `op`, its primitives tilted, scaled and moved
/// (transforms are folded into primitive headers, so they are tested here too).
fn exercising(op: Op) -> SdfNode {
    let placed =
        |n: SdfNode| n.rotate(DVec3::new(0.3, 1.0, 0.2), 0.7).scale(1.3).translate(DVec3::new(0.1, -0.2, 0.05));
    let a = || SdfNode::sphere(0.7).translate(DVec3::new(0.2, 0.0, 0.0));
    let b = || SdfNode::cuboid(DVec3::new(0.5, 0.3, 0.6)).rotate(DVec3::Z, 0.4);
    match op {
        Op::Sphere => placed(SdfNode::sphere(0.8)),
        Op::Box => placed(SdfNode::cuboid(DVec3::new(0.6, 0.3, 0.4))),
        Op::Capsule => placed(SdfNode::capsule(DVec3::new(-0.5, 0.1, 0.0), DVec3::new(0.4, 0.3, 0.2), 0.25)),
        Op::Cylinder => placed(SdfNode::cylinder(0.4, 0.6)),
        Op::Torus => placed(SdfNode::torus(0.6, 0.2)),
        Op::Plane => {
            placed(SdfNode::plane(DVec3::new(0.3, 1.0, -0.2).normalize(), 0.1).intersect(SdfNode::sphere(1.0)))
        }
        Op::Cone => placed(SdfNode::cone(0.5, 1.1)),
        Op::Ellipsoid => placed(SdfNode::ellipsoid(DVec3::new(0.7, 0.3, 0.5))),
        Op::Union => a().union(b()),
        Op::Intersection => a().intersect(b()),
        Op::Subtraction => a().subtract(b()),
        Op::SmoothUnion => a().smooth_union(b(), 0.2),
        Op::SmoothIntersection => a().smooth_intersect(b(), 0.2),
        Op::SmoothSubtraction => a().smooth_subtract(b(), 0.2),
        Op::Round => placed(SdfNode::cuboid(DVec3::new(0.5, 0.3, 0.4)).round(0.1)),
        Op::Onion => placed(SdfNode::sphere(0.7).onion(0.08)),
    }
}

#[test]
fn every_op_of_the_sdf_matches_the_cpu_on_the_gpu() {
    let gpu = GpuPoints::shared();
    for &op in Op::ALL {
        let node = exercising(op);
        let sdf = SdfProgram::compile(&node).unwrap_or_else(|e| panic!("{op:?}: {e}"));
        assert!(sdf.code().iter().any(|&w| Op::decode(w).0 == op as u32), "{op:?}: the sample does not use it");
        let h = gpu_gradient_step(sdf.size());
        let at = points(DVec3::splat(1.2), op as u64);
        let gpu_at =
            gpu.sdf(&object(&sdf, &DeformStack::default()), &at.iter().map(|&p| f32s(p)).collect::<Vec<_>>(), h);
        let (mut worst_value, mut worst_gradient): (f64, f64) = (0.0, 0.0);
        for (p, g) in at.iter().zip(&gpu_at) {
            let value = sdf.distance(*p);
            let gradient = sdf.gradient(*p, h as f64);
            let gpu_gradient = DVec3::new(g.gradient[0] as f64, g.gradient[1] as f64, g.gradient[2] as f64);
            worst_value = worst_value.max((g.value as f64 - value).abs());
            worst_gradient = worst_gradient.max((gpu_gradient - gradient).length());
        }
        println!("{op:?}: value within {worst_value:.1e}, gradient within {worst_gradient:.1e} at {POINTS} points");
        // f32 evaluation of O(1) values: 1e-5; the gradient divides that by its
        // stencil step.
        assert!(worst_value < 1e-5, "{op:?}: GPU value differs by {worst_value}");
        assert!(worst_gradient < 2e-5 / h as f64, "{op:?}: GPU gradient differs by {worst_gradient}");
    }
}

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

fn brush_index(b: &KelvinletBrush) -> usize {
    match b {
        KelvinletBrush::Grab { .. } => 0,
        KelvinletBrush::Twist { .. } => 1,
        KelvinletBrush::Scale { .. } => 2,
        KelvinletBrush::Pinch { .. } => 3,
    }
}

fn falloff_index(f: KelvinletFalloff) -> usize {
    match f {
        KelvinletFalloff::Single => 0,
        KelvinletFalloff::BiScale => 1,
        KelvinletFalloff::TriScale => 2,
    }
}

fn bones() -> LinearBlendSkin {
    let r = |deg: f64| DQuat::from_rotation_z(deg.to_radians());
    LinearBlendSkin::from_bones(
        vec![
            SkinJoint {
                head: DVec3::new(-1.0, 0.0, 0.0),
                tail: DVec3::new(-0.3, 0.0, 0.0),
                matrix: DAffine3::IDENTITY,
            },
            SkinJoint {
                head: DVec3::new(-0.3, 0.0, 0.0),
                tail: DVec3::new(0.4, 0.1, 0.0),
                matrix: rotation_about(DVec3::new(-0.3, 0.0, 0.0), r(40.0), DVec3::ZERO),
            },
            SkinJoint {
                head: DVec3::new(0.9, 0.0, 0.0),
                tail: DVec3::new(1.1, 0.0, 0.0),
                matrix: DAffine3::from_scale_rotation_translation(DVec3::splat(1.1), r(-20.0), DVec3::Y * 0.1),
            },
        ],
        0.45,
    )
}

/// One sample per deformer kind and variant, with the region its points fill.
fn deformers() -> Vec<(String, Deformer)> {
    let mut out = Vec::new();
    let c = DVec3::new(0.1, 0.2, -0.1);
    for falloff in [KelvinletFalloff::Single, KelvinletFalloff::BiScale, KelvinletFalloff::TriScale] {
        for brush in [
            Kelvinlet::grab(c, 0.5, DVec3::new(0.4, 0.3, -0.2)),
            Kelvinlet::twist(c, 0.5, DVec3::new(0.2, 0.6, 0.1)),
            Kelvinlet::scale(c, 0.5, 0.3),
            Kelvinlet::pinch(c, 0.5, DVec3::new(1.0, 1.0, 0.0), -0.4),
        ] {
            for steps in [1, 3] {
                let k = brush.clone().with_falloff(falloff).with_steps(steps);
                let brush = ["grab", "twist", "scale", "pinch"][brush_index(&k.brush)];
                out.push((format!("kelvinlet {brush} {falloff:?} steps {steps}"), Deformer::Kelvinlet(k)));
            }
        }
    }
    let skin = bones();
    // Between the second and third bones no support reaches: the fallback weights.
    out.push(("skin, bones and fallback".into(), Deformer::Skin(skin.clone())));
    let volume = WeightVolume::bake(DVec3::new(-1.0, -0.4, -0.4), DVec3::new(1.0, 0.4, 0.4), 12, |x| {
        skin.bone_weights(x).into_iter().map(|(j, w, _)| (j as u32, w)).collect()
    });
    let baked = LinearBlendSkin { weights: SkinWeights::Volume(std::sync::Arc::new(volume)), ..skin.clone() };
    out.push(("skin, weight volume inside and out".into(), Deformer::Skin(baked)));
    // A finer volume: more floats than the layer uniform holds.
    let fine = WeightVolume::bake(DVec3::new(-1.0, -0.4, -0.4), DVec3::new(1.0, 0.4, 0.4), 24, |x| {
        skin.bone_weights(x).into_iter().map(|(j, w, _)| (j as u32, w)).collect()
    });
    let baked = LinearBlendSkin { weights: SkinWeights::Volume(std::sync::Arc::new(fine)), ..skin };
    out.push(("skin, fine weight volume".into(), Deformer::Skin(baked)));
    let lattice = random_lattice(DVec3::new(-0.6, -0.8, -0.5), DVec3::new(0.6, 0.8, 0.5), UVec3::new(3, 4, 2), 0.2, 9);
    out.push(("lattice inside and out".into(), Deformer::Lattice(lattice)));
    out.push((
        "twist".into(),
        Deformer::Twist(TwistWarp { origin: DVec3::new(0.1, 0.0, 0.0), axis: DVec3::new(0.1, 1.0, 0.2), rate: 1.5 }),
    ));
    let bend = BendWarp { origin: DVec3::ZERO, axis: DVec3::Y, toward: DVec3::X, curvature: 0.5, region: None };
    out.push(("bend, whole line".into(), Deformer::Bend(bend.clone())));
    let region = Some(BendRegion { start: -0.3, end: 0.4, ramp: 0.25 });
    out.push(("bend, region".into(), Deformer::Bend(BendWarp { region, curvature: 1.2, ..bend })));
    let affine =
        DAffine3::from_scale_rotation_translation(DVec3::new(1.2, 0.8, 1.1), DQuat::from_rotation_y(0.3), DVec3::X);
    out.push(("affine".into(), Deformer::Affine(affine)));
    out
}

/// Lattices of every degree from 1 to 4 along each axis and of the largest,
/// 15, their points moved at random: the specialised tracers write them out up
/// to `WRITTEN_OUT_LATTICE_POINTS` control points, and loop beyond.
fn lattices() -> Vec<(String, Deformer)> {
    let mut rng = SmallRng::seed_from_u64(17);
    [
        UVec3::new(2, 2, 2),
        UVec3::new(3, 4, 2),
        UVec3::new(5, 2, 3),
        UVec3::new(4, 4, 4),
        UVec3::new(5, 4, 4),
        UVec3::new(16, 2, 3),
    ]
    .into_iter()
    .map(|resolution| {
        let mut lattice = FfdLattice::new(DVec3::new(-0.6, -0.8, -0.5), DVec3::new(0.6, 0.8, 0.5), resolution);
        for d in lattice.displacements.iter_mut() {
            *d = DVec3::new(rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2));
        }
        (format!("lattice {}x{}x{}", resolution.x, resolution.y, resolution.z), Deformer::Lattice(lattice))
    })
    .collect()
}

#[test]
fn lattices_match_the_cpu_on_the_gpu_written_out_and_by_loops() {
    // The specialised tracers' stacks (nlst::gpu::specialised_stack_wgsl: a
    // lattice as straight-line code, or a fine one by loops of literal bounds)
    // and the stack interpreter's (deform.wgsl `lattice_layer`), inside the
    // box and beyond it.
    let gpu = GpuPoints::shared();
    let sdf = SdfProgram::compile(&SdfNode::sphere(1.0)).unwrap();
    let mut written_out = 0;
    for (name, layer) in lattices() {
        let stack = DeformStack::new(vec![layer]);
        let encoded = object(&sdf, &stack);
        let code = bevy_nlst::nlst::gpu::specialised_stack_wgsl(&encoded.layer_structure()).expect("known kinds");
        written_out += code.contains("fn lattice_") as usize;
        let at = points(DVec3::new(1.4, 1.0, 0.8), 5);
        let at32: Vec<[f32; 3]> = at.iter().map(|&p| f32s(p)).collect();
        for (path, gpu_at) in
            [("specialised", gpu.deform_specialised(&encoded, &at32)), ("interpreter", gpu.deform(&encoded, &at32))]
        {
            let (mut worst_position, mut worst_jacobian): (f64, f64) = (0.0, 0.0);
            for (p, g) in at.iter().zip(&gpu_at) {
                let (d, j) = stack.apply_with_jacobian(*p);
                let gd = DVec3::new(g.position[0] as f64, g.position[1] as f64, g.position[2] as f64);
                worst_position = worst_position.max((gd - d).length() / (1.0 + d.length()));
                let norm = |m: DMat3| m.to_cols_array().iter().map(|v| v * v).sum::<f64>().sqrt();
                worst_jacobian = worst_jacobian.max(norm(matrix(&g.jacobian) - j) / norm(j).max(1e-9));
            }
            println!(
                "{name}, {path}: position within {worst_position:.1e}, Jacobian within {worst_jacobian:.1e} at {POINTS} points"
            );
            assert!(worst_position < 1e-5, "{name}, {path}: GPU position differs by {worst_position}");
            assert!(worst_jacobian < 1e-4, "{name}, {path}: GPU Jacobian differs by {worst_jacobian}");
        }
    }
    assert_eq!(written_out, 4, "all but the lattices of 80 and 96 points written out");
}

fn matrix(j: &[[f32; 3]; 3]) -> DMat3 {
    DMat3::from_cols_array_2d(&j.map(|c| c.map(|v| v as f64)))
}

#[test]
fn every_op_of_the_deformers_matches_the_cpu_on_the_gpu() {
    let gpu = GpuPoints::shared();
    let sdf = SdfProgram::compile(&SdfNode::sphere(1.0)).unwrap();
    let samples = deformers();
    let (mut kinds, mut brushes, mut falloffs, mut steps) = ([false; 6], [false; 4], [false; 3], Vec::new());
    let (mut from_uniform_checked, mut stored_only) = (0, Vec::new());
    for (name, layer) in &samples {
        layer.validate("layer").unwrap_or_else(|e| panic!("{name}: {e}"));
        kinds[kind_index(layer)] = true;
        if let Deformer::Kelvinlet(k) = layer {
            brushes[brush_index(&k.brush)] = true;
            falloffs[falloff_index(k.falloff)] = true;
            steps.push(k.steps);
        }
        let stack = DeformStack::new(vec![layer.clone()]);
        let at = points(DVec3::new(1.4, 1.0, 0.8), kind_index(layer) as u64);
        let encoded = object(&sdf, &stack);
        let at32: Vec<[f32; 3]> = at.iter().map(|&p| f32s(p)).collect();
        let gpu_at = gpu.deform(&encoded, &at32);
        // The layer floats from the uniform buffer too, where they fit (all
        // but the fine weight volume): the same values at every point.
        match gpu.deform_from_uniform(&encoded, &at32) {
            Some(from_uniform) => {
                from_uniform_checked += 1;
                for (k, (a, b)) in gpu_at.iter().zip(&from_uniform).enumerate() {
                    let close = |x: f32, y: f32| (x - y).abs() <= 1e-6 * (1.0 + x.abs());
                    let same = a.position.iter().zip(&b.position).all(|(x, y)| close(*x, *y))
                        && a.jacobian.iter().flatten().zip(b.jacobian.iter().flatten()).all(|(x, y)| close(*x, *y));
                    assert!(
                        same,
                        "{name}, point {k}: storage {:?} {:?}, uniform {:?} {:?}",
                        a.position, a.jacobian, b.position, b.jacobian
                    );
                }
            }
            None => stored_only.push(name.clone()),
        }
        let (mut worst_position, mut worst_jacobian): (f64, f64) = (0.0, 0.0);
        for (p, g) in at.iter().zip(&gpu_at) {
            let (d, j) = stack.apply_with_jacobian(*p);
            let gd = DVec3::new(g.position[0] as f64, g.position[1] as f64, g.position[2] as f64);
            worst_position = worst_position.max((gd - d).length() / (1.0 + d.length()));
            let jg = matrix(&g.jacobian);
            let norm = |m: DMat3| m.to_cols_array().iter().map(|v| v * v).sum::<f64>().sqrt();
            worst_jacobian = worst_jacobian.max(norm(jg - j) / norm(j).max(1e-9));
        }
        println!(
            "{name}: position within {worst_position:.1e}, Jacobian within {worst_jacobian:.1e} at {POINTS} points"
        );
        assert!(worst_position < 1e-5, "{name}: GPU position differs by {worst_position}");
        assert!(worst_jacobian < 1e-4, "{name}: GPU Jacobian differs by {worst_jacobian}");
    }
    assert!(kinds.iter().all(|&k| k), "a deformer kind has no sample: {kinds:?}");
    // Only the fine weight volume is too large for the layer uniform.
    assert_eq!(stored_only, ["skin, fine weight volume"], "layers read from storage only");
    assert_eq!(from_uniform_checked, samples.len() - 1);
    assert!(brushes.iter().all(|&b| b) && falloffs.iter().all(|&f| f), "{brushes:?} {falloffs:?}");
    assert!(steps.contains(&1) && steps.iter().any(|&s| s > 1), "steps 1 and > 1: {steps:?}");
    // The whole stack layered, in order, as the tracers run it.
    let stack = DeformStack::new(
        samples.iter().map(|s| s.1.clone()).filter(|d| !matches!(d, Deformer::Kelvinlet(_))).collect(),
    );
    let at = points(DVec3::new(0.8, 0.6, 0.5), 99);
    let gpu_at = gpu.deform(&object(&sdf, &stack), &at.iter().map(|&p| f32s(p)).collect::<Vec<_>>());
    for (p, g) in at.iter().zip(&gpu_at) {
        let (d, _) = stack.apply_with_jacobian(*p);
        let gd = DVec3::new(g.position[0] as f64, g.position[1] as f64, g.position[2] as f64);
        assert!((gd - d).length() < 1e-4 * (1.0 + d.length()), "stack at {p}: GPU {gd}, CPU {d}");
    }
}
