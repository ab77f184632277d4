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
//!
//! A shape that joins is appended (a free slot, its program after the
//! others') and written alone; one that leaves frees its slot. The buffers
//! are made anew only when they run out of room (twice the room then) or
//! when the programs of shapes gone outweigh those drawn: a frame that
//! streams in a shape costs its own program, not every shape's.

use std::collections::{HashMap, HashSet};
use std::num::NonZeroU64;
use std::sync::Weak;

use bevy::render::render_resource::*;
use bevy::render::renderer::RenderDevice;
use nlst::gpu::{GpuLayout, GpuObject, f32_bytes, u32_bytes};

use super::uploads::FrameUploads;

/// Bytes between two shapes' layouts: the largest uniform offset alignment
/// WebGPU allows a device to ask for.
pub(crate) const LAYOUT_STRIDE: u64 = 256;

/// Bytes of a root box: min and max as `vec4`s.
const BOX_BYTES: u64 = 32;

/// The least room the buffers are made with, in slots.
const MIN_SLOTS: usize = 16;
/// The least room in words and in floats; and the programs gone (words and
/// floats together) the arena keeps before it is packed anew.
const MIN_VALUES: usize = 1024;

/// One shape's place in the arena.
struct Member {
    key: usize,
    /// The shape's own refit hull, and the byte offset of its root box:
    /// where its box copy comes from.
    deformed: Buffer,
    root_box: u64,
    /// Where its program's words and floats start in the arena, and how
    /// many there are of each.
    at: (usize, usize),
    values: (usize, usize),
    /// Its layout, rebased onto the arena (one stride of words).
    layout: Vec<u32>,
}

/// The GPU side: the four buffers, their room and the bind group over them.
struct ArenaBuffers {
    words: Buffer,
    floats: Buffer,
    layouts: Buffer,
    boxes: Buffer,
    /// Room for slots, words and floats.
    room: (usize, usize, usize),
    bind_group: BindGroup,
}

/// The programs of the shapes without layers, and the one bind group of
/// the object layout over them.
#[derive(Default)]
pub(crate) struct ProgramArena {
    /// Slot by shape (its encoding's address, as `GpuObjectCache::shared`).
    slots: HashMap<usize, u32>,
    /// By slot; `None` where free.
    members: Vec<Option<Member>>,
    free: Vec<u32>,
    /// The programs' code and constants (with each hull's margin), as the
    /// GPU holds them: appended to, moved only when the arena is packed.
    words: Vec<u32>,
    floats: Vec<f32>,
    /// Of those, the words and floats of shapes that left.
    gone: (usize, usize),
    gpu: Option<ArenaBuffers>,
    /// Slots whose box is still to copy (new ones, or every slot where the
    /// buffers are new).
    unboxed: Vec<u32>,
    /// Times the buffers were made (`NlstDiagnostics::program_arena_builds`).
    builds: u64,
}

impl ProgramArena {
    /// Shape `key`'s dynamic offset in the bind group, where it is in the arena.
    pub fn offset(&self, key: usize) -> Option<u32> {
        self.gpu.as_ref()?;
        Some(self.slots.get(&key)? * LAYOUT_STRIDE as u32)
    }

    /// The bind group, where objects traced by `method` (a
    /// [`nlst::gpu::trace_method`]) without layers take the undeformed
    /// tracer: the baselines' tracers walk the hull, which it lacks.
    pub fn bind_group_for(&self, method: u32) -> Option<&BindGroup> {
        use nlst::gpu::trace_method::{INVERSE, REDUCED};
        self.gpu.as_ref().map(|g| &g.bind_group).filter(|_| method != INVERSE && method != REDUCED)
    }

    /// The buffers it holds and their bytes.
    pub fn memory(&self) -> (usize, u64) {
        self.gpu.as_ref().map_or((0, 0), |g| (4, g.words.size() + g.floats.size() + g.layouts.size() + g.boxes.size()))
    }

    /// How many times its buffers have been made.
    pub fn builds(&self) -> u64 {
        self.builds
    }

    /// Brings the arena to the live shapes of `shapes` (key, encoding, its
    /// own deformed buffer and layer uniform): those gone leave, new ones
    /// join, written through `uploads`. True where slots moved (the buffers
    /// were made anew): every cached offset is then stale. Call
    /// [`Self::record_box_copies`] before tracing.
    pub fn sync<'a>(
        &mut self,
        device: &RenderDevice,
        uploads: &mut FrameUploads,
        layout: &BindGroupLayout,
        shapes: impl Iterator<Item = (usize, &'a Weak<GpuObject>, &'a Buffer, &'a Buffer)>,
    ) -> bool {
        let live: Vec<_> =
            shapes.filter_map(|(key, gpu, deformed, uniform)| Some((key, gpu.upgrade()?, deformed, uniform))).collect();
        let keys: HashSet<usize> = live.iter().map(|(key, ..)| *key).collect();
        for slot in 0..self.members.len() {
            if let Some(m) = self.members[slot].take_if(|m| !keys.contains(&m.key)) {
                self.slots.remove(&m.key);
                self.gone.0 += m.values.0;
                self.gone.1 += m.values.1;
                self.free.push(slot as u32);
            }
        }
        // The programs of shapes gone outweigh those drawn: packed anew.
        let gone = self.gone.0 + self.gone.1;
        if gone > MIN_VALUES.max(self.words.len() + self.floats.len() - gone) {
            *self = ProgramArena { builds: self.builds, ..ProgramArena::default() };
        }
        let mut joined = Vec::new();
        for (key, gpu, deformed, _) in &live {
            if !self.slots.contains_key(key) && self.append(*key, gpu, deformed) {
                joined.push(self.slots[key]);
            }
        }
        let fits = self.gpu.as_ref().is_some_and(|g| {
            g.room.0 >= self.members.len() && g.room.1 >= self.words.len() && g.room.2 >= self.floats.len()
        });
        if !fits {
            match live.first() {
                Some((.., stub)) => self.make_buffers(device, layout, stub),
                None => self.gpu = None,
            }
            return true;
        }
        // Room for them: the new programs and layouts alone are written.
        let g = self.gpu.as_ref().expect("fits");
        for slot in joined {
            let m = self.members[slot as usize].as_ref().expect("joined");
            let ((words, floats), (w, f)) = (m.at, m.values);
            uploads.write_words(device, &g.layouts, slot as u64 * LAYOUT_STRIDE, &m.layout);
            uploads.write_words(device, &g.words, 4 * words as u64, &self.words[words..words + w]);
            uploads.write_floats(device, &g.floats, 4 * floats as u64, &self.floats[floats..floats + f]);
            self.unboxed.push(slot);
        }
        false
    }

    /// Adds shape `key` at a free slot, its program after the others';
    /// false for an encoding without its parts (its own bind group traces
    /// it).
    fn append(&mut self, key: usize, gpu: &GpuObject, deformed: &Buffer) -> bool {
        let l = gpu.layout;
        let (Some(code), Some(constants), Some(&margin)) = (
            gpu.words.get(l.sdf_code as usize..(l.sdf_code + l.sdf_code_len) as usize),
            gpu.floats.get(l.sdf_consts as usize..l.hull_rest as usize),
            gpu.floats.get(l.hull_margin as usize),
        ) else {
            return false;
        };
        let slot = self.free.pop().unwrap_or(self.members.len() as u32);
        let at = (self.words.len(), self.floats.len());
        let rebased = GpuLayout {
            sdf_code: at.0 as u32,
            sdf_consts: at.1 as u32,
            hull_margin: (at.1 + constants.len()) as u32,
            // node_min(0) and node_max(0): this slot's box.
            hull_vertex_count: 2 * slot,
            ..l
        };
        self.words.extend_from_slice(code);
        self.floats.extend_from_slice(constants);
        self.floats.push(margin);
        let mut layout = rebased.to_words();
        layout.resize(LAYOUT_STRIDE as usize / 4, 0);
        let member = Member {
            key,
            deformed: deformed.clone(),
            root_box: 16 * l.hull_vertex_count as u64,
            at,
            values: (code.len(), constants.len() + 1),
            layout,
        };
        match self.members.get_mut(slot as usize) {
            Some(free) => *free = Some(member),
            None => self.members.push(Some(member)),
        }
        self.slots.insert(key, slot);
        true
    }

    /// The buffers made anew, with room for twice what they hold (`stub`
    /// fills the layer uniform's binding, which the undeformed tracer does
    /// not read): every program and layout written, every box to copy.
    fn make_buffers(&mut self, device: &RenderDevice, layout: &BindGroupLayout, stub: &Buffer) {
        let room = |n: usize, least: usize| (2 * n).max(least);
        let room = (
            room(self.members.len(), MIN_SLOTS),
            room(self.words.len(), MIN_VALUES),
            room(self.floats.len(), MIN_VALUES),
        );
        let mut words = self.words.clone();
        words.resize(room.1, 0);
        let mut floats = self.floats.clone();
        floats.resize(room.2, 0.0);
        let stride = LAYOUT_STRIDE as usize / 4;
        let mut layouts = vec![0u32; room.0 * stride];
        for (slot, m) in self.members.iter().enumerate() {
            if let Some(m) = m {
                layouts[slot * stride..(slot + 1) * stride].copy_from_slice(&m.layout);
            }
        }
        let buffer = |label: &str, contents: &[u8], usage| {
            device.create_buffer_with_data(&BufferInitDescriptor {
                label: Some(label),
                contents,
                usage: usage | BufferUsages::COPY_DST,
            })
        };
        let words = buffer("nlst_arena_words", &u32_bytes(&words), BufferUsages::STORAGE);
        let floats = buffer("nlst_arena_floats", &f32_bytes(&floats), BufferUsages::STORAGE);
        let layouts = buffer("nlst_arena_layouts", &u32_bytes(&layouts), BufferUsages::UNIFORM);
        let boxes = device.create_buffer(&BufferDescriptor {
            label: Some("nlst_arena_boxes"),
            size: BOX_BYTES * room.0 as u64,
            usage: BufferUsages::STORAGE | BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = device.create_bind_group(
            "nlst_arena",
            layout,
            &BindGroupEntries::sequential((
                words.as_entire_binding(),
                floats.as_entire_binding(),
                BufferBinding { buffer: &layouts, offset: 0, size: NonZeroU64::new(LAYOUT_STRIDE) },
                boxes.as_entire_binding(),
                stub.as_entire_binding(),
            )),
        );
        self.gpu = Some(ArenaBuffers { words, floats, layouts, boxes, room, bind_group });
        self.unboxed = (0..self.members.len() as u32).filter(|&s| self.members[s as usize].is_some()).collect();
        self.builds += 1;
    }

    /// After the hull update's passes: the root box of every shape in
    /// `refit` (by key), and of every shape new to the arena's buffers.
    pub fn record_box_copies(&mut self, encoder: &mut CommandEncoder, refit: impl Iterator<Item = usize>) {
        let Some(g) = &self.gpu else { return };
        let copy = |encoder: &mut CommandEncoder, slot: u32| {
            if let Some(m) = &self.members[slot as usize] {
                encoder.copy_buffer_to_buffer(&m.deformed, m.root_box, &g.boxes, slot as u64 * BOX_BYTES, BOX_BYTES);
            }
        };
        for slot in std::mem::take(&mut self.unboxed) {
            copy(encoder, slot);
        }
        for key in refit {
            if let Some(&slot) = self.slots.get(&key) {
                copy(encoder, slot);
            }
        }
    }
}
