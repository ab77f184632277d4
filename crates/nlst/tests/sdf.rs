//! SDF primitives and operations: exact ones are distances, bound ones are
//! lower bounds, all are 1-Lipschitz; RON loads and round-trips.

use glam::DVec3;
use nlst::sdf::{SdfNode, SdfProgram};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

fn random_point(rng: &mut SmallRng, half: f64) -> DVec3 {
    DVec3::new(rng.random_range(-half..half), rng.random_range(-half..half), rng.random_range(-half..half))
}

fn exact_primitives() -> Vec<(&'static str, SdfNode)> {
    vec![
        ("sphere", SdfNode::sphere(0.8)),
        ("box", SdfNode::cuboid(DVec3::new(0.5, 0.8, 0.3))),
        ("rounded box", SdfNode::rounded_box(DVec3::new(0.5, 0.8, 0.3), 0.1)),
        ("capsule", SdfNode::capsule(DVec3::new(-0.5, 0.1, 0.0), DVec3::new(0.6, -0.2, 0.3), 0.3)),
        ("cylinder", SdfNode::cylinder(0.5, 0.7)),
        ("torus", SdfNode::torus(0.7, 0.25)),
        ("cone", SdfNode::cone(0.6, 1.2)),
        (
            "moved and turned",
            SdfNode::cone(0.6, 1.2)
                .rotate(DVec3::new(1.0, 0.0, 1.0), 0.7)
                .scale(1.3)
                .translate(DVec3::new(0.2, -0.1, 0.3)),
        ),
    ]
}

/// A 1-Lipschitz field (checked below) is never larger than the distance to its
/// zero set; it *is* the distance when a zero lies exactly `|f|` away. For an
/// exact field that zero is the projection `x − f·∇f`.
#[test]
fn exact_primitives_are_distances() {
    let mut rng = SmallRng::seed_from_u64(5);
    for (name, node) in exact_primitives() {
        let p = SdfProgram::compile(&node).unwrap();
        let mut checked = 0;
        for _ in 0..2000 {
            let x = random_point(&mut rng, 1.4);
            let f = p.distance(x);
            let g = p.gradient(x, 1e-7);
            // Skip the medial axis, where the gradient is not defined.
            if (g.length() - 1.0).abs() > 1e-4 {
                continue;
            }
            checked += 1;
            let foot = x - g * f;
            assert!(
                p.distance(foot).abs() < 1e-5,
                "{name}: no surface {f} away from {x} (f at the foot: {})",
                p.distance(foot)
            );
        }
        // An exact field has a unit gradient almost everywhere.
        assert!(checked > 1500, "{name}: |∇f| = 1 at only {checked} of 2000 points");
    }
}

fn all_nodes() -> Vec<(&'static str, SdfNode)> {
    let a = SdfNode::sphere(0.7);
    let b = SdfNode::cuboid(DVec3::new(0.5, 0.4, 0.6)).translate(DVec3::new(0.5, 0.2, 0.0));
    let mut nodes = exact_primitives();
    nodes.extend([
        ("ellipsoid", SdfNode::ellipsoid(DVec3::new(0.9, 0.4, 0.6))),
        ("plane", SdfNode::plane(DVec3::new(0.3, 1.0, 0.2), 0.1)),
        ("union", a.clone().union(b.clone())),
        ("intersection", a.clone().intersect(b.clone())),
        ("subtraction", a.clone().subtract(b.clone())),
        ("smooth union", a.clone().smooth_union(b.clone(), 0.3)),
        ("smooth intersection", a.clone().smooth_intersect(b.clone(), 0.3)),
        ("smooth subtraction", a.clone().smooth_subtract(b.clone(), 0.3)),
        ("round", b.clone().round(0.1)),
        ("onion", a.clone().onion(0.05)),
        ("scaled onion of a smooth union", a.smooth_union(b, 0.2).onion(0.05).scale(0.7)),
    ]);
    nodes
}

#[test]
fn every_node_is_one_lipschitz() {
    let mut rng = SmallRng::seed_from_u64(9);
    for (name, node) in all_nodes() {
        let p = SdfProgram::compile(&node).unwrap();
        for _ in 0..4000 {
            let x = random_point(&mut rng, 1.8);
            let y = x + random_point(&mut rng, 0.3);
            let slope = (p.distance(x) - p.distance(y)).abs() / (x - y).length();
            assert!(slope <= 1.0 + 1e-9, "{name}: |f(x) − f(y)| / |x − y| = {slope} at {x}");
        }
    }
}

#[test]
fn bounds_enclose_the_surface() {
    let mut rng = SmallRng::seed_from_u64(17);
    for (name, node) in all_nodes().into_iter().filter(|(n, _)| *n != "plane") {
        let p = SdfProgram::compile(&node).unwrap();
        let b = p.bounds();
        assert!(b.is_bounded(), "{name}");
        for _ in 0..3000 {
            let x = random_point(&mut rng, 2.5);
            if p.distance(x) < 0.0 {
                assert!(
                    x.cmpge(b.min - 1e-9).all() && x.cmple(b.max + 1e-9).all(),
                    "{name}: inside point {x} outside bounds {b:?}"
                );
            }
        }
    }
    let plane = SdfProgram::compile(&SdfNode::plane(DVec3::Y, 0.0)).unwrap();
    assert!(!plane.bounds().is_bounded());
    let slab = SdfProgram::compile(&SdfNode::plane(DVec3::Y, 0.0).intersect(SdfNode::sphere(1.0))).unwrap();
    assert!(slab.bounds().is_bounded());
}

#[test]
fn known_values() {
    let p = |n: SdfNode| SdfProgram::compile(&n).unwrap();
    assert!((p(SdfNode::cuboid(DVec3::ONE)).distance(DVec3::new(2.0, 2.0, 1.0)) - 2f64.sqrt()).abs() < 1e-6);
    assert!((p(SdfNode::torus(1.0, 0.25)).distance(DVec3::ZERO) - 0.75).abs() < 1e-6);
    assert!((p(SdfNode::cylinder(0.5, 1.0)).distance(DVec3::new(0.0, 0.0, 0.0)) + 0.5).abs() < 1e-6);
    // Cone apex at (0, 0.5, 0), base radius 1 at y = −0.5.
    let cone = p(SdfNode::cone(1.0, 1.0));
    assert!((cone.distance(DVec3::new(0.0, 1.5, 0.0)) - 1.0).abs() < 1e-6);
    assert!((cone.distance(DVec3::new(0.0, -1.0, 0.0)) - 0.5).abs() < 1e-6);
    assert!(cone.distance(DVec3::new(0.0, -0.4, 0.0)) < 0.0);
    // The smooth union dips below the plain one by k/4 where the inputs meet.
    let a = SdfNode::sphere(1.0).translate(DVec3::X * -1.0);
    let b = SdfNode::sphere(1.0).translate(DVec3::X);
    let plain = p(a.clone().union(b.clone())).distance(DVec3::new(0.0, 1.0, 0.0));
    let smooth = p(a.smooth_union(b, 0.4)).distance(DVec3::new(0.0, 1.0, 0.0));
    assert!((plain - smooth - 0.1).abs() < 1e-6, "{plain} {smooth}");
    // Gradient of an exact field is a unit vector off the medial axis.
    let s = p(SdfNode::sphere(1.0));
    let g = s.gradient(DVec3::new(0.3, 1.2, -0.4), s.gradient_step());
    assert!((g.length() - 1.0).abs() < 1e-6 && (g - DVec3::new(0.3, 1.2, -0.4).normalize()).length() < 1e-6);
}

#[test]
fn ron_round_trip() {
    for (name, node) in all_nodes() {
        let text = node.to_ron();
        let back = SdfNode::from_ron(&text, name).unwrap_or_else(|e| panic!("{name}: {e}\n{text}"));
        assert_eq!(back, node, "{name}");
    }
    let text = "SmoothUnion(k: 0.2, children: [Sphere(radius: 1.0), Translate(offset: (0.0, 1.2, 0.0), child: Box(half_extents: (0.5, 0.3, 0.5)))])";
    let node = SdfNode::from_ron(text, "doc").unwrap();
    assert!(SdfProgram::compile(&node).unwrap().distance(DVec3::ZERO) < -0.9);
}
