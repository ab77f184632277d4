//! The mesh-then-deform baseline: it converges to the surface as the grid
//! gets finer, follows the deformation, and rejects bad input.

use nlst::baseline::{DeformedMesh, MeshError};
use nlst::deform::{DeformStack, Deformation, Deformer, TwistWarp};
use nlst::glam::DVec3;
use nlst::sdf::{SdfNode, SdfProgram};
use nlst::trace::{Outcome, Ray};

fn ray(origin: DVec3, towards: DVec3) -> Ray {
    Ray { origin, dir: (towards - origin).normalize(), pixel_angle: 1e-3, pixel_width: 0.0 }
}

#[test]
fn mesh_depth_error_falls_with_resolution() {
    let sdf = SdfProgram::compile(&SdfNode::Sphere { radius: 1.0 }).unwrap();
    let identity = DeformStack::default();
    let mut last = f64::INFINITY;
    for res in [16, 32, 64] {
        let mesh = DeformedMesh::build(&sdf, &identity, res).unwrap();
        let mut worst: f64 = 0.0;
        for i in 0..50 {
            let target = DVec3::new((i as f64 * 0.37).sin() * 0.6, (i as f64 * 0.71).cos() * 0.6, 0.0);
            let r = ray(DVec3::new(0.0, 0.0, 4.0), target);
            let hit = mesh.trace(&r);
            assert_eq!(hit.outcome, Outcome::Hit, "{res} {i}: {target}");
            // The analytic first hit of the unit sphere.
            let b = r.origin.dot(r.dir);
            let t = -b - (b * b - r.origin.length_squared() + 1.0).sqrt();
            worst = worst.max((hit.t - t).abs());
            assert!(hit.normal.dot(r.at(hit.t).normalize()) > 0.99);
        }
        assert!(worst < 2.0 / res as f64, "{res}: {worst}");
        assert!(worst < last, "error did not fall at {res}: {worst} ≥ {last}");
        last = worst;
        assert_eq!(mesh.bytes(), mesh.positions.len() * 24 + mesh.triangles.len() * 12);
        assert!(mesh.timings.total_ms() > 0.0);
    }
}

#[test]
fn mesh_vertices_follow_the_deformation() {
    let sdf = SdfProgram::compile(&SdfNode::Box { half_extents: DVec3::new(0.5, 1.0, 0.1) }).unwrap();
    let twist = Deformer::Twist(TwistWarp { origin: DVec3::ZERO, axis: DVec3::Y, rate: 1.0 });
    let stack = DeformStack::new(vec![twist]);
    let mesh = DeformedMesh::build(&sdf, &stack, 48).unwrap();
    // At height y the plate's broad side (rest normal +Z) is turned by the twist.
    let y = 0.8f64;
    let axis = (stack.apply(DVec3::new(0.0, y, 1.0)) - DVec3::Y * y).normalize();
    assert!(axis.dot(DVec3::Z) < 0.8, "the twist turns the plate");
    let hit = mesh.trace(&ray(axis * 3.0 + DVec3::Y * y, DVec3::Y * y));
    assert_eq!(hit.outcome, Outcome::Hit);
    assert!((hit.t - 2.9).abs() < 0.03, "t = {}", hit.t);
    assert!(hit.normal.dot(axis) > 0.98, "normal {}", hit.normal);
}

#[test]
fn bad_mesh_input_is_an_error() {
    let sphere = SdfProgram::compile(&SdfNode::Sphere { radius: 1.0 }).unwrap();
    let identity = DeformStack::default();
    assert_eq!(DeformedMesh::build(&sphere, &identity, 1).err(), Some(MeshError::Resolution(1)));
    assert_eq!(DeformedMesh::build(&sphere, &identity, 5000).err(), Some(MeshError::Resolution(5000)));
    let plane = SdfProgram::compile(&SdfNode::Plane { normal: DVec3::Y, offset: 0.0 }).unwrap();
    assert_eq!(DeformedMesh::build(&plane, &identity, 32).err(), Some(MeshError::Unbounded));
}
