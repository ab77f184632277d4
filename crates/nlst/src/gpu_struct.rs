//! One definition of a struct that Rust writes and WGSL reads: `gpu_struct!`
//! declares the Rust struct and derives, from the same list of fields, its
//! words in WGSL's uniform-buffer layout and the WGSL declaration. A field
//! added, removed or reordered changes both; nothing is written twice.

/// A field type with a WGSL counterpart: the WGSL type, its alignment and
/// size in 4-byte words (WGSL's rules for the uniform address space), and
/// its words.
pub(crate) trait GpuField {
    const WGSL: &'static str;
    const ALIGN: usize;
    const WORDS: usize;
    fn put(&self, out: &mut [u32]);
}

impl GpuField for f32 {
    const WGSL: &'static str = "f32";
    const ALIGN: usize = 1;
    const WORDS: usize = 1;
    fn put(&self, out: &mut [u32]) {
        out[0] = self.to_bits();
    }
}

impl GpuField for u32 {
    const WGSL: &'static str = "u32";
    const ALIGN: usize = 1;
    const WORDS: usize = 1;
    fn put(&self, out: &mut [u32]) {
        out[0] = *self;
    }
}

impl GpuField for [u32; 2] {
    const WGSL: &'static str = "vec2<u32>";
    const ALIGN: usize = 2;
    const WORDS: usize = 2;
    fn put(&self, out: &mut [u32]) {
        out[..2].copy_from_slice(self);
    }
}

impl GpuField for [f32; 3] {
    const WGSL: &'static str = "vec3<f32>";
    const ALIGN: usize = 4;
    const WORDS: usize = 3;
    fn put(&self, out: &mut [u32]) {
        for (o, v) in out.iter_mut().zip(self) {
            *o = v.to_bits();
        }
    }
}

impl GpuField for [f32; 16] {
    const WGSL: &'static str = "mat4x4<f32>";
    const ALIGN: usize = 4;
    const WORDS: usize = 16;
    fn put(&self, out: &mut [u32]) {
        for (o, v) in out.iter_mut().zip(self) {
            *o = v.to_bits();
        }
    }
}

/// `at` rounded up to a multiple of `align`.
pub(crate) const fn align_up(at: usize, align: usize) -> usize {
    at.div_ceil(align) * align
}

/// `gpu_struct! { #[doc] pub struct Name as "WgslName", BYTES_CONST { #[doc] pub field: Type, ... } }`:
/// the struct, `Name::USED_WORDS`, `Name::to_words()` (BYTES / 4 words, the
/// rest zero) and `Name::wgsl()` (the fields, then padding to BYTES). A
/// struct larger than BYTES does not compile.
macro_rules! gpu_struct {
    (
        $(#[$meta:meta])*
        pub struct $name:ident as $wgsl:literal, $bytes:ident {
            $( $(#[$fmeta:meta])* pub $field:ident : $ty:ty, )*
        }
    ) => {
        $(#[$meta])*
        pub struct $name {
            $( $(#[$fmeta])* pub $field: $ty, )*
        }

        impl $name {
            /// Words the fields take, alignment included (the rest of the entry is padding).
            pub const USED_WORDS: usize = {
                let mut at = 0;
                $(
                    at = $crate::gpu_struct::align_up(at, <$ty as $crate::gpu_struct::GpuField>::ALIGN);
                    at += <$ty as $crate::gpu_struct::GpuField>::WORDS;
                )*
                assert!(at <= ($bytes / 4) as usize, "the fields do not fit the entry");
                at
            };

            /// The entry's bytes as words, in the layout of [`Self::wgsl`].
            pub fn to_words(&self) -> [u32; ($bytes / 4) as usize] {
                let _ = Self::USED_WORDS;
                let mut words = [0u32; ($bytes / 4) as usize];
                let mut at = 0;
                $(
                    at = $crate::gpu_struct::align_up(at, <$ty as $crate::gpu_struct::GpuField>::ALIGN);
                    <$ty as $crate::gpu_struct::GpuField>::put(&self.$field, &mut words[at..]);
                    at += <$ty as $crate::gpu_struct::GpuField>::WORDS;
                )*
                let _ = at;
                words
            }

            /// Each field's name and offset in words, as [`Self::to_words`] writes
            /// it (tests compare them with the WGSL compiler's offsets).
            pub fn field_offsets() -> Vec<(&'static str, usize)> {
                let mut offsets = Vec::new();
                let mut at = 0;
                $(
                    at = $crate::gpu_struct::align_up(at, <$ty as $crate::gpu_struct::GpuField>::ALIGN);
                    offsets.push((stringify!($field), at));
                    at += <$ty as $crate::gpu_struct::GpuField>::WORDS;
                )*
                let _ = at;
                offsets
            }

            /// The WGSL declaration matching [`Self::to_words`], padded to the entry size.
            pub fn wgsl() -> String {
                let mut s = format!("struct {} {{\n", $wgsl);
                $( s.push_str(&format!("    {}: {},\n", stringify!($field), <$ty as $crate::gpu_struct::GpuField>::WGSL)); )*
                let (mut at, total) = (Self::USED_WORDS, ($bytes / 4) as usize);
                while at % 4 != 0 && at < total {
                    s.push_str(&format!("    _pad{at}: u32,\n"));
                    at += 1;
                }
                if at < total {
                    s.push_str(&format!("    _reserved: array<vec4<u32>, {}>,\n", (total - at) / 4));
                }
                s.push_str("}\n");
                s
            }
        }
    };
}

pub(crate) use gpu_struct;
