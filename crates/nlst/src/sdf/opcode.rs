//! The instruction set: the one definition of every opcode and layout, read by
//! the CPU interpreter and written into the WGSL interpreter by the plugin.
//!
//! An instruction is one `u32`: the opcode in the low 8 bits, the offset of its
//! operands in the constant pool in the high 24. The machine has a value stack;
//! a primitive pushes its distance, a binary operation pops two and pushes one,
//! a unary one rewrites the top.
//!
//! Primitives start their operands with a [`PRIMITIVE_HEADER_LEN`]-float header:
//! the world-to-local linear map (3×3, column-major, 9 floats), the translation
//! (3 floats; `local = M·p + c`), and the output scale `s` (the value is
//! `s · primitive(local)`; transforms above a primitive are folded into it at
//! compile time). Their own parameters follow, as listed per opcode.

/// Depth of the value stack both interpreters hold.
pub const MAX_STACK: usize = 16;

/// Most instructions a program may hold (primitives and operations).
pub const MAX_INSTRUCTIONS: usize = 1 << 16;

/// Most constants a program may hold: an instruction's operand offset has 24 bits.
pub const MAX_CONSTANTS: usize = 1 << 24;

/// Floats in front of every primitive's parameters: 9 (matrix) + 3
/// (translation) + 1 (output scale).
pub const PRIMITIVE_HEADER_LEN: usize = 13;

macro_rules! opcodes {
    ($($(#[$doc:meta])* $name:ident = $value:literal, $wgsl:literal, $operands:literal, $pops:literal;)*) => {
        /// An SDF program opcode. The discriminant is the encoded value.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        #[repr(u32)]
        pub enum Op {
            $($(#[$doc])* $name = $value,)*
        }

        impl Op {
            /// Every opcode, in encoding order.
            pub const ALL: &'static [Op] = &[$(Op::$name,)*];

            /// Decodes an opcode; `None` for an unknown value.
            pub fn from_u32(v: u32) -> Option<Op> {
                match v {
                    $($value => Some(Op::$name),)*
                    _ => None,
                }
            }

            /// Number of floats this instruction reads from the constant pool.
            pub const fn operand_count(self) -> usize {
                match self {
                    $(Op::$name => $operands,)*
                }
            }

            /// How many values the instruction pops (it always pushes one).
            pub const fn pops(self) -> usize {
                match self {
                    $(Op::$name => $pops,)*
                }
            }

            /// The name used for the WGSL constant, e.g. `OP_SMOOTH_UNION`.
            pub const fn wgsl_name(self) -> &'static str {
                match self {
                    $(Op::$name => $wgsl,)*
                }
            }
        }
    };
}

opcodes! {
    /// `|p| − r`. Operands: header, `r`.
    Sphere = 1, "OP_SPHERE", 14, 0;
    /// Box of half extents `b`. Operands: header, `bx, by, bz`.
    Box = 2, "OP_BOX", 16, 0;
    /// Segment `a`–`b` of radius `r`. Operands: header, `ax, ay, az, bx, by, bz, r`.
    Capsule = 3, "OP_CAPSULE", 20, 0;
    /// Y-axis cylinder. Operands: header, `r, half_height`.
    Cylinder = 4, "OP_CYLINDER", 15, 0;
    /// Torus in the XZ plane. Operands: header, `major, minor`.
    Torus = 5, "OP_TORUS", 15, 0;
    /// Half-space `n·p − d`. Operands: header, `nx, ny, nz, d`.
    Plane = 6, "OP_PLANE", 17, 0;
    /// Y-axis cone, base radius `r` at `−h/2`, apex at `+h/2`. Operands: header, `r, h`.
    Cone = 7, "OP_CONE", 15, 0;
    /// Ellipsoid bound. Operands: header, `rx, ry, rz`.
    Ellipsoid = 8, "OP_ELLIPSOID", 16, 0;
    /// `min(a, b)`.
    Union = 16, "OP_UNION", 0, 2;
    /// `max(a, b)`.
    Intersection = 17, "OP_INTERSECTION", 0, 2;
    /// `max(a, −b)`.
    Subtraction = 18, "OP_SUBTRACTION", 0, 2;
    /// Quadratic smooth minimum. Operands: `k`.
    SmoothUnion = 19, "OP_SMOOTH_UNION", 1, 2;
    /// Quadratic smooth maximum. Operands: `k`.
    SmoothIntersection = 20, "OP_SMOOTH_INTERSECTION", 1, 2;
    /// Smooth `max(a, −b)`. Operands: `k`.
    SmoothSubtraction = 21, "OP_SMOOTH_SUBTRACTION", 1, 2;
    /// `v − r`. Operands: `r`.
    Round = 24, "OP_ROUND", 1, 1;
    /// `|v| − t`. Operands: `t`.
    Onion = 25, "OP_ONION", 1, 1;
}

impl Op {
    /// Whether the instruction is a primitive (pushes a value, reads a header).
    pub const fn is_primitive(self) -> bool {
        self.pops() == 0
    }

    /// Packs the opcode and its constant offset into one instruction word.
    /// Offsets must be below [`MAX_CONSTANTS`]: [`super::SdfProgram::compile`]
    /// refuses larger programs before any is encoded.
    pub fn encode(self, offset: usize) -> u32 {
        self as u32 | ((offset.min(MAX_CONSTANTS - 1) as u32) << 8)
    }

    /// Splits an instruction word into opcode value and constant offset.
    pub fn decode(word: u32) -> (u32, usize) {
        (word & 0xff, (word >> 8) as usize)
    }
}

/// The WGSL declarations of the instruction set (`const OP_SPHERE: u32 = 1u;`
/// and the layout constants), generated from this file so that the shader
/// interpreter never holds a hand-copied number.
pub fn wgsl_definitions() -> String {
    let mut out = String::from("// Generated by nlst::sdf::wgsl_definitions: do not edit.\n");
    for &op in Op::ALL {
        out.push_str(&format!("const {}: u32 = {}u;\n", op.wgsl_name(), op as u32));
    }
    out.push_str(&format!("const SDF_MAX_STACK: u32 = {MAX_STACK}u;\n"));
    out.push_str(&format!("const SDF_PRIMITIVE_HEADER_LEN: u32 = {PRIMITIVE_HEADER_LEN}u;\n"));
    // How many values each opcode pops (0 a primitive, 1 unary, 2 binary),
    // from the table above; an unknown opcode is SDF_UNKNOWN_OP.
    out.push_str("const SDF_UNKNOWN_OP: u32 = 255u;\n");
    out.push_str("fn sdf_op_pops(op: u32) -> u32 {\n    switch op {\n");
    for pops in 0..=2 {
        let ops: Vec<String> =
            Op::ALL.iter().filter(|op| op.pops() == pops).map(|op| op.wgsl_name().to_string()).collect();
        out.push_str(&format!("        case {}: {{ return {pops}u; }}\n", ops.join(", ")));
    }
    out.push_str("        default: { return SDF_UNKNOWN_OP; }\n    }\n}\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wgsl_definitions_name_every_opcode_once() {
        let wgsl = wgsl_definitions();
        for &op in Op::ALL {
            let line = format!("const {}: u32 = {}u;", op.wgsl_name(), op as u32);
            assert_eq!(wgsl.matches(&line).count(), 1, "{line}");
        }
        let mut names: Vec<_> = Op::ALL.iter().map(|op| op.wgsl_name()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), Op::ALL.len());
    }

    #[test]
    fn every_opcode_round_trips_and_primitives_carry_the_header() {
        for &op in Op::ALL {
            assert_eq!(Op::from_u32(op as u32), Some(op));
            let (v, off) = Op::decode(op.encode(1234));
            assert_eq!((v, off), (op as u32, 1234));
            if op.is_primitive() {
                assert!(op.operand_count() > PRIMITIVE_HEADER_LEN, "{op:?}");
            }
        }
        assert_eq!(Op::from_u32(0), None);
    }
}
