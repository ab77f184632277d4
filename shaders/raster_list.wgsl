// The pixels a rasterised object's trace runs over: those of its screen
// rectangle where the raster (hull_raster.wgsl) shows a hull triangle,
// packed into a list. Lavapipe runs a tracer's whole code for every group of
// 8 invocations, also where none of them traces anything (docs/design.md,
// "Where lavapipe spends its time"), so the tracer is dispatched over this
// list (raster_starts.wgsl `begin_listed_pixel`), not over the rectangle.
// A pixel the raster shows empty is a miss, written here as the tracer's
// `end_pixel` writes one.

@group(0) @binding(0) var raster_entry: texture_2d<u32>;
@group(0) @binding(1) var raster_next: texture_2d<u32>;
// The count, then one pixel per entry (x | y << 16); the count is cleared
// before each object's list.
@group(0) @binding(2) var<storage, read_write> pixel_list: array<atomic<u32>>;
// The tracer's indirect dispatch: workgroups of 64 listed pixels.
@group(0) @binding(3) var<storage, read_write> list_args: array<u32>;
// The tracer's own group 1 (trace.wgsl).
@group(1) @binding(0) var<uniform> params: TraceParams;
@group(1) @binding(1) var<storage, read_write> out_hit: array<vec4<f32>>;
@group(1) @binding(2) var<storage, read_write> out_info: array<vec4<u32>>;
@group(1) @binding(3) var<storage, read_write> out_owner: array<vec2<u32>>;
@group(1) @binding(4) var<storage, read> rects: array<vec4<u32>>;

@compute @workgroup_size(8, 8, 1)
fn list_covered_pixels(@builtin(global_invocation_id) id: vec3<u32>) {
    let rect = rects[params.slot];
    let pixel = id.xy + rect.xy;
    if (id.x >= rect.z || id.y >= rect.w || pixel.x >= params.size.x || pixel.y >= params.size.y) {
        return;
    }
    let at = vec2<i32>(pixel);
    if (textureLoad(raster_entry, at, 0).x != 0u || textureLoad(raster_next, at, 0).x != 0u) {
        let k = atomicAdd(&pixel_list[0], 1u);
        atomicStore(&pixel_list[1u + k], pixel.x | (pixel.y << 16u));
        return;
    }
    // A miss, judged by the raster: written unless an earlier object of the
    // view judged the pixel this frame.
    let i = pixel.y * params.size.x + pixel.x;
    if (out_owner[i].x == params.stamp) {
        return;
    }
    out_hit[i] = vec4<f32>(0.0);
    out_info[i] = vec4<u32>(OUTCOME_MISS | INFO_RASTER_BIT, 0u, 0u, 0u);
    out_owner[i] = vec2<u32>(params.stamp, params.slot);
}

@compute @workgroup_size(1, 1, 1)
fn list_dispatch() {
    list_args[0] = (atomicLoad(&pixel_list[0]) + 63u) / 64u;
    list_args[1] = 1u;
    list_args[2] = 1u;
}
