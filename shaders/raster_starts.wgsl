// NLST's first segment from the rasterised hull (hull_raster.wgsl), where it
// can tell, instead of a BVH walk: the segment hull/entries.rs `segments`
// gives first, by the same ray/triangle test (hull.wgsl
// `triangle_crossing`). docs/design.md, "Start points".

// Per pixel: the triangle (index + 1, 0: none) of the nearest entry, and the
// nearest of the exits and the entries behind it (an entry flagged with
// RASTER_ENTRY_BIT).
@group(2) @binding(0) var raster_entry: texture_2d<u32>;
@group(2) @binding(1) var raster_next: texture_2d<u32>;
// The pixels the raster shows a hull triangle at (raster_list.wgsl): the
// count, then one pixel per entry (x | y << 16).
@group(2) @binding(2) var<storage, read> pixel_list: array<u32>;

// begin_pixel for a rasterised object, whose trace is dispatched over its
// list of covered pixels (64 per workgroup), not its rectangle: no lane runs
// for a pixel the raster showed empty.
fn begin_listed_pixel(invocation: vec3<u32>) -> bool {
    let index = (invocation.x / 8u) * 64u + invocation.y * 8u + invocation.x % 8u;
    if (index >= pixel_list[0]) {
        return false;
    }
    let packed = pixel_list[1u + index];
    pixel = vec2<u32>(packed & 0xffffu, packed >> 16u);
    return begin_ray();
}

// What the raster says about the ray.
const RASTER_WALK: u32 = 0u;     // nothing certain: walk the BVH from the eye
const RASTER_EMPTY: u32 = 1u;    // the ray meets no hull triangle
const RASTER_SEGMENT: u32 = 2u;  // `segment` is the first; the walk resumes behind it

struct RasterStart {
    kind: u32,
    segment: Segment,
}

fn raster_start(o: vec3<f32>, d: vec3<f32>) -> RasterStart {
    var start = RasterStart(RASTER_WALK, Segment(0.0, vec3<f32>(0.0), false, 0.0, vec3<f32>(0.0), false));
    if (params.raster_starts == 0u) {
        return start;
    }
    let at = vec2<i32>(pixel);
    let entry = textureLoad(raster_entry, at, 0).x;
    let next = textureLoad(raster_next, at, 0).x;
    if (entry == 0u && next == 0u) {
        stats.rasterised = true;
        start.kind = RASTER_EMPTY;
        return start;
    }
    // No entry (the eye inside the hull), an entry without an exit, or a
    // second entry before the exit (nested segments): the walk's cases.
    if (entry == 0u || next == 0u || (next & RASTER_ENTRY_BIT) != 0u) {
        return start;
    }
    let f = triangle_crossing((entry & ~RASTER_ENTRY_BIT) - 1u, o, d);
    let b = triangle_crossing(next - 1u, o, d);
    if (!(f.ok && f.front && b.ok && !b.front && f.t < b.t)) {
        return start;
    }
    // The entry, then the exit: the walk's first segment, its crossings
    // consumed as `next_segment` would have.
    consume_crossing(b, crossing_scale(o));
    walk_depth = 0u;
    walk_emitted = true;
    stats.rasterised = true;
    start.kind = RASTER_SEGMENT;
    start.segment = Segment(f.t, f.rest, false, b.t, b.rest, true);
    return start;
}
