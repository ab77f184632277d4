//! The frame's buffer writes, staged through a belt of persistent mapped
//! buffers and copied by one command buffer, the first of the frame's
//! submission (docs/design.md, "Buffers").
//!
//! Why not `queue.write_buffer`: each call allocates a staging buffer, and
//! that allocation scans the allocator's free list, which grows with the
//! device's buffers (five per object): with 1,000 objects, a 16-byte write
//! took 0.2 ms on lavapipe. The belt's chunks are allocated once and reused
//! as the GPU finishes with them.

use std::marker::PhantomData;
use std::num::NonZeroU64;

use bevy::prelude::*;
use bevy::render::render_resource::encase::internal::WriteInto;
use bevy::render::render_resource::{
    Buffer, BufferDescriptor, BufferUsages, CommandEncoder, CommandEncoderDescriptor, ShaderType,
};
use bevy::render::renderer::{PendingCommandBuffers, RenderDevice};

use super::timing::RenderCpuTime;

/// Bytes of each staging chunk: a view's trace parameters for 512 objects.
/// Larger writes get a chunk of their own size, reused like the others.
const CHUNK_BYTES: u64 = 256 * 1024;

/// The frame's staged writes and the encoder their copies are recorded in,
/// which the GPU hull update records its passes into too.
#[derive(Resource)]
pub(crate) struct FrameUploads {
    belt: wgpu::util::StagingBelt,
    encoder: Option<CommandEncoder>,
    /// The belt's chunks went into a submission and are yet to be recalled.
    submitted: bool,
    /// Bytes written this frame so far.
    bytes: u64,
}

impl FrameUploads {
    pub fn new(device: &RenderDevice) -> Self {
        FrameUploads {
            belt: wgpu::util::StagingBelt::new(device.wgpu_device().clone(), CHUNK_BYTES),
            encoder: None,
            submitted: false,
            bytes: 0,
        }
    }

    /// The frame's encoder: commands recorded here run after the copies
    /// recorded before them, before the frame's passes.
    pub fn encoder(&mut self, device: &RenderDevice) -> &mut CommandEncoder {
        frame_encoder(&mut self.encoder, device)
    }

    /// Writes `bytes` (a multiple of 4 long, as every buffer the plugin
    /// writes is of 32-bit words) into `target` at `offset`.
    pub fn write(&mut self, device: &RenderDevice, target: &Buffer, offset: u64, bytes: &[u8]) {
        self.write_with(device, target, offset, bytes.len(), |mut staged| staged.copy_from_slice(bytes));
    }

    /// Writes `words` (little-endian, as WGSL reads them) into `target` at
    /// `offset`, straight into the staging chunk: no byte vector between
    /// (a view's trace parameters are 2 MB with 4,000 shadow traces).
    pub fn write_words(&mut self, device: &RenderDevice, target: &Buffer, offset: u64, words: &[u32]) {
        self.write_with(device, target, offset, 4 * words.len(), |staged| {
            staged.into_chunks::<4>().0.write_iter(words.iter().map(|w| w.to_le_bytes()));
        });
    }

    /// [`Self::write_words`] for floats.
    pub fn write_floats(&mut self, device: &RenderDevice, target: &Buffer, offset: u64, floats: &[f32]) {
        self.write_with(device, target, offset, 4 * floats.len(), |staged| {
            staged.into_chunks::<4>().0.write_iter(floats.iter().map(|f| f.to_le_bytes()));
        });
    }

    /// Stages `len` bytes for `target` at `offset`, filled by `fill`.
    fn write_with(
        &mut self,
        device: &RenderDevice,
        target: &Buffer,
        offset: u64,
        len: usize,
        fill: impl FnOnce(wgpu::WriteOnly<'_, [u8]>),
    ) {
        let Some(size) = NonZeroU64::new(len as u64) else { return };
        self.bytes += size.get();
        let encoder = frame_encoder(&mut self.encoder, device);
        fill(self.belt.write_buffer(encoder, target, offset, size).slice(..));
    }

    /// Hands what was recorded this frame to Bevy's pending command
    /// buffers: first in the frame's submission, before the frame's passes.
    fn finish(&mut self, pending: &mut PendingCommandBuffers) {
        let Some(encoder) = self.encoder.take() else { return };
        self.belt.finish();
        pending.push([encoder.finish()]);
        self.submitted = true;
    }

    /// Once the frame is submitted: the belt's chunks are mapped again, for
    /// reuse once the GPU has copied out of them.
    fn recall(&mut self) {
        if std::mem::take(&mut self.submitted) {
            self.belt.recall();
        }
    }
}

/// The frame's encoder in `slot`, made on first use.
fn frame_encoder<'a>(slot: &'a mut Option<CommandEncoder>, device: &RenderDevice) -> &'a mut CommandEncoder {
    slot.get_or_insert_with(|| {
        device.create_command_encoder(&CommandEncoderDescriptor { label: Some("nlst_frame_uploads") })
    })
}

/// Render world, at start-up.
pub(crate) fn init_frame_uploads(mut commands: Commands, device: Res<RenderDevice>) {
    commands.insert_resource(FrameUploads::new(&device));
}

/// Render world, after every preparation system: the frame's uploads and GPU
/// hull updates, queued first in the frame's submission.
pub(crate) fn finish_frame_uploads(
    mut uploads: ResMut<FrameUploads>,
    mut pending: ResMut<PendingCommandBuffers>,
    time: Res<RenderCpuTime>,
) {
    let _timed = time.scope();
    time.set_uploaded_bytes(std::mem::take(&mut uploads.bytes));
    uploads.finish(&mut pending);
}

/// Render world, after the frame's submission.
pub(crate) fn recall_frame_uploads(mut uploads: ResMut<FrameUploads>, time: Res<RenderCpuTime>) {
    let _timed = time.scope();
    uploads.recall();
}

/// A uniform buffer written through [`FrameUploads`], and only when its
/// contents change.
pub(crate) struct StagedUniform<T> {
    buffer: Option<Buffer>,
    written: Vec<u8>,
    value: PhantomData<T>,
}

impl<T> Default for StagedUniform<T> {
    fn default() -> Self {
        StagedUniform { buffer: None, written: Vec::new(), value: PhantomData }
    }
}

impl<T: ShaderType + WriteInto> StagedUniform<T> {
    /// Writes `value` (the buffer made on the first write).
    pub fn write(&mut self, value: &T, device: &RenderDevice, uploads: &mut FrameUploads) {
        let mut bytes = bevy::render::render_resource::encase::UniformBuffer::new(Vec::<u8>::new());
        // Writing into a growable Vec cannot run out of room.
        bytes.write(value).expect("a uniform serialises into a Vec");
        let bytes = bytes.into_inner();
        let buffer = self.buffer.get_or_insert_with(|| {
            device.create_buffer(&BufferDescriptor {
                label: Some(std::any::type_name::<T>()),
                size: bytes.len() as u64,
                usage: BufferUsages::UNIFORM | BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        });
        if bytes != self.written {
            uploads.write(device, buffer, 0, &bytes);
            self.written = bytes;
        }
    }

    pub fn buffer(&self) -> Option<&Buffer> {
        self.buffer.as_ref()
    }
}
