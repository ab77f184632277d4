//! A bind group kept from frame to frame and made anew only when one of the
//! resources it binds has been replaced (docs/design.md, "Buffers"): making
//! one costs wgpu about 4 µs on lavapipe here, and a view that rasterises has
//! six a frame.

use std::num::NonZeroU64;

use bevy::render::render_resource::{
    BindGroup, BindGroupEntry, BindGroupLayoutDescriptor, BindingResource, Buffer, BufferBinding, BufferId,
    PipelineCache, TextureView, TextureViewId,
};
use bevy::render::renderer::RenderDevice;

/// A resource a kept bind group binds, at the binding of its place in the list.
#[derive(Clone, Copy)]
pub(crate) enum Bound<'a> {
    /// The whole buffer.
    Buffer(&'a Buffer),
    /// The buffer's first bytes (a uniform entry read at dynamic offsets).
    BufferHead(&'a Buffer, NonZeroU64),
    View(&'a TextureView),
}

/// What a bound resource is, to tell whether it is still the one bound.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum BoundId {
    Buffer(BufferId, Option<NonZeroU64>),
    View(TextureViewId),
}

impl Bound<'_> {
    fn id(&self) -> BoundId {
        match *self {
            Bound::Buffer(b) => BoundId::Buffer(b.id(), None),
            Bound::BufferHead(b, size) => BoundId::Buffer(b.id(), Some(size)),
            Bound::View(v) => BoundId::View(v.id()),
        }
    }

    fn resource(&self) -> BindingResource<'_> {
        match *self {
            Bound::Buffer(b) => b.as_entire_binding(),
            Bound::BufferHead(buffer, size) => {
                BindingResource::Buffer(BufferBinding { buffer, offset: 0, size: Some(size) })
            }
            Bound::View(v) => BindingResource::TextureView(v),
        }
    }
}

/// One bind group of a view's, with the resources it was made with.
#[derive(Default)]
pub(crate) struct KeptBindGroup {
    kept: Option<(Vec<BoundId>, BindGroup)>,
}

impl KeptBindGroup {
    /// The group `label` binding `bound` (binding `i` the `i`-th), made
    /// with `layout` (from `pipeline_cache`, looked up only then) where the
    /// kept one binds other resources or none is kept; `made` counts it. The
    /// layout is not part of what is compared: each of the plugin's groups
    /// has one layout, which the pipeline cache keeps.
    pub fn get(
        &mut self,
        (device, pipeline_cache): (&RenderDevice, &PipelineCache),
        label: &'static str,
        layout: &BindGroupLayoutDescriptor,
        made: &mut usize,
        bound: &[Bound],
    ) -> BindGroup {
        let same = self
            .kept
            .as_ref()
            .is_some_and(|(ids, _)| ids.len() == bound.len() && ids.iter().zip(bound).all(|(id, b)| *id == b.id()));
        if !same {
            let entries: Vec<BindGroupEntry> = bound
                .iter()
                .enumerate()
                .map(|(i, b)| BindGroupEntry { binding: i as u32, resource: b.resource() })
                .collect();
            let group = device.create_bind_group(label, &pipeline_cache.get_bind_group_layout(layout), &entries);
            *made += 1;
            self.kept = Some((bound.iter().map(Bound::id).collect(), group));
        }
        let (_, group) = self.kept.as_ref().expect("kept above");
        group.clone()
    }
}
