//! The SDF programs of the shapes drawn without layers, gathered into one
//! set of buffers that one bind group serves. Their traces bind it at the
//! shape's layout (a dynamic offset), so a view of a thousand different
//! shapes binds one object bind group, not one per trace: in wgpu each
//! newly bound group costs its resources' validation and tracking, and a
//! thousand scattered groups miss the cache (docs/design.md, "Shared
//! hulls").
//!
//! The undeformed tracer (shader def `NLST_UNDEFORMED`) reads only the
//! program's code and constants and the hull's root box, so a shape's slot
//! holds those (and its hull's margin, so that no field of its layout
//! points nowhere): its layout's offsets point into the arena's words and
//! floats, and its vertex count at its root box in the arena's boxes,
//! which the GPU copies from the shape's own refit hull.

use std::collections::HashMap;
use std::num::NonZeroU64;
use std::sync::Weak;

use bevy::render::render_resource::*;
use bevy::render::renderer::RenderDevice;
use nlst::gpu::{GpuLayout, GpuObject, f32_bytes, u32_bytes};

/// Bytes between two shapes' layouts: the largest uniform offset alignment
/// WebGPU allows a device to ask for.
pub(crate) const LAYOUT_STRIDE: u64 = 256;

/// Bytes of a root box: min and max as `vec4`s.
const BOX_BYTES: u64 = 32;

/// One shape's place in the arena: where the box copy comes from.
struct Member {
    /// The shape's own refit hull, and the byte offset of its root box.
    deformed: Buffer,
    root_box: u64,
}

/// The programs of the shapes without layers, and the one bind group of
/// the object layout over them.
#[derive(Default)]
pub(crate) struct ProgramArena {
    /// Slot by shape (its encoding's address, as `GpuObjectCache::shared`).
    slots: HashMap<usize, u32>,
    members: Vec<Member>,
    /// Every slot's root box (two `vec4`s), where `node_min(0)` and
    /// `node_max(0)` read it.
    boxes: Option<Buffer>,
    bind_group: Option<BindGroup>,
    /// Its buffers' count and bytes.
    memory: (usize, u64),
    /// Every slot's box still to copy (the arena was rebuilt).
    copy_all: bool,
}

impl ProgramArena {
    /// Shape `key`'s dynamic offset in the bind group, where it is in the arena.
    pub fn offset(&self, key: usize) -> Option<u32> {
        self.bind_group.as_ref()?;
        Some(self.slots.get(&key)? * LAYOUT_STRIDE as u32)
    }

    /// The bind group, where objects traced by `method` (a
    /// [`nlst::gpu::trace_method`]) without layers take the undeformed
    /// tracer: the baselines' tracers walk the hull, which it lacks.
    pub fn bind_group_for(&self, method: u32) -> Option<&BindGroup> {
        use nlst::gpu::trace_method::{INVERSE, REDUCED};
        self.bind_group.as_ref().filter(|_| method != INVERSE && method != REDUCED)
    }

    /// The buffers it holds and their bytes.
    pub fn memory(&self) -> (usize, u64) {
        self.memory
    }

    /// Gathers every live shape of `shapes` (encoding, its own deformed
    /// buffer and layer uniform) anew. Slots move: call
    /// [`Self::record_box_copies`] for every shape before tracing.
    pub fn rebuild<'a>(
        &mut self,
        device: &RenderDevice,
        layout: &BindGroupLayout,
        shapes: impl Iterator<Item = (usize, &'a Weak<GpuObject>, &'a Buffer, &'a Buffer)>,
    ) {
        self.slots.clear();
        self.members.clear();
        self.boxes = None;
        self.bind_group = None;
        self.memory = (0, 0);
        let (mut words, mut floats, mut layouts) = (Vec::new(), Vec::new(), Vec::new());
        let mut stub = None;
        for (key, gpu, deformed, layer_uniform) in shapes {
            let Some(gpu) = gpu.upgrade() else { continue };
            let l = gpu.layout;
            let (Some(code), Some(constants), Some(&margin)) = (
                gpu.words.get(l.sdf_code as usize..(l.sdf_code + l.sdf_code_len) as usize),
                gpu.floats.get(l.sdf_consts as usize..l.hull_rest as usize),
                gpu.floats.get(l.hull_margin as usize),
            ) else {
                // An encoding without its parts: its own bind group traces it.
                continue;
            };
            let slot = self.members.len() as u32;
            let rebased = GpuLayout {
                sdf_code: words.len() as u32,
                sdf_consts: floats.len() as u32,
                hull_margin: (floats.len() + constants.len()) as u32,
                // node_min(0) and node_max(0): this slot's box.
                hull_vertex_count: 2 * slot,
                ..l
            };
            words.extend_from_slice(code);
            floats.extend_from_slice(constants);
            floats.push(margin);
            let mut entry = rebased.to_words();
            entry.resize(LAYOUT_STRIDE as usize / 4, 0);
            layouts.extend(entry);
            self.slots.insert(key, slot);
            self.members.push(Member { deformed: deformed.clone(), root_box: 16 * l.hull_vertex_count as u64 });
            stub.get_or_insert_with(|| layer_uniform.clone());
        }
        let Some(stub) = stub else { return };
        // No binding may be empty.
        words.resize(words.len().max(4), 0);
        floats.resize(floats.len().max(4), 0.0);
        let buffer = |label: &str, contents: &[u8], usage| {
            device.create_buffer_with_data(&BufferInitDescriptor { label: Some(label), contents, usage })
        };
        let words = buffer("nlst_arena_words", &u32_bytes(&words), BufferUsages::STORAGE);
        let floats = buffer("nlst_arena_floats", &f32_bytes(&floats), BufferUsages::STORAGE);
        let layouts = buffer("nlst_arena_layouts", &u32_bytes(&layouts), BufferUsages::UNIFORM);
        let boxes = device.create_buffer(&BufferDescriptor {
            label: Some("nlst_arena_boxes"),
            size: BOX_BYTES * self.members.len() as u64,
            usage: BufferUsages::STORAGE | BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.bind_group = Some(device.create_bind_group(
            "nlst_arena",
            layout,
            &BindGroupEntries::sequential((
                words.as_entire_binding(),
                floats.as_entire_binding(),
                BufferBinding { buffer: &layouts, offset: 0, size: NonZeroU64::new(LAYOUT_STRIDE) },
                boxes.as_entire_binding(),
                stub.as_entire_binding(),
            )),
        ));
        self.memory = (4, words.size() + floats.size() + layouts.size() + boxes.size());
        self.copy_all = true;
        self.boxes = Some(boxes);
    }

    /// After the hull update's passes: the root box of every shape in
    /// `refit` (by key), and of every shape where the arena is new.
    pub fn record_box_copies(&mut self, encoder: &mut CommandEncoder, refit: impl Iterator<Item = usize>) {
        let copy_all = std::mem::take(&mut self.copy_all);
        let Some(boxes) = &self.boxes else { return };
        let copy = |encoder: &mut CommandEncoder, slot: u32| {
            let m = &self.members[slot as usize];
            encoder.copy_buffer_to_buffer(&m.deformed, m.root_box, boxes, slot as u64 * BOX_BYTES, BOX_BYTES);
        };
        if copy_all {
            for slot in 0..self.members.len() as u32 {
                copy(encoder, slot);
            }
            return;
        }
        for key in refit {
            if let Some(&slot) = self.slots.get(&key) {
                copy(encoder, slot);
            }
        }
    }
}
