// NLST's first segment from the rasterised hull (hull_raster.wgsl), where it
// can tell, instead of a BVH walk: the segment hull/entries.rs `segments`
// gives first, by the same ray/triangle test (hull.wgsl
// `triangle_crossing`). docs/design.md, "Start points".

// Per pixel: the triangle (index + 1, 0: none) of the nearest entry, and of
// the nearest exit (flagged with RASTER_ENTRY_BIT where an entry behind the
// nearest comes before it).
@group(2) @binding(0) var raster_entry: texture_2d<u32>;
@group(2) @binding(1) var raster_next: texture_2d<u32>;
// The pixels the raster shows a hull triangle at (raster_list.wgsl), in two
// lists (pixel_lists.wgsl).
@group(2) @binding(2) var<storage, read_write> pixel_list: array<atomic<u32>>;

// The listed pixel the decided tracer could not take after all
// (`defer_to_walk`).
var<private> deferred_to_walk: bool;

// begin_pixel for a rasterised object, whose traces are dispatched over its
// lists of covered pixels, not its rectangle: no lane runs for a pixel the
// raster showed empty, nor a group of 8 for a block without a pixel to
// trace. `decided`: the pixels whose whole ray the raster decides (one
// segment, nothing behind it), 8 invocations to each listed block, else the
// others, 64 to each workgroup.
fn begin_listed_pixel(invocation: vec3<u32>, decided: bool) -> bool {
    let index = (invocation.x / 8u) * 64u + invocation.y * 8u + invocation.x % 8u;
    let view = textureDimensions(raster_entry);
    if (decided) {
        let slot = index / 8u;
        if (slot >= atomicLoad(&pixel_list[0])) {
            return false;
        }
        let block = atomicLoad(&pixel_list[2u + slot]);
        let bit = index % 8u;
        if ((atomicLoad(&pixel_list[block_masks_start(view) + block]) & (1u << bit)) == 0u) {
            return false;
        }
        let rect = rects[params.slot];
        pixel = rect.xy + block_pixel(block, bit, rect.z);
    } else {
        if (index >= atomicLoad(&pixel_list[1])) {
            return false;
        }
        let packed = atomicLoad(&pixel_list[walk_list_start(view) + index]);
        pixel = vec2<u32>(packed & 0xffffu, packed >> 16u);
    }
    deferred_to_walk = false;
    return begin_ray();
}

// Hands the decided tracer's pixel to the walk list (traced after it).
fn defer_to_walk() {
    let k = atomicAdd(&pixel_list[1], 1u);
    atomicStore(&pixel_list[walk_list_start(textureDimensions(raster_entry)) + k], pixel.x | (pixel.y << 16u));
}

// What the raster says about the ray.
const RASTER_WALK: u32 = 0u;     // nothing certain: walk the BVH from the eye
const RASTER_EMPTY: u32 = 1u;    // the ray meets no hull triangle
const RASTER_SEGMENT: u32 = 2u;  // `segment` is the first; the walk resumes behind it

struct RasterStart {
    kind: u32,
    segment: Segment,
}

// `decided`: for the tracer without the walk (its walk state untouched).
fn raster_start(o: vec3<f32>, d: vec3<f32>, decided: bool) -> RasterStart {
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
    if (!decided) {
        consume_crossing(b, crossing_scale(o));
        walk_depth = 0u;
        walk_emitted = true;
    }
    stats.rasterised = true;
    start.kind = RASTER_SEGMENT;
    start.segment = Segment(f.t, crossing_rest(f), false, b.t, crossing_rest(b), true);
    return start;
}
