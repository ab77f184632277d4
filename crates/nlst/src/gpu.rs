//! The GPU encoding of one traced object: everything a shader reads, packed into
//! one `u32` and one `f32` array with a [`GpuLayout`] of offsets, plus the WGSL
//! declarations of every constant and of the layout struct. Generated here, once,
//! so the WGSL interpreters never hold a hand-copied number.

use crate::deform::{DeformStack, Deformer, KelvinletBrush, SkinWeights};
use crate::hull::DeformedHull;
use crate::sdf::{SdfProgram, wgsl_definitions};
use crate::trace::Outcome;

/// Hull crossings a GPU ray walks through within one segment (nested parts of
/// the hull), at most; the CPU walks all. The GPU finds them one at a time,
/// nearest first, so no ray keeps an array of them.
pub const MAX_CROSSINGS: u32 = 64;
/// Hull segments a GPU ray traces, at most.
pub const MAX_SEGMENTS: u32 = 16;
/// BVH primitives per refit chunk: the refit boxes each chunk of the
/// primitive order first, then each node from the chunks inside its run and
/// at most two partial chunks, so no invocation loops over more than
/// `2·REFIT_CHUNK` triangles plus `prims / REFIT_CHUNK` chunk boxes (one loop
/// over a large node's whole run, 10⁵ triangles and more, came back short on
/// lavapipe: hull_update.wgsl).
pub const REFIT_CHUNK: u32 = 1024;

/// The GPU's BVH nodes carry their walk links (escape, first child or first
/// primitive) in the spare `w` of their boxes' corners, as `f32`
/// (hull_update.wgsl `refit_nodes`), which holds every index below this
/// exactly. A hull has at most [`crate::hull::MAX_HULL_TRIANGLES`]
/// triangles, so fewer than twice as many nodes.
pub const BVH_LINKS_EXACT_BELOW: u32 = 1 << 24;
const _: () = assert!(2 * crate::hull::MAX_HULL_TRIANGLES as u64 <= BVH_LINKS_EXACT_BELOW as u64);

/// A traced pixel's info word holds its outcome in bits 0..8, the hull segment
/// of the hit in bits 8..24, and this bit where NLST stepped across a jump in
/// `J` with a forced substep ([`crate::trace::TraceStats::forced_steps`]).
pub const INFO_FORCED_BIT: u32 = 1 << 24;

/// The info word's bit where the pixel's first segment came from the
/// rasterised hull, or the raster showed that the ray meets no hull
/// triangle (no BVH walk: [`GpuTraceParams::raster_starts`]).
pub const INFO_RASTER_BIT: u32 = 1 << 25;

/// The info word's bit where the raster decided the pixel's whole ray (one
/// segment, nothing behind it) and the tracer without the BVH walk traced it.
pub const INFO_DECIDED_BIT: u32 = 1 << 26;

/// The info word's bit of a *fringe*: a miss whose ray passed within a pixel
/// footprint of the surface ([`crate::trace::Closest`]); its hit word then
/// holds the closest approach's world `t` and distance in footprints, which
/// the composite turns into the silhouette's coverage.
pub const INFO_FRINGE_BIT: u32 = 1 << 27;

/// In the rasterised hull's images (`hull_raster.wgsl`), the bit that marks
/// an entry; the other bits hold a triangle index plus one.
pub const RASTER_ENTRY_BIT: u32 = 1 << 31;

/// The words of the pixel lists of a view `width` × `height` pixels
/// (`pixel_lists.wgsl`): two counts, a slot per pixel for each of the two
/// lists, then a word per 4×2 block of pixels.
pub fn pixel_list_words(width: u32, height: u32) -> u64 {
    pixel_list_blocks_start(width, height) + width.div_ceil(4) as u64 * height.div_ceil(2) as u64
}

/// Where the blocks' words start in the pixel lists (`pixel_lists.wgsl`
/// `block_masks_start`), in words: the part cleared before each object
/// with the counts.
pub fn pixel_list_blocks_start(width: u32, height: u32) -> u64 {
    2 + 2 * width as u64 * height as u64
}

/// Floats of a deformer stack that the tracer reads from a uniform buffer
/// instead of the object's storage buffer (16 KiB): lavapipe reads a storage
/// buffer inside a loop one invocation at a time, a uniform buffer as one
/// gather (docs/design.md, "Where lavapipe spends its time"). Larger stacks
/// (skin weight volumes, fine lattices) stay in storage.
pub const LAYER_UNIFORM_FLOATS: u32 = 4096;

/// The bit of a tracer key ([`GpuObject::tracer_key`]) that says the
/// object's layer floats are in the uniform buffer (shader def
/// `NLST_LAYERS_UNIFORM`); the other bits are its deformer kinds.
pub const LAYERS_IN_UNIFORM_BIT: u32 = 1 << 31;

/// The gradient stencil step on the GPU for a shape of `size`: f32 needs a
/// coarser step than the CPU's f64 one.
pub fn gpu_gradient_step(size: f64) -> f32 {
    (1e-4 * size) as f32
}

/// Little-endian bytes of words, as buffers are uploaded.
pub fn u32_bytes(words: &[u32]) -> Vec<u8> {
    words.iter().flat_map(|w| w.to_le_bytes()).collect()
}

/// Little-endian bytes of floats, as buffers are uploaded.
pub fn f32_bytes(floats: &[f32]) -> Vec<u8> {
    floats.iter().flat_map(|w| w.to_le_bytes()).collect()
}

#[path = "gpu_layer_layout.rs"]
pub mod layer_layout;
#[path = "gpu_specialised_stack.rs"]
mod specialised_stack;
pub use specialised_stack::{WRITTEN_OUT_LATTICE_POINTS, specialised_stack_wgsl};

/// Deformer kinds as the GPU sees them.
pub mod deformer_kind {
    /// [`crate::deform::Kelvinlet`].
    pub const KELVINLET: u32 = 1;
    /// [`crate::deform::LinearBlendSkin`].
    pub const SKIN: u32 = 2;
    /// [`crate::deform::FfdLattice`].
    pub const LATTICE: u32 = 3;
    /// [`crate::deform::TwistWarp`].
    pub const TWIST: u32 = 4;
    /// [`crate::deform::BendWarp`].
    pub const BEND: u32 = 5;
    /// An affine layer.
    pub const AFFINE: u32 = 6;
}

/// Every deformer kind with the name its shader def uses
/// (`NLST_NO_<NAME>` leaves the kind out of a pipeline).
pub const DEFORMER_KINDS: [(u32, &str); 6] = [
    (deformer_kind::KELVINLET, "KELVINLET"),
    (deformer_kind::SKIN, "SKIN"),
    (deformer_kind::LATTICE, "LATTICE"),
    (deformer_kind::TWIST, "TWIST"),
    (deformer_kind::BEND, "BEND"),
    (deformer_kind::AFFINE, "AFFINE"),
];

/// Kelvinlet brush kinds as the GPU sees them.
pub mod brush_kind {
    /// Grab.
    pub const GRAB: u32 = 0;
    /// Twist.
    pub const TWIST: u32 = 1;
    /// Scale.
    pub const SCALE: u32 = 2;
    /// Pinch.
    pub const PINCH: u32 = 3;
}

macro_rules! gpu_layout {
    ($($(#[$doc:meta])* $field:ident,)*) => {
        /// Offsets (in elements) and counts of each part of an object's arrays.
        /// The WGSL struct `GpuLayout` has the same fields in the same order.
        #[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
        #[repr(C)]
        pub struct GpuLayout {
            $($(#[$doc])* pub $field: u32,)*
        }

        impl GpuLayout {
            /// The fields as an array, in declaration order (for upload).
            pub fn to_words(&self) -> Vec<u32> {
                vec![$(self.$field,)*]
            }

            /// The WGSL declaration of the struct.
            pub fn wgsl() -> String {
                let mut s = String::from("struct GpuLayout {\n");
                $(s.push_str(concat!("    ", stringify!($field), ": u32,\n"));)*
                s.push_str("}\n");
                s
            }
        }
    };
}

gpu_layout! {
    /// First SDF instruction in `words`.
    sdf_code,
    /// Number of SDF instructions.
    sdf_code_len,
    /// First SDF constant in `floats`.
    sdf_consts,
    /// First deformer header `(kind, float offset from deform_floats)` pair in `words`.
    deform_layers,
    /// Number of deformer layers.
    deform_layer_count,
    /// First deformer parameter in `floats` (the tail: rewritten when the stack moves).
    deform_floats,
    /// Number of deformer parameters.
    deform_floats_len,
    /// First hull rest vertex (3 floats each) in `floats`.
    hull_rest,
    /// Number of hull vertices; the deformed vertices are the first this many
    /// entries of the `deformed` buffer, the node boxes follow.
    hull_vertex_count,
    /// First triangle (3 indices each) in `words`.
    hull_triangles,
    /// Number of triangles.
    hull_triangle_count,
    /// First BVH node `(prim_count, first_index)` pair in `words`.
    bvh_nodes,
    /// First BVH node primitive run `(start, end)` in `words` (for the refit).
    bvh_ranges,
    /// Number of BVH nodes.
    bvh_node_count,
    /// First BVH primitive index in `words`.
    bvh_prims,
    /// Number of BVH primitive indices; the refit's chunks of
    /// [`REFIT_CHUNK`] of them follow the node boxes in `deformed`.
    bvh_prim_count,
    /// First BVH escape link (the stackless walk's next node) in `words`.
    bvh_escape,
    /// The hull's margin δ ([`DeformedHull::margin`]) in `floats`: the
    /// start's Newton step is cut to a part of it
    /// ([`crate::trace::START_STEP_OF_MARGIN`]).
    hull_margin,
}

/// A deformer stack as the GPU reads it: per layer a `(kind, float offset)`
/// header, and the parameters. Re-encoded whenever a parameter changes (a
/// moving effector, a posed skin): a few hundred floats, no hull work.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GpuStack {
    /// `(kind, offset into floats)` per layer.
    pub headers: Vec<u32>,
    /// Every layer's parameters.
    pub floats: Vec<f32>,
    /// The float ranges `[start, end)` that a new pose of the same assets
    /// leaves as they are: each skin's weight volume entries. A renderer
    /// that knows they did not change (`DeformStack::keeps_volumes_of`)
    /// writes only the rest.
    pub fixed: Vec<(u32, u32)>,
}

impl GpuStack {
    /// Its layers' structure ([`LayerStructure`]), first layer first.
    pub fn layer_structure(&self) -> Vec<LayerStructure> {
        layer_structure(&self.headers, &self.floats)
    }

    /// Encodes `stack`.
    pub fn encode(stack: &DeformStack) -> Self {
        let mut s = GpuStack::default();
        for layer in &stack.layers {
            s.headers.push(kind(layer));
            s.headers.push(s.floats.len() as u32);
            if let Some((start, end)) = encode_layer(layer, &mut s.floats) {
                s.fixed.push((start as u32, end as u32));
            }
        }
        s
    }

    /// Re-encodes in place `stack`, a new pose of the stack this encodes
    /// with the same weight volumes (`DeformStack::keeps_volumes_of`): every
    /// float but the volumes' entries ([`Self::fixed`]), which are neither
    /// encoded nor copied again (a glTF character's are hundreds of
    /// kilobytes). False, and `self` unchanged, where `stack`'s encoding
    /// would not have this one's layout: encode it anew then.
    pub fn repose(&mut self, stack: &DeformStack) -> bool {
        // Each layer's floats but its volume's entries, and where they go.
        let (mut posed, mut pieces) = (Vec::new(), Vec::new());
        let (mut headers, mut fixed, mut at) = (Vec::new(), Vec::new(), 0);
        for layer in &stack.layers {
            headers.extend([kind(layer), at as u32]);
            let start = posed.len();
            let entries = encode_layer_with(layer, &mut posed, false);
            let len = posed.len() - start;
            pieces.push((at, start, len));
            at += len;
            if let Some((first, end)) = entries {
                fixed.push((at as u32, (at + end - first) as u32));
                at += end - first;
            }
        }
        if headers != self.headers || fixed != self.fixed || at != self.floats.len() {
            return false;
        }
        for (at, start, len) in pieces {
            self.floats[at..at + len].copy_from_slice(&posed[start..start + len]);
        }
        true
    }

    /// The float ranges outside [`Self::fixed`], in order: what a new pose
    /// of the same weight volumes changes.
    pub fn posed_spans(&self) -> Vec<(u32, u32)> {
        let mut spans = Vec::new();
        let mut at = 0;
        for &(start, end) in &self.fixed {
            if start > at {
                spans.push((at, start));
            }
            at = at.max(end);
        }
        if (at as usize) < self.floats.len() {
            spans.push((at, self.floats.len() as u32));
        }
        spans
    }
}

/// One object, encoded: the shape, the hull's rest vertices and topology (these
/// change only with the shape or the hull's detail) and the deformer stack
/// (its floats last, so a new pose of the same stack rewrites only the tail).
/// The deformed vertices and BVH boxes are not here: the GPU computes them
/// from the rest vertices and the stack (`hull_update.wgsl`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GpuObject {
    /// Where each part starts.
    pub layout: GpuLayout,
    /// Instructions, triangles, BVH topology, deformer headers.
    pub words: Vec<u32>,
    /// Constants, rest vertices, deformer parameters.
    pub floats: Vec<f32>,
}

impl GpuObject {
    /// Bytes the object takes on the GPU: its words, floats, layout and the
    /// deformed vertices and boxes the GPU writes.
    pub fn byte_size(&self) -> usize {
        4 * (self.words.len() + self.floats.len() + self.layout.to_words().len()) + 16 * self.deformed_len()
    }

    /// Entries (`vec4<f32>`) of the GPU-written `deformed` buffer: a vertex each
    /// (w: 1 when finite), then two per BVH node (its box's corners, their w
    /// its walk links: [`BVH_LINKS_EXACT_BELOW`]), then two per refit chunk.
    pub fn deformed_len(&self) -> usize {
        (self.layout.hull_vertex_count + 2 * self.layout.bvh_node_count + 2 * self.refit_chunks()).max(1) as usize
    }

    /// Chunks of [`REFIT_CHUNK`] BVH primitives the refit boxes first.
    pub fn refit_chunks(&self) -> u32 {
        self.layout.bvh_prim_count.div_ceil(REFIT_CHUNK)
    }

    /// Encodes a shape, its deformation stack and its hull's rest vertices,
    /// triangles and BVH topology.
    pub fn encode(sdf: &SdfProgram, stack: &DeformStack, hull: &DeformedHull) -> Self {
        let mut o = GpuObject::default();
        o.layout.sdf_code = o.words.len() as u32;
        o.layout.sdf_code_len = sdf.code().len() as u32;
        o.words.extend_from_slice(sdf.code());
        o.layout.sdf_consts = o.floats.len() as u32;
        o.floats.extend_from_slice(sdf.constants());
        let f = |v: glam::DVec3| [v.x as f32, v.y as f32, v.z as f32];
        o.layout.hull_rest = o.floats.len() as u32;
        o.layout.hull_vertex_count = hull.rest.len() as u32;
        o.floats.extend(hull.rest.iter().flat_map(|&v| f(v)));
        o.layout.hull_margin = o.floats.len() as u32;
        o.floats.push(hull.margin as f32);
        o.layout.hull_triangles = o.words.len() as u32;
        o.layout.hull_triangle_count = hull.triangles.len() as u32;
        o.words.extend(hull.triangles.iter().flatten());
        let bvh = hull.bvh();
        o.layout.bvh_nodes = o.words.len() as u32;
        o.layout.bvh_node_count = bvh.nodes.len() as u32;
        o.words.extend(bvh.nodes.iter().flat_map(|n| [n.prim_count, n.first_index]));
        o.layout.bvh_ranges = o.words.len() as u32;
        o.words.extend(bvh.ranges.iter().flatten());
        o.layout.bvh_prims = o.words.len() as u32;
        o.layout.bvh_prim_count = bvh.prims.len() as u32;
        o.words.extend(&bvh.prims);
        o.layout.bvh_escape = o.words.len() as u32;
        o.words.extend(&bvh.escape);
        let encoded = GpuStack::encode(stack);
        o.layout.deform_layers = o.words.len() as u32;
        o.layout.deform_layer_count = stack.layers.len() as u32;
        o.words.extend(&encoded.headers);
        o.layout.deform_floats = o.floats.len() as u32;
        o.layout.deform_floats_len = encoded.floats.len() as u32;
        o.floats.extend(&encoded.floats);
        // An empty storage buffer is an invalid binding.
        o.words.push(0);
        o.floats.push(0.0);
        o
    }

    /// The shape's instruction words and constants (what a specialised
    /// tracer is generated from, [`crate::sdf::specialised_wgsl`]).
    pub fn sdf_program(&self) -> (&[u32], &[f32]) {
        let l = &self.layout;
        let code = self.words.get(l.sdf_code as usize..(l.sdf_code + l.sdf_code_len) as usize).unwrap_or(&[]);
        let constants = self.floats.get(l.sdf_consts as usize..l.hull_rest as usize).unwrap_or(&[]);
        (code, constants)
    }

    /// The kinds of deformer layer in this object's stack, as bits `1 << kind`.
    pub fn deformer_kinds(&self) -> u32 {
        let l = &self.layout;
        (0..l.deform_layer_count)
            .fold(0, |mask, i| mask | 1u32 << self.words[(l.deform_layers + 2 * i) as usize].min(30))
    }

    /// Whether the tracer reads this object's layer floats from the uniform
    /// buffer: it has layers, and they fit [`LAYER_UNIFORM_FLOATS`].
    pub fn layers_in_uniform(&self) -> bool {
        self.layout.deform_layer_count > 0 && self.layout.deform_floats_len <= LAYER_UNIFORM_FLOATS
    }

    /// What picks its tracer: its [`Self::deformer_kinds`], with
    /// [`LAYERS_IN_UNIFORM_BIT`] where [`Self::layers_in_uniform`].
    pub fn tracer_key(&self) -> u32 {
        self.deformer_kinds() | if self.layers_in_uniform() { LAYERS_IN_UNIFORM_BIT } else { 0 }
    }

    /// The contents of its layer uniform buffer (binding 4): the stack's
    /// floats padded to [`LAYER_UNIFORM_FLOATS`] where
    /// [`Self::layers_in_uniform`], else four zeros (a binding the tracer
    /// does not read). An animated stack rewrites the front in place.
    pub fn layer_uniform(&self) -> Vec<f32> {
        if !self.layers_in_uniform() {
            return vec![0.0; 4];
        }
        let start = self.layout.deform_floats as usize;
        let mut out = self.floats[start..start + self.layout.deform_floats_len as usize].to_vec();
        out.resize(LAYER_UNIFORM_FLOATS as usize, 0.0);
        out
    }

    /// Its deformer layers' structure, first layer first
    /// ([`LayerStructure`]): what its specialised stack is generated from.
    pub fn layer_structure(&self) -> Vec<LayerStructure> {
        let l = &self.layout;
        let headers = &self.words[l.deform_layers as usize..(l.deform_layers + 2 * l.deform_layer_count) as usize];
        let floats = &self.floats[l.deform_floats as usize..(l.deform_floats + l.deform_floats_len) as usize];
        layer_structure(headers, floats)
    }

    /// A sphere (centre, radius) around its hull's rest vertices, object
    /// space; zero radius for an empty hull.
    pub fn rest_bounding_sphere(&self) -> ([f32; 3], f32) {
        let l = &self.layout;
        let start = l.hull_rest as usize;
        let rest = self.floats.get(start..start + 3 * l.hull_vertex_count as usize).unwrap_or(&[]);
        let points = rest.chunks_exact(3).map(|p| glam::Vec3::new(p[0], p[1], p[2]));
        let (lo, hi) = points.clone().fold((glam::Vec3::MAX, glam::Vec3::MIN), |(lo, hi), p| (lo.min(p), hi.max(p)));
        if rest.is_empty() {
            return ([0.0; 3], 0.0);
        }
        let centre = 0.5 * (lo + hi);
        (centre.to_array(), points.map(|p| p.distance(centre)).fold(0.0, f32::max))
    }

    /// Whether `stack` has this object's stack's structure (the same layers,
    /// parameter count and [`LayerStructure`]), so that writing its floats
    /// at `layout.deform_floats` (or into the layer uniform) is the whole
    /// update.
    pub fn stack_fits(&self, stack: &GpuStack) -> bool {
        let l = &self.layout;
        let headers = &self.words[l.deform_layers as usize..(l.deform_layers + 2 * l.deform_layer_count) as usize];
        headers == stack.headers.as_slice()
            && l.deform_floats_len as usize == stack.floats.len()
            && self.layer_structure() == stack.layer_structure()
    }

    /// This object with `stack`'s parameters (which must [`Self::stack_fits`]).
    pub fn with_stack(&self, stack: &GpuStack) -> Self {
        let mut o = self.clone();
        let start = o.layout.deform_floats as usize;
        o.floats[start..start + stack.floats.len()].copy_from_slice(&stack.floats);
        o
    }
}

/// A deformer layer as its specialised stack is written for it
/// ([`specialised_stack_wgsl`]): its kind, where its floats start among the
/// stack's, and the values among them that choose its code (a Kelvinlet's
/// brush, term count and steps, a skin's weight mode, a lattice's
/// resolution; 0 for other kinds). Layers of
/// the same structure share a tracer; a pose that changes any of it is a new
/// upload ([`GpuObject::stack_fits`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct LayerStructure {
    /// [`deformer_kind`].
    pub kind: u32,
    /// Its first float among the stack's.
    pub first: u32,
    /// Kelvinlet: the brush ([`brush_kind`]); skin: 1 for a weight volume;
    /// lattice: its control points along x, y and z, 8 bits each.
    pub variant: u32,
    /// Kelvinlet: the number of falloff terms.
    pub terms: u32,
    /// Kelvinlet: the steps the brush is applied in (at least 1).
    pub steps: u32,
}

impl LayerStructure {
    /// Every field, in a fixed order: what a cache of generated tracers keys
    /// on, so that a field added here cannot be left out of its key.
    pub fn words(&self) -> [u32; 5] {
        let LayerStructure { kind, first, variant, terms, steps } = *self;
        [kind, first, variant, terms, steps]
    }
}

/// The structure of each layer of an encoded stack: `headers` its (kind,
/// first float) pairs, `floats` its floats.
fn layer_structure(headers: &[u32], floats: &[f32]) -> Vec<LayerStructure> {
    let at = |i: u32| floats.get(i as usize).copied().unwrap_or(0.0);
    headers
        .chunks_exact(2)
        .map(|h| {
            let (kind, first) = (h[0], h[1]);
            let (variant, terms, steps) = match kind {
                deformer_kind::KELVINLET => (
                    at(first + layer_layout::kelvinlet::BRUSH) as u32,
                    at(first + layer_layout::kelvinlet::TERM_COUNT) as u32,
                    // As kelvinlet_layer reads it: at least one step.
                    (at(first + layer_layout::kelvinlet::STEPS) as u32).max(1),
                ),
                deformer_kind::SKIN => ((at(first + layer_layout::skin::MODE) != 0.0) as u32, 0, 0),
                deformer_kind::LATTICE => {
                    let axis = |i: u32| (at(first + layer_layout::lattice::RESOLUTION + i) as u32).min(255);
                    (axis(0) | axis(1) << 8 | axis(2) << 16, 0, 0)
                }
                _ => (0, 0, 0),
            };
            LayerStructure { kind, first, variant, terms, steps }
        })
        .collect()
}

fn kind(layer: &Deformer) -> u32 {
    use deformer_kind::*;
    match layer {
        Deformer::Kelvinlet(_) => KELVINLET,
        Deformer::Skin(_) => SKIN,
        Deformer::Lattice(_) => LATTICE,
        Deformer::Twist(_) => TWIST,
        Deformer::Bend(_) => BEND,
        Deformer::Affine(_) => AFFINE,
    }
}

fn push3(out: &mut Vec<f32>, v: glam::DVec3) {
    out.extend([v.x as f32, v.y as f32, v.z as f32]);
}

fn push_mat3(out: &mut Vec<f32>, m: &glam::DMat3) {
    out.extend(m.to_cols_array().map(|v| v as f32));
}

/// Each layer's floats, at the offsets of [`layer_layout`] (which `deform.wgsl`
/// reads by the same names); each field's position is checked as it is written.
/// Returns the range of `out` that only the layer's assets decide, not its
/// pose (a skin's weight volume entries: [`GpuStack::fixed`]).
pub(crate) fn encode_layer(layer: &Deformer, out: &mut Vec<f32>) -> Option<(usize, usize)> {
    encode_layer_with(layer, out, true)
}

/// [`encode_layer`], a weight volume's entries (the last of its layer's
/// floats) written only where `entries`: without them, the range returned is
/// where they would be.
fn encode_layer_with(layer: &Deformer, out: &mut Vec<f32>, entries: bool) -> Option<(usize, usize)> {
    use layer_layout::{affine, bend, joint, kelvinlet, lattice, skin, twist, volume};
    let base = out.len();
    // Where the next float goes must be where the layout puts `field`.
    let at = |out: &Vec<f32>, start: usize, field: u32| {
        debug_assert_eq!(out.len() - start, field as usize, "layer layout and encoder disagree");
    };
    match layer {
        Deformer::Twist(t) => {
            at(out, base, twist::ORIGIN);
            push3(out, t.origin);
            at(out, base, twist::AXIS);
            push3(out, t.axis.normalize());
            at(out, base, twist::RATE);
            out.push(t.rate as f32);
            at(out, base, twist::LEN);
        }
        Deformer::Bend(b) => {
            at(out, base, bend::ORIGIN);
            push3(out, b.origin);
            at(out, base, bend::FRAME);
            push_mat3(out, &b.frame());
            at(out, base, bend::CURVATURE);
            out.push(b.curvature as f32);
            let r = b.region.unwrap_or(crate::deform::BendRegion { start: 0.0, end: 0.0, ramp: 0.0 });
            at(out, base, bend::RAMP);
            out.push(r.ramp as f32);
            at(out, base, bend::START);
            out.push(r.start as f32);
            at(out, base, bend::END);
            out.push(r.end as f32);
            at(out, base, bend::LEN);
        }
        Deformer::Affine(m) => {
            at(out, base, affine::LINEAR);
            push_mat3(out, &m.matrix3);
            at(out, base, affine::TRANSLATION);
            push3(out, m.translation);
            at(out, base, affine::LEN);
        }
        Deformer::Kelvinlet(k) => {
            let (brush, raw, shift) = k.gpu_parameters();
            let terms = k.gpu_terms();
            at(out, base, kelvinlet::BRUSH);
            out.push(brush as f32);
            at(out, base, kelvinlet::STEPS);
            out.push(k.steps as f32);
            at(out, base, kelvinlet::TERM_COUNT);
            out.push(terms.len() as f32);
            at(out, base, kelvinlet::B);
            out.push(k.gpu_b() as f32);
            at(out, base, kelvinlet::CENTER);
            push3(out, k.center);
            at(out, base, kelvinlet::RAW);
            out.extend(raw.map(|v| v as f32));
            at(out, base, kelvinlet::SHIFT);
            push3(out, shift);
            at(out, base, kelvinlet::TERMS);
            out.extend(terms.iter().flat_map(|&(e, w)| [e as f32, w as f32]));
        }
        Deformer::Skin(s) => {
            let volume = match &s.weights {
                SkinWeights::Bones => None,
                SkinWeights::Volume(v) => Some(v),
            };
            at(out, base, skin::JOINT_COUNT);
            out.push(s.joints.len() as f32);
            at(out, base, skin::SUPPORT);
            out.push(s.support as f32);
            at(out, base, skin::MODE);
            out.push(volume.is_some() as u32 as f32);
            at(out, base, skin::JOINTS);
            for j in &s.joints {
                let start = out.len();
                at(out, start, joint::HEAD);
                push3(out, j.head);
                at(out, start, joint::TAIL);
                push3(out, j.tail);
                at(out, start, joint::MATRIX);
                push_mat3(out, &j.matrix.matrix3);
                at(out, start, joint::TRANSLATION);
                push3(out, j.matrix.translation);
                at(out, start, joint::LEN);
            }
            if let Some(v) = volume {
                let start = out.len();
                at(out, start, volume::MIN);
                push3(out, v.min);
                at(out, start, volume::CELL);
                out.push(v.cell as f32);
                at(out, start, volume::DIMS);
                out.extend(v.dims.map(|d| d as f32));
                at(out, start, volume::ENTRIES);
                let first = out.len();
                if !entries {
                    return Some((first, first + 2 * v.weights.iter().map(|w| w.len()).sum::<usize>()));
                }
                // Joint indices as f32 are exact below 2²⁴.
                out.extend(v.weights.iter().flatten().flat_map(|&(j, w)| [j as f32, w]));
                return Some((first, out.len()));
            }
        }
        Deformer::Lattice(l) => {
            at(out, base, lattice::MIN);
            push3(out, l.min);
            at(out, base, lattice::MAX);
            push3(out, l.max);
            at(out, base, lattice::RESOLUTION);
            out.extend([l.resolution.x as f32, l.resolution.y as f32, l.resolution.z as f32]);
            at(out, base, lattice::DISPLACEMENTS);
            for d in &l.displacements {
                push3(out, *d);
            }
        }
    }
    None
}

impl crate::deform::Kelvinlet {
    /// Brush kind, raw parameter (user number over the centre response, as a
    /// column-major 3×3 block: vectors in the first column, the scale rate in
    /// the first entry), and the grab centre shift.
    fn gpu_parameters(&self) -> (u32, [f64; 9], glam::DVec3) {
        let c = self.gpu_normalisation();
        let mut raw = [0.0; 9];
        let mut put3 = |v: glam::DVec3| raw[..3].copy_from_slice(&(v / c).to_array());
        match &self.brush {
            KelvinletBrush::Grab { displacement } => {
                put3(*displacement);
                (brush_kind::GRAB, raw, *displacement)
            }
            KelvinletBrush::Twist { rotation } => {
                put3(*rotation);
                (brush_kind::TWIST, raw, glam::DVec3::ZERO)
            }
            KelvinletBrush::Scale { rate } => {
                raw[0] = rate / c;
                (brush_kind::SCALE, raw, glam::DVec3::ZERO)
            }
            KelvinletBrush::Pinch { strain } => {
                (brush_kind::PINCH, (*strain * (1.0 / c)).to_cols_array(), glam::DVec3::ZERO)
            }
        }
    }
}

crate::gpu_struct::gpu_struct! {
    /// The tracer's per-object parameters in one view: camera basis and inverse
    /// projection (rays formed as [`crate::frame::Camera::ray`] forms them, for
    /// any projection: `view_ray.wgsl`), image size,
    /// [`crate::trace::TraceSettings`], and the object's placement. Rays are formed
    /// in the world and moved into the object's space (`object_from_world`), so a
    /// rigid move changes these numbers and nothing else (docs/design.md).
    #[derive(Clone, Copy, Debug, PartialEq)]
    pub struct GpuTraceParams as "TraceParams", TRACE_PARAMS_BYTES {
        /// Camera position.
        pub eye: [f32; 3],
        /// Radians per pixel.
        pub pixel_angle: f32,
        /// Unit view direction.
        pub forward: [f32; 3],
        /// `tan(fov_y / 2)`.
        pub tan_half_fov: f32,
        /// Unit right vector.
        pub right: [f32; 3],
        /// Width over height.
        pub aspect: f32,
        /// Unit up vector.
        pub up: [f32; 3],
        /// Bogacki–Shampine's tolerance ([`crate::trace::TraceSettings::tolerance`]),
        /// for tracers that integrate with it; the predictor–corrector the GPU
        /// runs does not read it.
        pub tolerance: f32,
        /// Image size in pixels.
        pub size: [u32; 2],
        /// Sphere steps per ray.
        pub max_steps: u32,
        /// Substeps per ray.
        pub max_substeps: u32,
        /// Hit threshold in pixel footprints.
        pub hit_fraction: f32,
        /// Fold-over threshold on `det J`.
        pub fold_det: f32,
        /// Object size (bounds diagonal).
        pub object_size: f32,
        /// Gradient stencil step.
        pub gradient_step: f32,
        /// One of [`trace_method`].
        pub method: u32,
        /// The reduced-step baseline's `λ` ([`trace_method::REDUCED`]).
        pub step_factor: f32,
        /// This entry's index among the view's objects: its screen rectangle and
        /// indirect dispatch are `rects[slot]`.
        pub slot: u32,
        /// The object's slot in the buffer of deformed object bounds.
        pub bounds_slot: u32,
        /// The view's frame number: pixels stamped with another are empty.
        pub stamp: u32,
        /// 1 for an orthographic projection: rays start on the near plane and
        /// are parallel; 0: they start at `eye`.
        pub orthographic: u32,
        /// The pixel's width where the ray starts, world units
        /// ([`crate::trace::Ray::pixel_width`]; 0 for perspective).
        pub pixel_width: f32,
        /// World to object space, column-major 4×4 (affine).
        pub object_from_world: [f32; 16],
        /// Object to world space, column-major 4×4 (affine).
        pub world_from_object: [f32; 16],
        /// The view's clip-from-world matrix, column-major (for the screen rectangle).
        pub clip_from_world: [f32; 16],
        /// The inverse projection (view space from clip space), column-major:
        /// each pixel's ray, off-axis, orthographic or jittered alike.
        pub view_from_clip: [f32; 16],
        /// The eye in object space, computed in f64: rays start there, so an
        /// object and camera far from the world's origin keep f32's precision
        /// relative to each other (the object is rebased, docs/design.md).
        pub eye_object: [f32; 3],
        /// 1 where the view's pixels hold this object's rasterised hull (the
        /// triangles of the nearest entry and exit, and the depth of the next
        /// entry behind the nearest: `hull_raster.wgsl`): NLST's first
        /// segment comes from them
        /// instead of a BVH walk (docs/design.md, "Start points"). 0: walk.
        pub raster_starts: u32,
        /// The projection (clip space from view space), column-major: where the
        /// hull is rasterised. [`Self::view_from_clip`] is its inverse.
        pub clip_from_view: [f32; 16],
        /// 1 where the tracer writes each hit's rest point into the view's
        /// rest buffer (`trace.wgsl` `out_rest`): a deformed object in a view
        /// with motion vectors, whose previous pose the deformation's motion
        /// is computed from (docs/design.md, "Prepasses"). 0: not written.
        pub write_rest: u32,
        /// 1 for the view's first traced object, whose trace no other has
        /// written pixels before this frame: its pixels are written without
        /// reading what the view holds there (the nearest-hit resolve, which
        /// on lavapipe costs its undeformed trace about a twentieth). 0:
        /// resolved against the earlier objects' pixels.
        pub first_in_view: u32,
        /// An orthographic view's rasterised hull (`hull_raster.wgsl`): the
        /// depth along the rays, from the plane they start on, where the
        /// object's bounds begin (never before that plane). Fragments' depths
        /// map `[near, near + span / 2]` onto `[1, 0.5]`, so the object's
        /// depths keep f32's precision and every crossing the walk would meet
        /// is kept. 0 in perspective views, whose clip `w` orders depths.
        pub raster_depth_near: f32,
        /// Twice the span of depths the object's bounds cover along the rays
        /// (see [`Self::raster_depth_near`]); 0 in perspective views.
        pub raster_depth_span: f32,
    }
}

/// `eye` in the space of an object placed by `world_from_object`, computed in
/// f64 from the f32 positions the renderer holds.
pub fn eye_in_object_space(eye: [f32; 3], world_from_object: &glam::DAffine3) -> [f32; 3] {
    eye_through(eye, &world_from_object.inverse())
}

/// [`eye_in_object_space`] with the placement's inverse, `object_from_world`,
/// already taken (a renderer tracing one object from many views takes it once).
pub fn eye_through(eye: [f32; 3], object_from_world: &glam::DAffine3) -> [f32; 3] {
    object_from_world.transform_point3(glam::Vec3::from(eye).as_dvec3()).as_vec3().to_array()
}

/// Bytes of one [`GpuTraceParams`] entry: a multiple of 256, so one buffer of
/// entries serves as a uniform at dynamic offsets and as a storage array.
pub const TRACE_PARAMS_BYTES: u64 = 512;

/// [`GpuTraceParams::method`] values.
pub mod trace_method {
    /// Non-linear sphere tracing.
    pub const NLST: u32 = 0;
    /// Sphere tracing of the undeformed shape.
    pub const SPHERE: u32 = 1;
    /// Inverse-mapping sphere tracing.
    pub const INVERSE: u32 = 2;
    /// Inverse mapping with the step reduced by `step_factor`.
    pub const REDUCED: u32 = 3;

    /// The value for a core [`crate::trace::Method`]; the reference has no GPU
    /// version and gets `None`.
    pub fn of(method: crate::trace::Method) -> Option<u32> {
        use crate::trace::Method;
        match method {
            Method::Nlst => Some(NLST),
            Method::Sphere => Some(SPHERE),
            Method::Inverse => Some(INVERSE),
            Method::Reduced => Some(REDUCED),
            Method::Reference => None,
        }
    }
}

impl GpuTraceParams {
    /// Parameters for `camera` at `width × height` with `settings`, the object
    /// at the origin (identity placement). The GPU's NLST integrates with the
    /// predictor–corrector whatever `settings.integrator` says: compare it
    /// with the CPU's [`crate::trace::Integrator::PredictorCorrector`].
    pub fn new(
        camera: &crate::frame::Camera,
        width: u32,
        height: u32,
        settings: &crate::trace::TraceSettings,
        sdf: &SdfProgram,
        method: u32,
    ) -> Self {
        let forward = (camera.target - camera.eye).normalize();
        let right = forward.cross(camera.up).normalize();
        let up = right.cross(forward);
        let f = |v: glam::DVec3| v.as_vec3().to_array();
        let identity = glam::Mat4::IDENTITY.to_cols_array();
        let aspect = width.max(1) as f64 / height.max(1) as f64;
        let ray = camera.ray(0, 0, width, height);
        // Bevy's projections: reverse Z, perspective with an infinite far plane.
        let clip_from_view = match camera.orthographic_height {
            Some(h) => glam::DMat4::orthographic_rh(-0.5 * h * aspect, 0.5 * h * aspect, -0.5 * h, 0.5 * h, 1.0, 0.0),
            None => glam::DMat4::perspective_infinite_reverse_rh(camera.fov_y_degrees.to_radians(), aspect, 1.0),
        };
        GpuTraceParams {
            eye: f(camera.eye),
            pixel_angle: ray.pixel_angle as f32,
            forward: f(forward),
            tan_half_fov: (camera.fov_y_degrees.to_radians() * 0.5).tan() as f32,
            right: f(right),
            aspect: aspect as f32,
            up: f(up),
            tolerance: settings.tolerance as f32,
            size: [width, height],
            max_steps: settings.max_steps,
            max_substeps: settings.max_substeps,
            hit_fraction: settings.hit_fraction as f32,
            fold_det: settings.fold_det as f32,
            object_size: sdf.size() as f32,
            gradient_step: gpu_gradient_step(sdf.size()),
            method,
            step_factor: settings.step_factor as f32,
            slot: 0,
            bounds_slot: 0,
            stamp: 1,
            orthographic: camera.orthographic_height.is_some() as u32,
            pixel_width: ray.pixel_width as f32,
            object_from_world: identity,
            world_from_object: identity,
            clip_from_world: identity,
            view_from_clip: clip_from_view.inverse().as_mat4().to_cols_array(),
            eye_object: f(camera.eye),
            raster_starts: 0,
            write_rest: 0,
            clip_from_view: clip_from_view.as_mat4().to_cols_array(),
            // The one object of its view.
            first_in_view: 1,
            raster_depth_near: 0.0,
            raster_depth_span: 0.0,
        }
    }

    /// The object placed by `world_from_object` (see [`crate::trace::Placement`]).
    pub fn placed(mut self, world_from_object: &glam::DAffine3) -> Self {
        let m = |a: glam::DAffine3| glam::DMat4::from(a).as_mat4().to_cols_array();
        self.world_from_object = m(*world_from_object);
        self.object_from_world = m(world_from_object.inverse());
        self.eye_object = eye_in_object_space(self.eye, world_from_object);
        self
    }
}

/// The WGSL constants and structs every shader module of the plugin shares.
pub fn wgsl_definitions_all() -> String {
    let mut s = wgsl_definitions();
    for (name, v) in [
        ("DEFORM_KELVINLET", deformer_kind::KELVINLET),
        ("DEFORM_SKIN", deformer_kind::SKIN),
        ("DEFORM_LATTICE", deformer_kind::LATTICE),
        ("DEFORM_TWIST", deformer_kind::TWIST),
        ("DEFORM_BEND", deformer_kind::BEND),
        ("DEFORM_AFFINE", deformer_kind::AFFINE),
        ("BRUSH_GRAB", brush_kind::GRAB),
        ("BRUSH_TWIST", brush_kind::TWIST),
        ("BRUSH_SCALE", brush_kind::SCALE),
        ("BRUSH_PINCH", brush_kind::PINCH),
        ("SKIN_VOLUME_JOINTS", crate::deform::VOLUME_JOINTS as u32),
        ("MAX_CROSSINGS", MAX_CROSSINGS),
        ("MAX_SEGMENTS", MAX_SEGMENTS),
        ("REFIT_CHUNK", REFIT_CHUNK),
        ("OUTCOME_MISS", Outcome::Miss as u32),
        ("OUTCOME_HIT", Outcome::Hit as u32),
        ("OUTCOME_FOLD_OVER", Outcome::FoldOver as u32),
        ("OUTCOME_BUDGET_EXHAUSTED", Outcome::BudgetExhausted as u32),
        ("OUTCOME_FAILED", Outcome::Failed as u32),
    ] {
        s.push_str(&format!("const {name}: u32 = {v}u;\n"));
    }
    s.push_str(&format!("const INFO_FORCED_BIT: u32 = {INFO_FORCED_BIT}u;\n"));
    s.push_str(&format!("const INFO_RASTER_BIT: u32 = {INFO_RASTER_BIT}u;\n"));
    s.push_str(&format!("const INFO_DECIDED_BIT: u32 = {INFO_DECIDED_BIT}u;\n"));
    s.push_str(&format!("const INFO_FRINGE_BIT: u32 = {INFO_FRINGE_BIT}u;\n"));
    s.push_str(&format!("const RASTER_ENTRY_BIT: u32 = {RASTER_ENTRY_BIT}u;\n"));
    s.push_str(&format!("const LAYER_UNIFORM_VEC4S: u32 = {}u;\n", LAYER_UNIFORM_FLOATS / 4));
    s.push_str(&layer_layout::wgsl());
    s.push_str(&format!("const MAX_CORRECTION_RATIO: f32 = {:?};\n", crate::trace::MAX_CORRECTION_RATIO as f32));
    s.push_str(&format!("const START_STEP_OF_MARGIN: f32 = {:?};\n", crate::trace::START_STEP_OF_MARGIN as f32));
    s.push_str(&format!("const SIGMA_BOUND_NEWTON_STEPS: u32 = {}u;\n", crate::math::SIGMA_BOUND_NEWTON_STEPS));
    s.push_str(&format!("const SKIN_FALLBACK_INFLUENCE: f32 = {:?};\n", crate::deform::FALLBACK_INFLUENCE as f32));
    s.push_str(&format!("const SKIN_FALLBACK_POWER: f32 = {:?};\n", crate::deform::FALLBACK_POWER as f32));
    for (name, v) in [
        ("TRACE_NLST", trace_method::NLST),
        ("TRACE_SPHERE", trace_method::SPHERE),
        ("TRACE_INVERSE", trace_method::INVERSE),
        ("TRACE_REDUCED", trace_method::REDUCED),
    ] {
        s.push_str(&format!("const {name}: u32 = {v}u;\n"));
    }
    s.push_str(&GpuLayout::wgsl());
    s.push_str(&GpuTraceParams::wgsl());
    s
}
