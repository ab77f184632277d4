//! The hull: closed, outward, enclosing in rest space; adaptive subdivision keeps
//! the deformed surface inside the deformed hull; crossings pair into segments.

use std::collections::HashMap;

use glam::DVec3;
use nlst::deform::{DeformStack, Deformation, Deformer, TwistWarp};
use nlst::hull::{DeformedHull, HullSettings, RestHull};
use nlst::scene::Scene;
use nlst::sdf::{SdfNode, SdfProgram};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

fn scene(name: &str) -> Scene {
    Scene::load(format!("{}/scenes/{name}.ron", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// Every directed edge is matched by its reverse: the mesh is closed and
/// consistently oriented, with no cracks.
fn assert_closed(triangles: &[[u32; 3]], what: &str) {
    let mut count: HashMap<(u32, u32), i32> = HashMap::new();
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *count.entry((a.min(b), a.max(b))).or_default() += if a < b { 1 } else { -1 };
        }
    }
    let open = count.values().filter(|&&c| c != 0).count();
    assert_eq!(open, 0, "{what}: {open} edges without an opposite twin");
}

#[test]
fn rest_hulls_are_closed_outward_and_outside_the_shape() {
    let mut rng = SmallRng::seed_from_u64(1);
    for name in ["twisted_bar", "grabbed_sphere", "pinched_torus", "lbs_chain", "ffd_box", "layered_stack", "reentry"] {
        let s = scene(name);
        let sdf = SdfProgram::compile(&s.shape).unwrap();
        let hull = RestHull::build(&sdf, &s.hull).unwrap();
        assert_closed(&hull.triangles, name);
        assert_closed(&hull.simplified(&sdf, &s.hull).triangles, &format!("{name}, decimated"));
        let h = sdf.gradient_step();
        for t in &hull.triangles {
            let [a, b, c] = t.map(|i| hull.positions[i as usize]);
            let n = (b - a).cross(c - a);
            if n.length() > 1e-12 {
                assert!(n.dot(sdf.gradient((a + b + c) / 3.0, h)) > 0.0, "{name}: a triangle faces inward");
            }
            // Random points on the triangle stay outside the shape.
            for _ in 0..4 {
                let (u, v): (f64, f64) = (rng.random(), rng.random());
                let (u, v) = if u + v > 1.0 { (1.0 - u, 1.0 - v) } else { (u, v) };
                assert!(sdf.distance(a + (b - a) * u + (c - a) * v) > 0.0, "{name}: the hull cuts into the shape");
            }
        }
        assert!(hull.margin >= hull.cell_size * 3f64.sqrt());
    }
}

/// Points of the deformed surface, by ray parity against the deformed hull.
fn fraction_outside(sdf: &SdfProgram, d: &DeformStack, hull: &DeformedHull, samples: usize) -> f64 {
    let mut rng = SmallRng::seed_from_u64(2);
    let b = sdf.bounds();
    let mut outside = 0;
    let mut n = 0;
    while n < samples {
        let x = b.min + (b.max - b.min) * DVec3::new(rng.random(), rng.random(), rng.random());
        let f = sdf.distance(x);
        let g = sdf.gradient(x, sdf.gradient_step());
        let s = x - g * f;
        if sdf.distance(s).abs() > 1e-6 {
            continue;
        }
        n += 1;
        let dir = DVec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
            .normalize();
        if hull.crossings(d.apply(s), dir).len().is_multiple_of(2) {
            outside += 1;
        }
    }
    outside as f64 / samples as f64
}

#[test]
fn subdivision_keeps_the_deformed_surface_inside_where_it_bends() {
    let sdf = SdfProgram::compile(&SdfNode::rounded_box(DVec3::new(0.45, 1.4, 0.2), 0.05)).unwrap();
    // A twist that turns a hull cell (0.2) by 2 radians: flat triangles cut corners.
    let twist = DeformStack::new(vec![Deformer::Twist(TwistWarp { origin: DVec3::ZERO, axis: DVec3::Y, rate: 10.0 })]);
    let settings = HullSettings { cell_size: Some(0.2), ..Default::default() };
    let rest = RestHull::build(&sdf, &settings).unwrap();
    let flat = DeformedHull::new(&rest, &twist, &HullSettings { max_levels: 0, ..settings.clone() });
    let adaptive = DeformedHull::new(&rest, &twist, &settings);
    assert_closed(&adaptive.triangles, "adaptive");
    assert!(
        adaptive.stats.levels > 0 && !adaptive.stats.truncated,
        "{:?}, {} triangles",
        adaptive.stats,
        adaptive.triangles.len()
    );
    assert!(
        adaptive.stats.worst_error_ratio <= 1.0,
        "edges left above threshold: {}",
        adaptive.stats.worst_error_ratio
    );
    let before = fraction_outside(&sdf, &twist, &flat, 3000);
    let after = fraction_outside(&sdf, &twist, &adaptive, 3000);
    assert!(before > 0.01, "the coarse hull should lose part of the surface (lost {before})");
    assert_eq!(after, 0.0, "after subdivision {after} of the surface is outside the hull");
    // Adaptive refinement spends fewer triangles than splitting everything as often.
    let uniform = DeformedHull::uniform(&rest, &twist, adaptive.stats.levels);
    assert_closed(&uniform.triangles, "uniform");
    assert!(
        adaptive.triangles.len() < uniform.triangles.len(),
        "{} vs {}",
        adaptive.triangles.len(),
        uniform.triangles.len()
    );
    // No deformation, nothing to split.
    let still = DeformedHull::new(&rest, &DeformStack::default(), &settings);
    assert_eq!((still.stats.levels, still.triangles.len()), (0, rest.triangles.len()));
}

#[test]
fn every_scene_surface_is_inside_its_deformed_hull() {
    for name in ["twisted_bar", "grabbed_sphere", "pinched_torus", "lbs_chain", "ffd_box", "layered_stack", "reentry"] {
        let p = scene(name).prepare().unwrap();
        assert_closed(&p.hull.triangles, name);
        let lost = fraction_outside(&p.sdf, &p.scene.deformations, &p.hull, 1000);
        assert_eq!(lost, 0.0, "{name}: {lost} of the deformed surface is outside the hull");
    }
}

#[test]
fn crossings_pair_into_segments() {
    let sdf = SdfProgram::compile(&SdfNode::torus(1.0, 0.3)).unwrap();
    let rest = RestHull::build(&sdf, &HullSettings::default()).unwrap();
    let hull = DeformedHull::new(&rest, &DeformStack::default(), &HullSettings::default());
    // Along the X axis through both sides of the ring: two segments.
    let segs = hull.segments(DVec3::new(-5.0, 0.0, 0.0), DVec3::X);
    assert_eq!(segs.len(), 2, "{segs:?}");
    let m = rest.margin;
    assert!(
        (segs[0].t_enter - (5.0 - 1.3 - m)).abs() < 0.1 && (segs[1].t_exit - (5.0 + 1.3 + m)).abs() < 0.1,
        "{segs:?}"
    );
    assert!(segs[0].t_exit < segs[1].t_enter && !segs[0].starts_inside);
    // The entry's rest point is on the hull where the ray enters.
    assert!((segs[0].rest_guess - DVec3::new(-5.0 + segs[0].t_enter, 0.0, 0.0)).length() < 1e-9);
    // From inside the first tube's hull: the first segment starts at the camera.
    let segs = hull.segments(DVec3::new(-1.0, 0.0, 0.0), DVec3::X);
    assert!(segs[0].starts_inside && segs[0].t_enter == 0.0 && segs.len() == 2, "{segs:?}");
    // Missing the ring entirely.
    assert!(hull.segments(DVec3::new(-5.0, 3.0, 0.0), DVec3::X).is_empty());
}
