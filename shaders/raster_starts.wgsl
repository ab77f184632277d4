// NLST's first segment from the rasterised hull (hull_raster.wgsl), where it
// can tell, instead of a BVH walk: the segment hull/entries.rs `segments`
// gives first, by the same ray/triangle test (hull.wgsl
// `triangle_crossing`). docs/design.md, "Start points".

// Per pixel: the triangle (index + 1, 0: none) of the nearest entry, of the
// nearest exit, and of the nearest entry behind the first.
@group(2) @binding(0) var raster_entry: texture_2d<u32>;
@group(2) @binding(1) var raster_exit: texture_2d<u32>;
@group(2) @binding(2) var raster_second_entry: texture_2d<u32>;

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
    let exit = textureLoad(raster_exit, at, 0).x;
    if (entry == 0u && exit == 0u) {
        stats.rasterised = true;
        start.kind = RASTER_EMPTY;
        return start;
    }
    // An exit first (the eye inside the hull) or an entry without an exit:
    // the walk's cases.
    if (entry == 0u || exit == 0u) {
        return start;
    }
    let f = triangle_crossing(entry - 1u, o, d);
    let b = triangle_crossing(exit - 1u, o, d);
    if (!(f.ok && f.front && b.ok && !b.front && f.t < b.t)) {
        return start;
    }
    // A second entry before the exit nests the segment: the walk's case.
    let second = textureLoad(raster_second_entry, at, 0).x;
    if (second != 0u) {
        let f2 = triangle_crossing(second - 1u, o, d);
        if (!(f2.ok && f2.t > b.t)) {
            return start;
        }
    }
    // The entry, then the exit: the walk's first segment, its crossings
    // consumed (hull.wgsl `next_crossing`).
    walk_t = max(walk_t, b.t + 1e-5 * (1.0 + length(o)));
    walk_depth = 0u;
    walk_emitted = true;
    stats.rasterised = true;
    start.kind = RASTER_SEGMENT;
    start.segment = Segment(f.t, f.rest, false, b.t, b.rest, true);
    return start;
}
