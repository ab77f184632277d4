// The pixels a rasterised object's traces run over: those of its screen
// rectangle where the raster (hull_raster.wgsl) shows a hull triangle,
// in two lists (pixel_lists.wgsl). Lavapipe runs a tracer's whole code for
// every group of 8 invocations, also where none of them traces anything
// (docs/design.md, "Where lavapipe spends its time"), so the tracers are
// dispatched over these lists (raster_starts.wgsl `begin_listed_pixel`), not
// over the rectangle: the decided list (an entry, then an exit, and no entry
// behind the nearest: the ray's one segment is the raster's) goes to the
// tracer without the hull walk (nlst.wgsl `trace_decided`), the walk list to
// the one with it. A pixel the raster shows empty is a miss, written here as
// the tracer's `end_pixel` writes one.

@group(0) @binding(0) var raster_entry: texture_2d<u32>;
@group(0) @binding(1) var raster_next: texture_2d<u32>;
// Per pixel (row-major over the images): the depths of the nearest entry
// and of the nearest entry behind it (0: none), from the entries pass;
// zeroed here once read, for the view's next object (hull_raster.wgsl).
@group(0) @binding(2) var<storage, read_write> entry_depths: array<u32>;
// The lists (pixel_lists.wgsl; the counts and the blocks' words cleared
// before each object).
@group(0) @binding(3) var<storage, read_write> pixel_list: array<atomic<u32>>;
// The tracers' indirect dispatches, workgroups of 64 invocations: the
// decided list's (8 blocks each), then the walk list's (64 pixels each).
@group(0) @binding(4) var<storage, read_write> list_args: array<u32>;
// The tracer's own group 1 (trace.wgsl).
@group(1) @binding(0) var<uniform> params: TraceParams;
@group(1) @binding(1) var<storage, read_write> out_hit: array<vec4<f32>>;
@group(1) @binding(2) var<storage, read_write> out_info: array<vec4<u32>>;
@group(1) @binding(3) var<storage, read_write> out_owner: array<vec2<u32>>;
@group(1) @binding(4) var<storage, read> rects: array<vec4<u32>>;

@compute @workgroup_size(8, 8, 1)
fn list_covered_pixels(@builtin(global_invocation_id) invocation: vec3<u32>) {
    let rect = rects[params.slot];
    let id = tile_pixel(invocation.xy);
    let pixel = id + rect.xy;
    if (id.x >= rect.z || id.y >= rect.w || pixel.x >= params.size.x || pixel.y >= params.size.y) {
        return;
    }
    let at = vec2<i32>(pixel);
    let entry = textureLoad(raster_entry, at, 0).x;
    let next = textureLoad(raster_next, at, 0).x;
    let view = textureDimensions(raster_entry);
    let depths = 2u * (pixel.y * view.x + pixel.x);
    let behind = entry_depths[depths + 1u];
    entry_depths[depths] = 0u;
    entry_depths[depths + 1u] = 0u;
    if (entry != 0u || next != 0u) {
        // raster_starts.wgsl `raster_start`'s one segment, nothing behind it.
        let exit = entry != 0u && next != 0u && (next & RASTER_ENTRY_BIT) == 0u;
        let decided = exit && behind == 0u;
        if (decided) {
            // The pixel's bit in its block's word; the block's first pixel
            // to set one lists the block.
            let block = block_of(id, rect.z);
            if (atomicOr(&pixel_list[block_masks_start(view) + block], 1u << bit_in_block(id)) == 0u) {
                let k = atomicAdd(&pixel_list[0], 1u);
                atomicStore(&pixel_list[2u + k], block);
            }
            return;
        }
        let k = atomicAdd(&pixel_list[1], 1u);
        atomicStore(&pixel_list[walk_list_start(view) + k], pixel.x | (pixel.y << 16u));
        return;
    }
    // A miss, judged by the raster: written unless an earlier object of the
    // view judged the pixel this frame.
    let i = pixel.y * params.size.x + pixel.x;
    if (params.first_in_view == 0u && out_owner[i].x == params.stamp) {
        return;
    }
    out_hit[i] = vec4<f32>(0.0);
    out_info[i] = vec4<u32>(OUTCOME_MISS | INFO_RASTER_BIT, 0u, 0u, 0u);
    out_owner[i] = vec2<u32>(params.stamp, params.slot);
}

// Written before the decided tracer and again after it (which defers to
// the walk list the pixels whose segment does not hold up).
@compute @workgroup_size(1, 1, 1)
fn list_dispatch() {
    list_args[0] = (atomicLoad(&pixel_list[0]) + 7u) / 8u;
    list_args[3] = (atomicLoad(&pixel_list[1]) + 63u) / 64u;
    for (var list = 0u; list < 2u; list++) {
        list_args[3u * list + 1u] = 1u;
        list_args[3u * list + 2u] = 1u;
    }
}
