//! Bad input gets a clear error naming the field and where it is, or a flagged
//! and finite result; never a panic.

use glam::DVec3;
use nlst::deform::{BendWarp, DeformStack, Deformer, Kelvinlet};
use nlst::frame::{Camera, Frame};
use nlst::hull::{DeformedHull, HullError, HullSettings, RestHull};
use nlst::scene::Scene;
use nlst::sdf::{SdfError, SdfNode, SdfProgram};
use nlst::trace::{Method, Outcome, Ray, TraceSettings, TraceTarget, trace};

fn parse_error(text: &str) -> SdfError {
    SdfNode::from_ron(text, "shape.sdf.ron").expect_err("must not parse")
}

#[test]
fn syntax_errors_give_file_line_and_column() {
    let e = parse_error("Union(children: [\n  Sphere(radius: 1.0),\n  Sphere(radius 2.0),\n])");
    let SdfError::Parse { origin, line, column, .. } = &e else { panic!("{e}") };
    assert_eq!((origin.as_str(), *line), ("shape.sdf.ron", 3));
    assert!(*column > 1);
    assert!(e.to_string().starts_with("shape.sdf.ron:3:"), "{e}");
}

#[test]
fn unknown_primitive_is_named_with_the_choices() {
    let e = parse_error("Union(children: [Sphere(radius: 1.0), Spere(radius: 1.0)])");
    let text = e.to_string();
    assert!(text.contains("Spere") && text.contains("Sphere") && text.starts_with("shape.sdf.ron:1:"), "{text}");
}

#[test]
fn missing_and_unknown_fields_are_named() {
    let e = parse_error("Torus(major_radius: 1.0)").to_string();
    assert!(e.contains("minor_radius"), "{e}");
    let e = parse_error("Sphere(radius: 1.0, colour: 3.0)").to_string();
    assert!(e.contains("colour"), "{e}");
}

#[test]
fn out_of_range_values_name_their_path() {
    let cases = [
        ("Sphere(radius: -1.0)", "Sphere.radius"),
        (
            "Union(children: [Sphere(radius: 1.0), Translate(offset: (0.0, 0.0, 0.0), child: Capsule(a: (0.0, 0.0, 0.0), b: (1.0, 0.0, 0.0), radius: NaN))])",
            "Union.children[1].Translate.child.Capsule.radius",
        ),
        ("Box(half_extents: (1.0, inf, 1.0))", "Box.half_extents"),
        ("RoundedBox(half_extents: (1.0, 0.5, 1.0), radius: 0.6)", "RoundedBox.radius"),
        ("Torus(major_radius: 0.5, minor_radius: 0.6)", "Torus.minor_radius"),
        ("Union(children: [])", "Union.children"),
        ("Scale(factor: 0.0, child: Sphere(radius: 1.0))", "Scale.factor"),
        ("Rotate(axis: (0.0, 0.0, 0.0), angle: 1.0, child: Sphere(radius: 1.0))", "Rotate.axis"),
        ("Plane(normal: (0.0, 0.0, 0.0), offset: 0.0)", "Plane.normal"),
    ];
    for (text, path) in cases {
        match parse_error(text) {
            SdfError::Invalid { path: p, message } => assert_eq!(p, path, "{text}: {message}"),
            e => panic!("{text}: expected a validation error, got {e}"),
        }
    }
}

#[test]
fn scene_errors_name_the_deformer_field() {
    let scene = |deformations: &str| {
        format!(
            "Scene(shape: Sphere(radius: 1.0), deformations: [{deformations}], camera: (eye: (0.0, 0.0, 4.0), target: (0.0, 0.0, 0.0)))"
        )
    };
    let e = Scene::from_ron(
        &scene("Kelvinlet((center: (0.0, 1.0, 0.0), radius: -0.5, brush: Grab(displacement: (0.0, 0.5, 0.0))))"),
        "s.ron",
    )
    .unwrap_err();
    assert_eq!(e.to_string().split(':').next().unwrap(), "deformations[0].Kelvinlet.radius", "{e}");
    let e = Scene::from_ron(&scene("Twist((origin: (0.0, 0.0, 0.0), axis: (0.0, 1.0, 0.0), rate: 1.0)), Twist((origin: (0.0, 0.0, 0.0), axis: (0.0, 1.0, 0.0), rate: NaN))"), "s.ron").unwrap_err();
    assert!(e.to_string().starts_with("deformations[1].Twist.rate"), "{e}");
    let e = Scene::from_ron(&scene("Lattice((min: (-1.0, -1.0, -1.0), max: (1.0, 1.0, 1.0), resolution: (2, 2, 2), moves: [(index: (2, 0, 0), offset: (0.1, 0.0, 0.0))]))"), "s.ron").unwrap_err();
    assert!(e.to_string().contains("moves[0].index"), "{e}");
    let e = Scene::from_ron(&scene("Skin((support: 0.5, joints: []))"), "s.ron").unwrap_err();
    assert!(e.to_string().starts_with("deformations[0].Skin.joints"), "{e}");
    let e = Scene::from_ron(
        "Scene(shape: Sphere(radius: -2.0), camera: (eye: (0.0, 0.0, 4.0), target: (0.0, 0.0, 0.0)))",
        "s.ron",
    )
    .unwrap_err();
    assert!(e.to_string().starts_with("shape.Sphere.radius"), "{e}");
    let e = Scene::from_ron(
        "Scene(shape: Sphere(radius: 1.0), camera: (eye: (0.0, 0.0, 0.0), target: (0.0, 0.0, 0.0)))",
        "s.ron",
    )
    .unwrap_err();
    assert!(e.to_string().contains("camera.target"), "{e}");
    let e = Scene::from_ron("Scene(shape: Sphere(radius: 1.0), camera: (eye: (0.0, 0.0, 4.0), target: (0.0, 0.0, 0.0)), trace: (tolerance: -1.0))", "s.ron").unwrap_err();
    assert!(e.to_string().contains("trace.tolerance"), "{e}");
}

#[test]
fn unbounded_shapes_and_bad_hull_settings_are_refused() {
    let plane = SdfProgram::compile(&SdfNode::plane(DVec3::Y, 0.0)).unwrap();
    assert_eq!(RestHull::build(&plane, &HullSettings::default()).unwrap_err(), HullError::Unbounded);
    let sphere = SdfProgram::compile(&SdfNode::sphere(1.0)).unwrap();
    let thin = HullSettings { cell_size: Some(0.1), margin: Some(0.1), ..Default::default() };
    assert!(matches!(RestHull::build(&sphere, &thin), Err(HullError::InvalidSettings { field: "margin", .. })));
    let fine = HullSettings { cell_size: Some(1e-4), ..Default::default() };
    assert!(matches!(RestHull::build(&sphere, &fine), Err(HullError::TooFine { .. })));
    let nan = HullSettings { cell_size: Some(f64::NAN), ..Default::default() };
    assert!(matches!(RestHull::build(&sphere, &nan), Err(HullError::InvalidSettings { field: "cell_size", .. })));
    for bad in [f64::NAN, -0.1, 1.5] {
        let settings = HullSettings { simplify_error: bad, ..Default::default() };
        let e = RestHull::build(&sphere, &settings).unwrap_err();
        assert!(matches!(e, HullError::InvalidSettings { field: "simplify_error", .. }), "{bad}: {e}");
        // Given straight to the decimation, the hull is kept as it is.
        let meshed = RestHull::build(&sphere, &HullSettings::default()).unwrap();
        assert_eq!(meshed.simplified(&sphere, &settings), meshed, "{bad}");
    }
    let meshed = RestHull::build(&sphere, &HullSettings::default()).unwrap();
    let decimated = meshed.simplified(&sphere, &HullSettings::default());
    let none = nlst::deform::DeformStack::default();
    let uncapped = DeformedHull::new(&decimated, &none, &HullSettings::default());
    for bad in [f64::NAN, -1.0, f64::INFINITY] {
        let settings = HullSettings { max_edge_cells: bad, ..Default::default() };
        let e = RestHull::build(&sphere, &settings).unwrap_err();
        assert!(matches!(e, HullError::InvalidSettings { field: "max_edge_cells", .. }), "{bad}: {e}");
        // Given straight to the subdivision: no limit on edges.
        assert_eq!(DeformedHull::capped(&decimated, &none, &settings).triangles, uncapped.triangles, "{bad}");
    }
}

#[test]
fn fold_over_pixels_are_flagged_finite_and_bounded() {
    let scene = Scene::load(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/foldover.ron")).unwrap().prepare().unwrap();
    for method in [Method::Nlst, Method::Inverse, Method::Reduced, Method::Reference] {
        let frame = scene.render(method, 96);
        let s = frame.summary();
        assert!(s.fold_overs > 100, "{method:?}: only {} fold-over pixels flagged", s.fold_overs);
        assert!(s.hits > 1000, "{method:?}: the unfolded part must still render ({} hits)", s.hits);
        for p in &frame.pixels {
            assert!(
                p.t.is_finite() && p.normal.is_finite() && p.stats.residual.is_finite(),
                "{method:?}: non-finite output {p:?}"
            );
            if method != Method::Reference {
                assert!(p.stats.steps <= scene.scene.trace.max_steps, "{method:?}: {} steps", p.stats.steps);
            }
        }
    }
}

#[test]
fn degenerate_rays_and_frames_do_not_panic() {
    let scene =
        Scene::load(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/grabbed_sphere.ron")).unwrap().prepare().unwrap();
    let target = scene.target();
    let settings = TraceSettings::default();
    for ray in [
        Ray { origin: DVec3::NAN, dir: DVec3::Z, pixel_angle: 0.01, pixel_width: 0.0 },
        Ray { origin: DVec3::new(0.0, 0.0, 5.0), dir: DVec3::ZERO, pixel_angle: 0.01, pixel_width: 0.0 },
        Ray { origin: DVec3::new(0.0, 0.0, 5.0), dir: -DVec3::Z, pixel_angle: f64::NAN, pixel_width: 0.0 },
        Ray { origin: DVec3::new(0.0, 0.0, 5.0), dir: -DVec3::Z, pixel_angle: 0.0, pixel_width: 0.0 },
    ] {
        for method in Method::ALL {
            let r = trace(&target, &ray, method, &settings);
            assert!(r.t.is_finite() && r.normal.is_finite(), "{method:?} {ray:?}: {r:?}");
            if !ray.origin.is_finite() || ray.dir == DVec3::ZERO {
                assert_eq!(r.outcome, Outcome::Failed);
            }
        }
    }
    let camera = Camera::look_at(DVec3::new(0.0, 0.0, 4.0), DVec3::ZERO);
    assert!(Frame::render(&target, &camera, 0, 0, Method::Nlst, &settings).pixels.is_empty());
    assert_eq!(Frame::render(&target, &camera, 1, 1, Method::Nlst, &settings).pixels.len(), 1);
}

#[test]
fn a_nan_deformation_built_in_code_is_caught() {
    let stack =
        DeformStack::new(vec![Deformer::Kelvinlet(Kelvinlet::grab(DVec3::ZERO, 0.5, DVec3::new(f64::NAN, 0.0, 0.0)))]);
    assert!(stack.validate().unwrap_err().path.contains("displacement"));
    // Even unvalidated, tracing through it is finite and flagged, not a hang.
    let sdf = SdfProgram::compile(&SdfNode::sphere(1.0)).unwrap();
    let rest = RestHull::build(&sdf, &HullSettings::default()).unwrap();
    let hull = DeformedHull::new(&rest, &stack, &HullSettings::default());
    let undeformed = DeformedHull::new(&rest, &DeformStack::default(), &HullSettings::default());
    let target = TraceTarget { sdf: &sdf, deformation: &stack, hull: &hull, rest_hull: &undeformed };
    let ray = Ray { origin: DVec3::new(0.0, 0.0, 4.0), dir: -DVec3::Z, pixel_angle: 0.01, pixel_width: 0.0 };
    for method in Method::ALL {
        let r = trace(&target, &ray, method, &TraceSettings::default());
        assert!(
            r.t.is_finite() && r.normal.is_finite() && r.outcome != Outcome::Hit || method == Method::Sphere,
            "{method:?}: {r:?}"
        );
    }
    let bend = BendWarp { origin: DVec3::ZERO, axis: DVec3::Y, toward: DVec3::Y, curvature: 1.0, region: None };
    assert!(bend.validate("b").unwrap_err().path.ends_with("toward"));
}

#[test]
fn skins_past_the_joint_limit_are_refused() {
    let joint = nlst::deform::SkinJoint { head: DVec3::ZERO, tail: DVec3::X, matrix: glam::DAffine3::IDENTITY };
    let skin = nlst::deform::LinearBlendSkin::from_bones(vec![joint; nlst::deform::MAX_SKIN_JOINTS + 1], 0.5);
    let e = DeformStack::new(vec![Deformer::Skin(skin)]).validate().unwrap_err();
    assert_eq!(e.path, "deformations[0].Skin.joints", "{e}");
}

#[test]
fn a_hull_over_the_triangle_cap_is_refused() {
    // Nested shells of a box: each onion doubles the surfaces, and at a fine
    // cell surface nets makes about 5 million triangles, more than the BVH's
    // links can index exactly on the GPU.
    let mut shells = SdfNode::cuboid(DVec3::splat(1.5));
    for thickness in [0.5, 0.25, 0.125, 0.0625] {
        shells = shells.onion(thickness);
    }
    let program = SdfProgram::compile(&shells).unwrap();
    let bounds = program.bounds();
    let cell = (bounds.max - bounds.min).max_element() / 246.0;
    let fine = HullSettings { cell_size: Some(cell), ..Default::default() };
    let e = RestHull::build(&program, &fine).unwrap_err();
    let HullError::TooManyTriangles { triangles } = e else { panic!("{e}") };
    assert!(triangles > nlst::hull::MAX_HULL_TRIANGLES, "{triangles}");
    assert!(e.to_string().contains("raise hull.cell_size"), "{e}");
    // The advice works: at twice the cell the same shells get a hull.
    let coarse = HullSettings { cell_size: Some(2.0 * cell), ..Default::default() };
    let hull = RestHull::build(&program, &coarse).unwrap();
    assert!(hull.triangles.len() <= nlst::hull::MAX_HULL_TRIANGLES);
}

#[test]
fn a_new_pose_is_checked_but_not_its_shared_weight_volume() {
    use nlst::deform::{LinearBlendSkin, SkinJoint, SkinWeights, WeightVolume};
    use std::sync::Arc;
    let joint = |x: f64| SkinJoint { head: DVec3::X * x, tail: DVec3::X * (x + 1.0), matrix: glam::DAffine3::IDENTITY };
    let bones = LinearBlendSkin::from_bones(vec![joint(0.0), joint(1.0)], 0.5);
    let volume = Arc::new(WeightVolume::bake(DVec3::splat(-0.5), DVec3::new(2.5, 0.5, 0.5), 8, |x| {
        bones.bone_weights(x).into_iter().map(|(j, w, _)| (j as u32, w)).collect()
    }));
    let skin = |weights: Arc<WeightVolume>, joints: Vec<SkinJoint>| {
        DeformStack::new(vec![Deformer::Skin(LinearBlendSkin {
            joints,
            support: 1.0,
            weights: SkinWeights::Volume(weights),
        })])
    };
    let rest = skin(volume.clone(), vec![joint(0.0), joint(1.0)]);
    rest.validate().unwrap();
    // A new pose of the same volume: fine.
    let mut bent = joint(1.0);
    bent.matrix = glam::DAffine3::from_rotation_z(0.4);
    skin(volume.clone(), vec![joint(0.0), bent]).validate_pose_of(&rest).unwrap();
    // Its joints are still checked.
    let mut broken = joint(1.0);
    broken.matrix.translation.y = f64::NAN;
    let e = skin(volume.clone(), vec![joint(0.0), broken]).validate_pose_of(&rest).unwrap_err();
    assert_eq!(e.path, "deformations[0].Skin.joints[1].matrix", "{e}");
    // Another volume is checked whole: one whose weights do not sum to one.
    let mut spoiled = (*volume).clone();
    spoiled.weights[3][0].1 = 2.0;
    let e = skin(Arc::new(spoiled), vec![joint(0.0), joint(1.0)]).validate_pose_of(&rest).unwrap_err();
    assert!(e.path.starts_with("deformations[0].Skin.weights.Volume"), "{e}");
    // The same volume over fewer joints is checked again: it names joint 1.
    let e = skin(volume, vec![joint(0.0)]).validate_pose_of(&rest).unwrap_err();
    assert!(e.path.starts_with("deformations[0].Skin.weights.Volume"), "{e}");
}
