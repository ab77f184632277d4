// The pixels a rasterised object's traces run over: those of its screen
// rectangle where the raster (hull_raster.wgsl) shows a hull triangle,
// packed into two lists. Lavapipe runs a tracer's whole code for every group
// of 8 invocations, also where none of them traces anything (docs/design.md,
// "Where lavapipe spends its time"), so the tracers are dispatched over
// these lists (raster_starts.wgsl `begin_listed_pixel`), not over the
// rectangle: the decided list (an entry, then an exit, and no entry behind
// the nearest: the ray's one segment is the raster's) goes to the tracer
// without the hull walk (nlst.wgsl `trace_decided`), the walk list to the
// one with it. A pixel the raster shows empty is a miss, written here as the
// tracer's `end_pixel` writes one.

@group(0) @binding(0) var raster_entry: texture_2d<u32>;
@group(0) @binding(1) var raster_next: texture_2d<u32>;
// Per pixel (row-major over the images): the depths of the nearest entry
// and of the nearest entry behind it (0: none), from the entries pass.
@group(0) @binding(2) var<storage, read> entry_depths: array<u32>;
// The decided and the walk list's counts (cleared before each object), then
// `n` slots for each list (x | y << 16 per pixel).
@group(0) @binding(3) var<storage, read_write> pixel_list: array<atomic<u32>>;
// The tracers' indirect dispatches, workgroups of 64 listed pixels: the
// decided list's, then the walk list's.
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
    // Listed in the order the lanes take them (4×2 blocks, view_ray.wgsl
    // `tile_pixel`), so the tracers' lanes, 8 consecutive slots, do too.
    let id = tile_pixel(invocation.xy);
    let pixel = id + rect.xy;
    if (id.x >= rect.z || id.y >= rect.w || pixel.x >= params.size.x || pixel.y >= params.size.y) {
        return;
    }
    let at = vec2<i32>(pixel);
    let entry = textureLoad(raster_entry, at, 0).x;
    let next = textureLoad(raster_next, at, 0).x;
    if (entry != 0u || next != 0u) {
        // raster_starts.wgsl `raster_start`'s one segment, nothing behind it.
        let exit = entry != 0u && next != 0u && (next & RASTER_ENTRY_BIT) == 0u;
        let decided = exit && entry_depths[2u * (pixel.y * textureDimensions(raster_entry).x + pixel.x) + 1u] == 0u;
        let list = select(1u, 0u, decided);
        let k = atomicAdd(&pixel_list[list], 1u);
        let slots = (arrayLength(&pixel_list) - 2u) / 2u;
        atomicStore(&pixel_list[2u + list * slots + k], pixel.x | (pixel.y << 16u));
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
    for (var list = 0u; list < 2u; list++) {
        list_args[3u * list] = (atomicLoad(&pixel_list[list]) + 63u) / 64u;
        list_args[3u * list + 1u] = 1u;
        list_args[3u * list + 2u] = 1u;
    }
}
