//! Where each deformer kind's parameters lie among its floats, defined once:
//! `nlst::gpu::encode_layer` writes at these offsets (checking each as it
//! goes) and `deform.wgsl` reads them as the generated WGSL constants
//! `<KIND>_<FIELD>` (for example `TWIST_AXIS`), so the two cannot drift apart.
//! Offsets count floats from the layer's first; a field of length 0 marks
//! where a variable-length tail begins.

macro_rules! layer_layout {
    ($( $(#[$meta:meta])* $kind:ident { $( $field:ident : $len:expr ),* $(,)? } )*) => {
        $(
            $(#[$meta])*
            pub mod $kind {
                layer_layout!(@fields 0u32; $( $field : $len ),*);
            }
        )*

        /// The offsets as WGSL constants, `<KIND>_<FIELD>` and `<KIND>_LEN`.
        pub(crate) fn wgsl() -> String {
            let mut s = String::new();
            $(
                let mut at = 0u32;
                $(
                    s.push_str(&format!("const {}_{}: u32 = {}u;\n", stringify!($kind).to_uppercase(), stringify!($field), at));
                    at += $len;
                )*
                s.push_str(&format!("const {}_LEN: u32 = {}u;\n", stringify!($kind).to_uppercase(), at));
            )*
            s
        }
    };
    (@fields $at:expr; $field:ident : $len:expr $(, $rest:ident : $rest_len:expr)*) => {
        #[doc = concat!("Offset of `", stringify!($field), "`.")]
        pub const $field: u32 = $at;
        layer_layout!(@fields $at + $len; $($rest : $rest_len),*);
    };
    (@fields $at:expr;) => {
        /// Floats before any variable-length tail.
        pub const LEN: u32 = $at;
    };
}

layer_layout! {
    /// Twist: origin, unit axis, rate.
    twist { ORIGIN: 3, AXIS: 3, RATE: 1 }
    /// Bend: origin, frame columns e1 e2 e3, curvature, and the region's ramp
    /// (0: no region), start and end.
    bend { ORIGIN: 3, FRAME: 9, CURVATURE: 1, RAMP: 1, START: 1, END: 1 }
    /// Affine: linear part (columns), translation.
    affine { LINEAR: 9, TRANSLATION: 3 }
    /// Kelvinlet: brush kind, steps, term count, `b`, centre, the raw
    /// parameter (a 3×3 block), the grab's centre shift, then `(εᵢ, wᵢ)` per term.
    kelvinlet { BRUSH: 1, STEPS: 1, TERM_COUNT: 1, B: 1, CENTER: 3, RAW: 9, SHIFT: 3, TERMS: 0 }
    /// Skin: joint count, support, weight mode (0 bones, 1 volume), then the
    /// joints ([`joint`] each), then the volume if any ([`volume`]).
    skin { JOINT_COUNT: 1, SUPPORT: 1, MODE: 1, JOINTS: 0 }
    /// One joint of a skin: bone head and tail, matrix (columns), translation.
    joint { HEAD: 3, TAIL: 3, MATRIX: 9, TRANSLATION: 3 }
    /// A skin's weight volume, after its joints: min corner, cell, dims, then
    /// `SKIN_VOLUME_JOINTS` (joint, weight) pairs per vertex.
    volume { MIN: 3, CELL: 1, DIMS: 3, ENTRIES: 0 }
    /// Lattice: min and max corners, resolution, then the displacements.
    lattice { MIN: 3, MAX: 3, RESOLUTION: 3, DISPLACEMENTS: 0 }
}
