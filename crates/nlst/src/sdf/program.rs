//! Compiling an [`SdfNode`] tree into the flat program both interpreters run.

use glam::{DAffine3, DMat3, DQuat, DVec3};

use super::opcode::{MAX_CONSTANTS, MAX_INSTRUCTIONS, MAX_STACK, Op, PRIMITIVE_HEADER_LEN};
use super::{SdfError, SdfNode};
use crate::math::Aabb;

/// A compiled SDF: instruction words and an `f32` constant pool (see
/// [`Op`] for the encoding), plus its rest-space bounds.
#[derive(Clone, Debug, PartialEq)]
pub struct SdfProgram {
    code: Vec<u32>,
    constants: Vec<f32>,
    stack_depth: usize,
    bounds: Aabb,
}

/// Where a subtree sits: world-to-local affine map and accumulated uniform scale.
#[derive(Clone, Copy)]
struct Frame {
    to_local: DAffine3,
    scale: f64,
}

struct Compiler {
    code: Vec<u32>,
    constants: Vec<f32>,
    depth: usize,
    max_depth: usize,
    /// The thinnest part seen: the smallest half extent of a primitive's
    /// bounds, or an onion's shell, in world units.
    finest: f64,
}

/// How much larger than its thinnest part a shape may be: the tracers' hit
/// thresholds have a floor of 1e-7 of the size (and f32 holds about 7
/// digits), so finer parts would be drawn wrong.
pub const MAX_DETAIL_RANGE: f64 = 1e6;

impl Compiler {
    fn emit(&mut self, op: Op, operands: &[f64]) {
        debug_assert_eq!(operands.len(), op.operand_count(), "{op:?}");
        self.code.push(op.encode(self.constants.len()));
        self.constants.extend(operands.iter().map(|&v| v as f32));
        self.depth = self.depth + 1 - op.pops();
        self.max_depth = self.max_depth.max(self.depth);
    }

    fn primitive(&mut self, op: Op, frame: Frame, params: &[f64], local_bounds: Aabb) -> Aabb {
        let m = frame.to_local.matrix3;
        let c = frame.to_local.translation;
        let mut operands = Vec::with_capacity(PRIMITIVE_HEADER_LEN + params.len());
        operands.extend_from_slice(&m.to_cols_array());
        operands.extend_from_slice(&c.to_array());
        operands.push(frame.scale);
        operands.extend_from_slice(params);
        self.emit(op, &operands);
        if !local_bounds.is_bounded() {
            return Aabb::EVERYTHING;
        }
        let half = (local_bounds.max - local_bounds.min) * 0.5;
        self.finest = self.finest.min(half.min_element() * frame.scale);
        let to_world = frame.to_local.inverse();
        Aabb::from_points(local_bounds.corners().map(|p| to_world.transform_point3(p)))
    }

    /// Compiles `node`; returns its world-space bounds.
    fn node(&mut self, node: &SdfNode, f: Frame) -> Aabb {
        let sym = |v: DVec3| Aabb { min: -v, max: v };
        match node {
            SdfNode::Sphere { radius } => self.primitive(Op::Sphere, f, &[*radius], sym(DVec3::splat(*radius))),
            SdfNode::Box { half_extents: b } => self.primitive(Op::Box, f, &b.to_array(), sym(*b)),
            SdfNode::RoundedBox { half_extents: b, radius } => {
                // A rounded box is the smaller box grown by the radius.
                let inner = *b - DVec3::splat(*radius);
                let bounds = self.primitive(Op::Box, f, &inner.to_array(), sym(*b));
                self.emit(Op::Round, &[radius * f.scale]);
                bounds
            }
            SdfNode::Capsule { a, b, radius } => {
                let local = Aabb::from_points([*a, *b]).expanded(*radius);
                self.primitive(Op::Capsule, f, &[a.x, a.y, a.z, b.x, b.y, b.z, *radius], local)
            }
            SdfNode::Cylinder { radius, half_height } => self.primitive(
                Op::Cylinder,
                f,
                &[*radius, *half_height],
                sym(DVec3::new(*radius, *half_height, *radius)),
            ),
            SdfNode::Torus { major_radius: r0, minor_radius: r1 } => {
                self.primitive(Op::Torus, f, &[*r0, *r1], sym(DVec3::new(r0 + r1, *r1, r0 + r1)))
            }
            SdfNode::Plane { normal, offset } => {
                let n = normal.normalize();
                self.primitive(Op::Plane, f, &[n.x, n.y, n.z, *offset], Aabb::EVERYTHING)
            }
            SdfNode::Cone { radius, height } => {
                self.primitive(Op::Cone, f, &[*radius, *height], sym(DVec3::new(*radius, height / 2.0, *radius)))
            }
            SdfNode::Ellipsoid { radii } => self.primitive(Op::Ellipsoid, f, &radii.to_array(), sym(*radii)),
            SdfNode::Union { children } => self.fold(children, f, Op::Union, &[], |a, b| a.union(&b)),
            SdfNode::Intersection { children } => {
                self.fold(children, f, Op::Intersection, &[], |a, b| a.intersection(&b))
            }
            SdfNode::SmoothUnion { k, children } => {
                // The smooth minimum lowers values by at most k/4: the surface grows by at most that.
                let grow = k * f.scale / 4.0;
                self.fold(children, f, Op::SmoothUnion, &[k * f.scale], |a, b| a.union(&b).expanded(grow))
            }
            SdfNode::SmoothIntersection { k, children } => {
                self.fold(children, f, Op::SmoothIntersection, &[k * f.scale], |a, b| a.intersection(&b))
            }
            SdfNode::Subtraction { base, subtract } => {
                let bounds = self.node(base, f);
                self.node(subtract, f);
                self.emit(Op::Subtraction, &[]);
                bounds
            }
            SdfNode::SmoothSubtraction { k, base, subtract } => {
                let bounds = self.node(base, f);
                self.node(subtract, f);
                self.emit(Op::SmoothSubtraction, &[k * f.scale]);
                bounds
            }
            SdfNode::Translate { offset, child } => {
                let to_local = DAffine3::from_translation(-*offset) * f.to_local;
                self.node(child, Frame { to_local, ..f })
            }
            SdfNode::Rotate { axis, angle, child } => {
                let r = DMat3::from_quat(DQuat::from_axis_angle(axis.normalize(), *angle));
                let to_local = DAffine3::from_mat3(r.transpose()) * f.to_local;
                self.node(child, Frame { to_local, ..f })
            }
            SdfNode::Scale { factor, child } => {
                let to_local = DAffine3::from_scale(DVec3::splat(1.0 / factor)) * f.to_local;
                self.node(child, Frame { to_local, scale: f.scale * factor })
            }
            SdfNode::Round { radius, child } => {
                let bounds = self.node(child, f);
                self.emit(Op::Round, &[radius * f.scale]);
                bounds.expanded(radius * f.scale)
            }
            SdfNode::Onion { thickness, child } => {
                let bounds = self.node(child, f);
                self.finest = self.finest.min(thickness * f.scale);
                self.emit(Op::Onion, &[thickness * f.scale]);
                bounds.expanded(thickness * f.scale)
            }
        }
    }

    fn fold(
        &mut self,
        children: &[SdfNode],
        f: Frame,
        op: Op,
        operands: &[f64],
        merge: impl Fn(Aabb, Aabb) -> Aabb,
    ) -> Aabb {
        let mut bounds = self.node(&children[0], f);
        for c in &children[1..] {
            let b = self.node(c, f);
            self.emit(op, operands);
            bounds = merge(bounds, b);
        }
        bounds
    }
}

impl SdfProgram {
    /// Validates and compiles a tree.
    pub fn compile(node: &SdfNode) -> Result<Self, SdfError> {
        node.validate()?;
        // Count first, so a huge tree is refused before it is compiled.
        let instructions = node.instruction_count();
        if instructions > MAX_INSTRUCTIONS {
            return Err(SdfError::TooLarge { what: "instructions", needed: instructions, limit: MAX_INSTRUCTIONS });
        }
        let mut c = Compiler { code: Vec::new(), constants: Vec::new(), depth: 0, max_depth: 0, finest: f64::INFINITY };
        let bounds = c.node(node, Frame { to_local: DAffine3::IDENTITY, scale: 1.0 });
        if c.max_depth > MAX_STACK {
            return Err(SdfError::TooDeep { needed: c.max_depth, limit: MAX_STACK });
        }
        if c.constants.len() > MAX_CONSTANTS {
            return Err(SdfError::TooLarge { what: "constants", needed: c.constants.len(), limit: MAX_CONSTANTS });
        }
        // Values are checked in the precision they are used in: transforms are
        // folded into each primitive, so nested scales can overflow f32.
        for (i, &word) in c.code.iter().enumerate() {
            let (v, offset) = Op::decode(word);
            let Some(op) = Op::from_u32(v) else { continue };
            if c.constants[offset..offset + op.operand_count()].iter().any(|v| !v.is_finite()) {
                return Err(SdfError::Invalid {
                    path: format!("shape (instruction {i}, {op:?})"),
                    message: "a parameter, with the transforms above it folded in, is beyond f32's range \
                              (|v| > 3.4e38): nested scales or offsets too large"
                        .to_string(),
                });
            }
        }
        let size = bounds.diagonal();
        if bounds.is_bounded() && size > MAX_DETAIL_RANGE * c.finest {
            return Err(SdfError::Invalid {
                path: "shape".to_string(),
                message: format!(
                    "spans {size:e} but has a part only {:e} thin: more than the {MAX_DETAIL_RANGE:e} range the \
                     tracers resolve (their thresholds are relative to the size); scale that part up or split the shape",
                    c.finest
                ),
            });
        }
        // Infinite bounds (a plane) are refused later, by the hull; finite ones
        // must stay where f32 holds their squares.
        let held = |v: DVec3| !v.is_finite() || v.abs().max_element() <= crate::math::MAX_COORDINATE;
        if !(held(bounds.min) && held(bounds.max)) {
            return Err(SdfError::Invalid {
                path: "shape".to_string(),
                message: format!(
                    "its bounds {} .. {} reach beyond ±{:e}, where f32 cannot hold their squares",
                    bounds.min,
                    bounds.max,
                    crate::math::MAX_COORDINATE
                ),
            });
        }
        Ok(SdfProgram { code: c.code, constants: c.constants, stack_depth: c.max_depth, bounds })
    }

    /// Where a GPU should trace this shape from, if not from its own origin:
    /// the centre of its bounds where that lies more than the shape's size
    /// away, since f32 coordinates there would lose detail the tracers'
    /// size-relative thresholds resolve (docs/design.md, "Rebased objects").
    /// The point is one f32 holds exactly, so a placement composed with the
    /// translation by it in f32 (the plugin's) holds it exactly too.
    pub fn rebase_origin(&self) -> Option<DVec3> {
        let size = self.size();
        let centre = self.bounds.center().as_vec3().as_dvec3();
        (self.bounds.is_bounded() && centre.is_finite() && centre.length() > size).then_some(centre)
    }

    /// The same shape in a space whose origin is `origin`: `f′(p) = f(p +
    /// origin)`. Each primitive's translation is recomputed in f64 (`M·origin
    /// + c`), so near the shape the program evaluates small numbers.
    pub fn rebased(&self, origin: DVec3) -> SdfProgram {
        let mut constants = self.constants.clone();
        for &word in &self.code {
            let (v, offset) = Op::decode(word);
            if !Op::from_u32(v).is_some_and(Op::is_primitive) {
                continue;
            }
            let m = DMat3::from_cols_array(&std::array::from_fn(|i| f64::from(constants[offset + i])));
            let c = DVec3::from_array(std::array::from_fn(|i| f64::from(constants[offset + 9 + i])));
            let moved = m * origin + c;
            for (i, v) in moved.to_array().into_iter().enumerate() {
                constants[offset + 9 + i] = v as f32;
            }
        }
        let bounds = if self.bounds.is_bounded() {
            Aabb { min: self.bounds.min - origin, max: self.bounds.max - origin }
        } else {
            self.bounds
        };
        SdfProgram { code: self.code.clone(), constants, stack_depth: self.stack_depth, bounds }
    }

    /// Rebuilds a program from its encoding (e.g. read back from a GPU buffer),
    /// checking every instruction: opcodes, operand ranges, stack balance.
    pub fn from_encoding(code: Vec<u32>, constants: Vec<f32>, bounds: Aabb) -> Result<Self, SdfError> {
        let bad = |i: usize, message: String| SdfError::Invalid { path: format!("code[{i}]"), message };
        let mut depth = 0usize;
        let mut max_depth = 0usize;
        for (i, &word) in code.iter().enumerate() {
            let (v, offset) = Op::decode(word);
            let op = Op::from_u32(v).ok_or_else(|| bad(i, format!("unknown opcode {v}")))?;
            if offset + op.operand_count() > constants.len() {
                return Err(bad(i, format!("{op:?} reads constants {offset}.. past the pool of {}", constants.len())));
            }
            if let Some(c) = constants[offset..offset + op.operand_count()].iter().find(|c| !c.is_finite()) {
                return Err(bad(i, format!("{op:?} has a non-finite constant {c}")));
            }
            if depth < op.pops() {
                return Err(bad(i, format!("{op:?} pops {} values from a stack of {depth}", op.pops())));
            }
            depth = depth + 1 - op.pops();
            max_depth = max_depth.max(depth);
        }
        if depth != 1 {
            return Err(bad(code.len(), format!("the program leaves {depth} values, not 1")));
        }
        if max_depth > MAX_STACK {
            return Err(SdfError::TooDeep { needed: max_depth, limit: MAX_STACK });
        }
        Ok(SdfProgram { code, constants, stack_depth: max_depth, bounds })
    }

    /// The instruction words.
    pub fn code(&self) -> &[u32] {
        &self.code
    }
    /// The constant pool.
    pub fn constants(&self) -> &[f32] {
        &self.constants
    }
    /// The deepest value stack the program uses (≤ [`MAX_STACK`]).
    pub fn stack_depth(&self) -> usize {
        self.stack_depth
    }
    /// Rest-space bounds of the surface; infinite for unbounded shapes.
    pub fn bounds(&self) -> Aabb {
        self.bounds
    }
    /// The diagonal of the bounds: the size errors are relative to.
    pub fn size(&self) -> f64 {
        self.bounds.diagonal()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transforms_fold_into_the_primitive() {
        let node = SdfNode::sphere(0.5).scale(2.0).translate(DVec3::new(3.0, 0.0, 0.0));
        let p = SdfProgram::compile(&node).unwrap();
        assert_eq!(p.code().len(), 1);
        assert!((p.distance(DVec3::new(3.0, 2.0, 0.0)) - 1.0).abs() < 1e-6);
        assert!((p.distance(DVec3::ZERO) - 2.0).abs() < 1e-6);
        let b = p.bounds();
        assert!(
            (b.min - DVec3::new(2.0, -1.0, -1.0)).length() < 1e-9
                && (b.max - DVec3::new(4.0, 1.0, 1.0)).length() < 1e-9
        );
    }

    #[test]
    fn a_rebased_program_is_the_shape_in_the_moved_space() {
        let far = DVec3::new(4.0e5, -3.0e5, 2.0e5);
        let node = SdfNode::torus(0.8, 0.25)
            .rotate(DVec3::new(1.0, 0.2, 0.0), 0.6)
            .smooth_union(SdfNode::capsule(DVec3::ZERO, DVec3::new(0.0, 1.2, 0.3), 0.2).scale(1.5), 0.1)
            .translate(far);
        let p = SdfProgram::compile(&node).unwrap();
        let origin = p.rebase_origin().expect("far from its origin");
        assert!((origin - far).length() < 2.0, "{origin}");
        assert_eq!(origin.as_vec3().as_dvec3(), origin, "a point f32 holds exactly");
        let r = p.rebased(origin);
        // Its bounds' centre is off zero by at most the rounding of the origin to f32.
        let rounding = f64::from(f32::EPSILON) * far.length();
        assert!(r.bounds().center().length() <= rounding, "{}", r.bounds().center());
        assert!((r.size() - p.size()).abs() < 1e-9);
        for x in [DVec3::ZERO, DVec3::new(0.7, 0.1, -0.3), DVec3::new(-1.0, 2.0, 0.5)] {
            let (a, b) = (p.distance(x + origin), r.distance(x));
            // The rebased constants are f32 roundings of small numbers, not of 4e5.
            assert!((a - b).abs() < 1e-6, "{x}: {a} against {b}");
        }
        // Near its origin a shape is not rebased.
        assert_eq!(SdfProgram::compile(&SdfNode::sphere(1.0).translate(DVec3::X * 0.5)).unwrap().rebase_origin(), None);
    }

    #[test]
    fn rounding_under_a_scale_is_scaled() {
        // 2·(box(p/2) − 0.1): the surface is 0.2 outside the doubled box.
        let node = SdfNode::cuboid(DVec3::splat(0.5)).round(0.1).scale(2.0);
        let p = SdfProgram::compile(&node).unwrap();
        assert!(p.distance(DVec3::new(1.2, 0.0, 0.0)).abs() < 1e-6);
    }

    #[test]
    fn encoding_round_trips_and_corruption_is_rejected() {
        let node = SdfNode::sphere(1.0).smooth_union(SdfNode::cuboid(DVec3::ONE).translate(DVec3::X), 0.2).onion(0.05);
        let p = SdfProgram::compile(&node).unwrap();
        let q = SdfProgram::from_encoding(p.code().to_vec(), p.constants().to_vec(), p.bounds()).unwrap();
        assert_eq!(p, q);
        let mut code = p.code().to_vec();
        code[0] = 99;
        assert!(SdfProgram::from_encoding(code, p.constants().to_vec(), p.bounds()).is_err());
        let code = p.code()[..1].to_vec();
        assert!(SdfProgram::from_encoding(code.clone(), p.constants()[..3].to_vec(), p.bounds()).is_err());
        let mut code = p.code().to_vec();
        code.pop();
        code.pop();
        assert!(SdfProgram::from_encoding(code, p.constants().to_vec(), p.bounds()).is_err());
    }

    #[test]
    fn too_deep_trees_are_refused() {
        let mut node = SdfNode::sphere(1.0);
        for i in 0..40 {
            node = SdfNode::sphere(1.0).translate(DVec3::X * i as f64).union(node);
            // Build right-deep so every level holds a value on the stack.
            node = SdfNode::Union { children: vec![SdfNode::sphere(0.5), node] };
        }
        assert!(matches!(SdfProgram::compile(&node), Err(SdfError::TooDeep { .. })));
    }
}
