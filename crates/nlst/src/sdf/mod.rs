//! Signed distance fields: trees, their RON format, the compiled program and its
//! CPU interpreter.
//!
//! A shape is written as an [`SdfNode`] tree (in Rust with the builder methods, or
//! in a `.sdf.ron` file), checked by [`SdfNode::validate`], and compiled by
//! [`SdfProgram::compile`] into a flat program: opcodes ([`Op`], defined once) and
//! an `f32` constant pool. The CPU interpreter here and the WGSL interpreter of the
//! plugin execute that same encoding.
//!
//! Every node's value is 1-Lipschitz, so sphere tracing never steps through the
//! surface. Primitives marked *exact* return the Euclidean distance; *bound*
//! primitives a lower bound of it (same sign, never larger in magnitude).

mod error;
mod eval;
mod node;
mod opcode;
mod program;
mod specialised;

pub use error::SdfError;
pub use node::SdfNode;
pub(crate) use node::without_bom;
pub use opcode::{MAX_CONSTANTS, MAX_INSTRUCTIONS, MAX_STACK, Op, PRIMITIVE_HEADER_LEN, wgsl_definitions};
pub use program::{MAX_DETAIL_RANGE, SdfProgram};
pub use specialised::specialised_wgsl;
