//! The structured random scenes of the fuzz tests: shapes, deformer stacks
//! and cameras mixing ordinary values with hostile ones. Shared by the CPU
//! fuzzer (`crates/nlst/tests/fuzz.rs`) and the GPU one (`tests/fuzz_gpu.rs`).

use nlst::deform::{BendRegion, BendWarp, DeformStack, Deformer, FfdLattice, Kelvinlet, TwistWarp};
use nlst::frame::Camera;
use nlst::glam::DVec3;
use nlst::scene::Scene;
use nlst::sdf::SdfNode;
use proptest::prelude::*;

/// The fuzzers' fixed seed and case count: the same scenes on every run and
/// machine, for the CPU and the GPU alike.
pub const SEED: u64 = 12;
pub const CASES: u32 = 160;

/// Values from ordinary to hostile: tiny, large, zero, negative, beyond f32,
/// NaN, infinite. (The tracers' thresholds are relative to the object's size,
/// so a shape 1e9 long and 0.1 thin is drawn at a hit threshold of 1e-7 of
/// its length: the README's "Reliability" names that limit.)
pub fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => 0.05f64..1.5,
        1 => prop_oneof![
            Just(0.0),
            Just(-1.0),
            Just(1e-9),
            Just(1e3),
            Just(1e30),
            Just(1e300),
            Just(f64::NAN),
            Just(f64::INFINITY)
        ],
    ]
}

pub fn vector() -> impl Strategy<Value = DVec3> {
    prop_oneof![
        8 => (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0).prop_map(|(x, y, z)| DVec3::new(x, y, z)),
        1 => (value(), value(), value()).prop_map(|(x, y, z)| DVec3::new(x, y, z)),
    ]
}

pub fn primitive() -> impl Strategy<Value = SdfNode> {
    prop_oneof![
        value().prop_map(SdfNode::sphere),
        (value(), value(), value()).prop_map(|(x, y, z)| SdfNode::cuboid(DVec3::new(x, y, z))),
        (vector(), vector(), value()).prop_map(|(a, b, r)| SdfNode::capsule(a, b, r * 0.3)),
        (value(), value()).prop_map(|(r, h)| SdfNode::cylinder(r, h)),
        (value(), value()).prop_map(|(a, b)| SdfNode::torus(a, b * 0.3)),
        (value(), value()).prop_map(|(r, h)| SdfNode::cone(r, h)),
        (value(), value(), value()).prop_map(|(x, y, z)| SdfNode::ellipsoid(DVec3::new(x, y, z))),
        (vector(), value()).prop_map(|(n, d)| SdfNode::plane(n, d * 0.2).intersect(SdfNode::sphere(1.0))),
    ]
}

pub fn shape() -> impl Strategy<Value = SdfNode> {
    primitive().prop_recursive(3, 12, 3, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 1..4).prop_map(|c| SdfNode::Union { children: c }),
            (inner.clone(), inner.clone(), value()).prop_map(|(a, b, k)| a.smooth_union(b, k * 0.2)),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| a.intersect(b)),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| a.subtract(b)),
            (inner.clone(), inner.clone(), value()).prop_map(|(a, b, k)| a.smooth_subtract(b, k * 0.2)),
            (inner.clone(), vector()).prop_map(|(a, v)| a.translate(v * 0.5)),
            (inner.clone(), vector(), value()).prop_map(|(a, axis, t)| a.rotate(axis, t)),
            (inner.clone(), value()).prop_map(|(a, s)| a.scale(s)),
            (inner.clone(), value()).prop_map(|(a, r)| a.round(r * 0.1)),
            (inner, value()).prop_map(|(a, t)| a.onion(t * 0.05)),
        ]
    })
}

pub fn layer() -> impl Strategy<Value = Deformer> {
    prop_oneof![
        (vector(), value(), vector()).prop_map(|(c, r, d)| Deformer::Kelvinlet(Kelvinlet::grab(c, r, d * 0.4))),
        (vector(), value(), vector()).prop_map(|(c, r, w)| Deformer::Kelvinlet(Kelvinlet::twist(c, r, w))),
        (vector(), vector(), value()).prop_map(|(o, a, rate)| Deformer::Twist(TwistWarp { origin: o, axis: a, rate })),
        (vector(), value(), value(), value()).prop_map(|(o, k, a, b)| {
            let region = (a < b).then_some(BendRegion { start: a - 1.0, end: b - 1.0, ramp: 0.1 });
            Deformer::Bend(BendWarp { origin: o * 0.2, axis: DVec3::Y, toward: DVec3::X, curvature: k, region })
        }),
        (vector(), vector()).prop_map(|(lo, move_by)| {
            let mut l = FfdLattice::new(lo - DVec3::splat(1.2), lo + DVec3::splat(1.2), nlst::glam::UVec3::splat(3));
            l.displace(nlst::glam::UVec3::new(2, 2, 1), move_by * 0.3);
            Deformer::Lattice(l)
        }),
    ]
}

pub fn scene() -> impl Strategy<Value = Scene> {
    (shape(), prop::collection::vec(layer(), 0..3), vector(), 20.0f64..70.0).prop_map(|(shape, layers, eye, fov)| {
        let eye = DVec3::new(eye.x, eye.y, 4.0 + eye.z);
        Scene {
            name: "fuzz".to_string(),
            shape,
            deformations: DeformStack::new(layers),
            camera: Camera { eye, target: DVec3::ZERO, up: DVec3::Y, fov_y_degrees: fov, orthographic_height: None },
            hull: Default::default(),
            trace: Default::default(),
        }
    })
}
