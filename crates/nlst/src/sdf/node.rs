//! The SDF tree: what a user writes, in Rust or in RON.

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::SdfError;

/// A node of an SDF tree. Lengths are in the shape's rest-space units.
///
/// RON example (a `.sdf.ron` file holds one node):
/// ```ron
/// SmoothUnion(k: 0.2, children: [
///     Sphere(radius: 1.0),
///     Translate(offset: (0.0, 1.2, 0.0), child: Box(half_extents: (0.5, 0.3, 0.5))),
/// ])
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum SdfNode {
    /// Sphere at the origin. Exact.
    Sphere {
        /// Radius, > 0.
        radius: f64,
    },
    /// Axis-aligned box at the origin. Exact.
    Box {
        /// Half the size on each axis, each > 0.
        half_extents: DVec3,
    },
    /// Box with rounded edges; the outer size is `2·half_extents`. Exact.
    RoundedBox {
        /// Half the outer size on each axis, each > 0.
        half_extents: DVec3,
        /// Edge radius, in `[0, min(half_extents)]`.
        radius: f64,
    },
    /// The points within `radius` of the segment `a`–`b`. Exact.
    Capsule {
        /// One end of the segment.
        a: DVec3,
        /// The other end.
        b: DVec3,
        /// Radius, > 0.
        radius: f64,
    },
    /// Capped cylinder along Y, centred at the origin. Exact.
    Cylinder {
        /// Radius, > 0.
        radius: f64,
        /// Half the height, > 0.
        half_height: f64,
    },
    /// Torus around the Y axis. Exact.
    Torus {
        /// Distance from the axis to the tube's centre, > 0.
        major_radius: f64,
        /// Tube radius, in `(0, major_radius]`.
        minor_radius: f64,
    },
    /// Half-space `normal·p ≤ offset`. Exact, unbounded: intersect it with a
    /// bounded shape before tracing.
    Plane {
        /// Outward normal (normalised on compile), non-zero.
        normal: DVec3,
        /// Signed distance of the plane from the origin along `normal`.
        offset: f64,
    },
    /// Cone along Y: a disc of `radius` at `y = −height/2`, the apex at
    /// `y = +height/2`. Exact.
    Cone {
        /// Base radius, > 0.
        radius: f64,
        /// Height, > 0.
        height: f64,
    },
    /// Axis-aligned ellipsoid at the origin. Bound: outside `k₀(k₀ − 1)/k₁`
    /// with `k₀ = |p/r|`, `k₁ = |p/r²|` (exact at the surface), inside
    /// `(k₀ − 1)·min(r)`.
    Ellipsoid {
        /// Semi-axes, each > 0.
        radii: DVec3,
    },
    /// `min` of the children. Exact outside, bound inside.
    Union {
        /// At least one child.
        children: Vec<SdfNode>,
    },
    /// `max` of the children. Bound.
    Intersection {
        /// At least one child.
        children: Vec<SdfNode>,
    },
    /// `base` with `subtract` removed: `max(base, −subtract)`. Bound.
    Subtraction {
        /// The shape cut from.
        base: std::boxed::Box<SdfNode>,
        /// The shape cut away.
        subtract: std::boxed::Box<SdfNode>,
    },
    /// Union blended over width `k` (quadratic smooth minimum). Bound.
    SmoothUnion {
        /// Blend width, ≥ 0.
        k: f64,
        /// At least one child.
        children: Vec<SdfNode>,
    },
    /// Intersection blended over width `k`. Bound.
    SmoothIntersection {
        /// Blend width, ≥ 0.
        k: f64,
        /// At least one child.
        children: Vec<SdfNode>,
    },
    /// Subtraction blended over width `k`. Bound.
    SmoothSubtraction {
        /// Blend width, ≥ 0.
        k: f64,
        /// The shape cut from.
        base: std::boxed::Box<SdfNode>,
        /// The shape cut away.
        subtract: std::boxed::Box<SdfNode>,
    },
    /// The child moved by `offset`.
    Translate {
        /// Translation, finite.
        offset: DVec3,
        /// The shape moved.
        child: std::boxed::Box<SdfNode>,
    },
    /// The child rotated by `angle` radians about `axis`.
    Rotate {
        /// Rotation axis, non-zero (normalised on compile).
        axis: DVec3,
        /// Angle in radians.
        angle: f64,
        /// The shape rotated.
        child: std::boxed::Box<SdfNode>,
    },
    /// The child scaled uniformly by `factor` (`factor · f(p / factor)`, still
    /// a distance).
    Scale {
        /// Scale factor, > 0.
        factor: f64,
        /// The shape scaled.
        child: std::boxed::Box<SdfNode>,
    },
    /// The child grown by `radius` (`f − r`), which rounds its edges.
    Round {
        /// Growth, ≥ 0.
        radius: f64,
        /// The shape grown.
        child: std::boxed::Box<SdfNode>,
    },
    /// A shell of half-thickness `thickness` around the child's surface
    /// (`|f| − t`).
    Onion {
        /// Half the shell thickness, > 0.
        thickness: f64,
        /// The shape hollowed.
        child: std::boxed::Box<SdfNode>,
    },
}

fn bx(n: SdfNode) -> std::boxed::Box<SdfNode> {
    std::boxed::Box::new(n)
}

/// Builders, so that Rust code reads like the RON.
impl SdfNode {
    /// A sphere of `radius`.
    pub fn sphere(radius: f64) -> Self {
        SdfNode::Sphere { radius }
    }
    /// A box of `half_extents`.
    pub fn cuboid(half_extents: DVec3) -> Self {
        SdfNode::Box { half_extents }
    }
    /// A box of `half_extents` with edges rounded by `radius`.
    pub fn rounded_box(half_extents: DVec3, radius: f64) -> Self {
        SdfNode::RoundedBox { half_extents, radius }
    }
    /// A capsule around the segment `a`–`b`.
    pub fn capsule(a: DVec3, b: DVec3, radius: f64) -> Self {
        SdfNode::Capsule { a, b, radius }
    }
    /// A Y-axis cylinder.
    pub fn cylinder(radius: f64, half_height: f64) -> Self {
        SdfNode::Cylinder { radius, half_height }
    }
    /// A torus around the Y axis.
    pub fn torus(major_radius: f64, minor_radius: f64) -> Self {
        SdfNode::Torus { major_radius, minor_radius }
    }
    /// The half-space `normal·p ≤ offset`.
    pub fn plane(normal: DVec3, offset: f64) -> Self {
        SdfNode::Plane { normal, offset }
    }
    /// A Y-axis cone.
    pub fn cone(radius: f64, height: f64) -> Self {
        SdfNode::Cone { radius, height }
    }
    /// An axis-aligned ellipsoid.
    pub fn ellipsoid(radii: DVec3) -> Self {
        SdfNode::Ellipsoid { radii }
    }
    /// The union of `self` and `other` (flattening nested unions).
    pub fn union(self, other: SdfNode) -> Self {
        match self {
            SdfNode::Union { mut children } => {
                children.push(other);
                SdfNode::Union { children }
            }
            s => SdfNode::Union { children: vec![s, other] },
        }
    }
    /// The intersection of `self` and `other`.
    pub fn intersect(self, other: SdfNode) -> Self {
        SdfNode::Intersection { children: vec![self, other] }
    }
    /// `self` with `other` cut away.
    pub fn subtract(self, other: SdfNode) -> Self {
        SdfNode::Subtraction { base: bx(self), subtract: bx(other) }
    }
    /// The smooth union of `self` and `other` over width `k`.
    pub fn smooth_union(self, other: SdfNode, k: f64) -> Self {
        SdfNode::SmoothUnion { k, children: vec![self, other] }
    }
    /// The smooth intersection of `self` and `other` over width `k`.
    pub fn smooth_intersect(self, other: SdfNode, k: f64) -> Self {
        SdfNode::SmoothIntersection { k, children: vec![self, other] }
    }
    /// `self` with `other` smoothly cut away over width `k`.
    pub fn smooth_subtract(self, other: SdfNode, k: f64) -> Self {
        SdfNode::SmoothSubtraction { k, base: bx(self), subtract: bx(other) }
    }
    /// `self` moved by `offset`.
    pub fn translate(self, offset: DVec3) -> Self {
        SdfNode::Translate { offset, child: bx(self) }
    }
    /// `self` rotated by `angle` radians about `axis`.
    pub fn rotate(self, axis: DVec3, angle: f64) -> Self {
        SdfNode::Rotate { axis, angle, child: bx(self) }
    }
    /// `self` scaled by `factor`.
    pub fn scale(self, factor: f64) -> Self {
        SdfNode::Scale { factor, child: bx(self) }
    }
    /// `self` grown by `radius`.
    pub fn round(self, radius: f64) -> Self {
        SdfNode::Round { radius, child: bx(self) }
    }
    /// A shell of half-thickness `thickness` around `self`'s surface.
    pub fn onion(self, thickness: f64) -> Self {
        SdfNode::Onion { thickness, child: bx(self) }
    }

    /// Parses a tree from RON; `origin` names the source in errors.
    pub fn from_ron(text: &str, origin: &str) -> Result<Self, SdfError> {
        let node: SdfNode = ron::from_str(without_bom(text)).map_err(|e| SdfError::from_ron(origin, e))?;
        node.validate()?;
        Ok(node)
    }

    /// Writes the tree as pretty RON.
    pub fn to_ron(&self) -> String {
        ron::ser::to_string_pretty(self, ron::ser::PrettyConfig::default()).expect("SDF trees always serialise")
    }

    /// How many instructions the compiled program of this tree holds (counted
    /// without compiling it, so a huge tree is refused early).
    pub fn instruction_count(&self) -> usize {
        let all = |list: &[SdfNode]| {
            list.iter().map(SdfNode::instruction_count).fold(0usize, usize::saturating_add)
                + list.len().saturating_sub(1)
        };
        match self {
            SdfNode::RoundedBox { .. } => 2,
            SdfNode::Union { children }
            | SdfNode::Intersection { children }
            | SdfNode::SmoothUnion { children, .. }
            | SdfNode::SmoothIntersection { children, .. } => all(children),
            SdfNode::Subtraction { base, subtract } | SdfNode::SmoothSubtraction { base, subtract, .. } => {
                base.instruction_count().saturating_add(subtract.instruction_count()).saturating_add(1)
            }
            SdfNode::Translate { child, .. } | SdfNode::Rotate { child, .. } | SdfNode::Scale { child, .. } => {
                child.instruction_count()
            }
            SdfNode::Round { child, .. } | SdfNode::Onion { child, .. } => child.instruction_count().saturating_add(1),
            _ => 1,
        }
    }

    /// The variant's name as written in RON.
    pub fn kind(&self) -> &'static str {
        match self {
            SdfNode::Sphere { .. } => "Sphere",
            SdfNode::Box { .. } => "Box",
            SdfNode::RoundedBox { .. } => "RoundedBox",
            SdfNode::Capsule { .. } => "Capsule",
            SdfNode::Cylinder { .. } => "Cylinder",
            SdfNode::Torus { .. } => "Torus",
            SdfNode::Plane { .. } => "Plane",
            SdfNode::Cone { .. } => "Cone",
            SdfNode::Ellipsoid { .. } => "Ellipsoid",
            SdfNode::Union { .. } => "Union",
            SdfNode::Intersection { .. } => "Intersection",
            SdfNode::Subtraction { .. } => "Subtraction",
            SdfNode::SmoothUnion { .. } => "SmoothUnion",
            SdfNode::SmoothIntersection { .. } => "SmoothIntersection",
            SdfNode::SmoothSubtraction { .. } => "SmoothSubtraction",
            SdfNode::Translate { .. } => "Translate",
            SdfNode::Rotate { .. } => "Rotate",
            SdfNode::Scale { .. } => "Scale",
            SdfNode::Round { .. } => "Round",
            SdfNode::Onion { .. } => "Onion",
        }
    }

    /// Checks every parameter; the error's path names the node and field.
    pub fn validate(&self) -> Result<(), SdfError> {
        self.validate_at(String::new())
    }

    fn validate_at(&self, parent: String) -> Result<(), SdfError> {
        let here = if parent.is_empty() { self.kind().to_string() } else { format!("{parent}.{}", self.kind()) };
        let field = |name: &str| format!("{here}.{name}");
        let positive = |name: &str, v: f64| {
            check(field(name), v.is_finite() && v > 0.0, || format!("must be a finite number > 0, got {v}"))
        };
        let non_negative = |name: &str, v: f64| {
            check(field(name), v.is_finite() && v >= 0.0, || format!("must be a finite number >= 0, got {v}"))
        };
        let finite = |name: &str, v: f64| check(field(name), v.is_finite(), || format!("must be finite, got {v}"));
        let positive3 = |name: &str, v: DVec3| {
            check(field(name), v.is_finite() && v.min_element() > 0.0, || {
                format!("each component must be finite and > 0, got {v}")
            })
        };
        let finite3 = |name: &str, v: DVec3| check(field(name), v.is_finite(), || format!("must be finite, got {v}"));
        let nonzero3 = |name: &str, v: DVec3| {
            check(field(name), v.is_finite() && v.length() > 1e-12, || {
                format!("must be a finite non-zero vector, got {v}")
            })
        };
        let children = |list: &Vec<SdfNode>| -> Result<(), SdfError> {
            check(field("children"), !list.is_empty(), || "needs at least one child".to_string())?;
            list.iter().enumerate().try_for_each(|(i, c)| c.validate_at(format!("{here}.children[{i}]")))
        };
        let child = |name: &str, c: &SdfNode| c.validate_at(field(name));
        match self {
            SdfNode::Sphere { radius } => positive("radius", *radius),
            SdfNode::Box { half_extents } => positive3("half_extents", *half_extents),
            SdfNode::RoundedBox { half_extents, radius } => {
                positive3("half_extents", *half_extents)?;
                non_negative("radius", *radius)?;
                check(field("radius"), *radius <= half_extents.min_element(), || {
                    format!("must not exceed the smallest half extent {}, got {radius}", half_extents.min_element())
                })
            }
            SdfNode::Capsule { a, b, radius } => {
                finite3("a", *a)?;
                finite3("b", *b)?;
                positive("radius", *radius)
            }
            SdfNode::Cylinder { radius, half_height } => {
                positive("radius", *radius)?;
                positive("half_height", *half_height)
            }
            SdfNode::Torus { major_radius, minor_radius } => {
                positive("major_radius", *major_radius)?;
                positive("minor_radius", *minor_radius)?;
                check(field("minor_radius"), minor_radius <= major_radius, || {
                    format!(
                        "must not exceed major_radius {major_radius} (a self-intersecting torus is no distance field), got {minor_radius}"
                    )
                })
            }
            SdfNode::Plane { normal, offset } => {
                nonzero3("normal", *normal)?;
                finite("offset", *offset)
            }
            SdfNode::Cone { radius, height } => {
                positive("radius", *radius)?;
                positive("height", *height)
            }
            SdfNode::Ellipsoid { radii } => positive3("radii", *radii),
            SdfNode::Union { children: c } | SdfNode::Intersection { children: c } => children(c),
            SdfNode::SmoothUnion { k, children: c } | SdfNode::SmoothIntersection { k, children: c } => {
                non_negative("k", *k)?;
                children(c)
            }
            SdfNode::Subtraction { base, subtract } => {
                child("base", base)?;
                child("subtract", subtract)
            }
            SdfNode::SmoothSubtraction { k, base, subtract } => {
                non_negative("k", *k)?;
                child("base", base)?;
                child("subtract", subtract)
            }
            SdfNode::Translate { offset, child: c } => {
                finite3("offset", *offset)?;
                child("child", c)
            }
            SdfNode::Rotate { axis, angle, child: c } => {
                nonzero3("axis", *axis)?;
                finite("angle", *angle)?;
                child("child", c)
            }
            SdfNode::Scale { factor, child: c } => {
                positive("factor", *factor)?;
                child("child", c)
            }
            SdfNode::Round { radius, child: c } => {
                non_negative("radius", *radius)?;
                child("child", c)
            }
            SdfNode::Onion { thickness, child: c } => {
                positive("thickness", *thickness)?;
                child("child", c)
            }
        }
    }
}

fn check(path: String, ok: bool, message: impl FnOnce() -> String) -> Result<(), SdfError> {
    if ok { Ok(()) } else { Err(SdfError::Invalid { path, message: message() }) }
}

/// The text without a leading UTF-8 byte-order mark (editors on Windows write
/// one; it is not RON).
pub(crate) fn without_bom(text: &str) -> &str {
    text.strip_prefix('\u{feff}').unwrap_or(text)
}
