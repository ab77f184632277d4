// The deformed hull rasterised from the view, for NLST's start points
// (docs/design.md, "Start points"). Two passes of one vertex shader: the
// entries (triangles a ray from the eye meets from outside), keeping the
// nearest fragment per pixel; then (shader def `NLST_RASTER_NEXT`) the exits
// and the entries behind the first pass's nearest, so what wins there is the
// nearest exit unless an entry comes before it (RASTER_ENTRY_BIT); each entry
// behind the nearest also marks its pixel, won or not, which shows whether
// anything follows the first segment. Written are triangle
// indices plus one (0: none), never positions: the tracer
// (raster_starts.wgsl) recomputes each crossing with the BVH walk's own
// ray/triangle test, so a rasterised start is the walked one to the bit.

@group(0) @binding(0) var<storage, read> words: array<u32>;
@group(0) @binding(1) var<uniform> object_layout: GpuLayout;
@group(0) @binding(2) var<storage, read> deformed: array<vec4<f32>>;
@group(1) @binding(0) var<uniform> params: TraceParams;
// The entries pass's depth (the second pass).
@group(2) @binding(0) var nearest_entry_depth: texture_depth_2d;
// Per pixel (row-major over the images): an entry lies behind the nearest
// (cleared before the second pass). Written by every such fragment, whether
// or not it wins the depth test: a shader with side effects runs before the
// depth test unless it asks for early tests.
@group(2) @binding(1) var<storage, read_write> raster_behind: array<atomic<u32>>;

struct RasterVertex {
    @invariant @builtin(position) position: vec4<f32>,
    // Triangle index plus one, with RASTER_ENTRY_BIT for an entry.
    @location(0) @interpolate(flat) triangle: u32,
}

// One vertex of triangle vertex_index / 3 (no vertex buffer: the hull's
// triangles and deformed vertices are read as the tracer reads them).
@vertex
fn raster_vertex(@builtin(vertex_index) index: u32) -> RasterVertex {
    let triangle = index / 3u;
    let base = object_layout.hull_triangles + 3u * triangle;
    let a = deformed[words[base]];
    let b = deformed[words[base + 1u]];
    let c = deformed[words[base + 2u]];
    // hull.wgsl `triangle_crossing`: a ray meets the front (an entry) where
    // it runs against n = (b − a) × (c − a); every ray from the eye through
    // the triangle's plane sees the same side.
    let n = cross(b.xyz - a.xyz, c.xyz - a.xyz);
    let entry = dot(a.xyz - params.eye_object, n) < 0.0;
#ifdef NLST_RASTER_NEXT
    let drawn = true;
#else
    let drawn = entry;
#endif
    // w = 0: a vertex the deformation sent to NaN or infinity (skipped by
    // the walk too). Triangles not drawn collapse to one point.
    if (a.w * b.w * c.w == 0.0 || !drawn) {
        return RasterVertex(vec4<f32>(2.0, 2.0, 0.5, 1.0), 0u);
    }
    let p = deformed[words[base + index % 3u]].xyz;
    // View space from the eye (no large coordinates), then the projection.
    let w = (params.world_from_object * vec4<f32>(p - params.eye_object, 0.0)).xyz;
    let view = vec3<f32>(dot(w, params.right), dot(w, params.up), -dot(w, params.forward));
    var clip = params.clip_from_view * vec4<f32>(view, 1.0);
    // Depth only orders the crossings along each ray: reverse Z with a near
    // plane a millionth of the object from the eye and no far plane, so
    // nothing the walk would meet is clipped (a perspective view's clip w is
    // the view depth, z/w = near / depth).
    let scale = length(params.world_from_object[0].xyz);
    clip.z = 1e-6 * params.object_size * scale;
    return RasterVertex(clip, (triangle + 1u) | select(0u, RASTER_ENTRY_BIT, entry));
}

// The entries pass.
@fragment
fn raster_triangle(v: RasterVertex) -> @location(0) u32 {
    return v.triangle;
}

// The second pass: exits, and entries strictly behind the nearest one
// (reverse Z: smaller depth is farther); the nearest of them wins the depth
// test, and each such entry marks its pixel in `raster_behind`.
@fragment
fn raster_behind_nearest(v: RasterVertex) -> @location(0) u32 {
    if ((v.triangle & RASTER_ENTRY_BIT) != 0u) {
        let at = vec2<u32>(v.position.xy);
        let nearest = textureLoad(nearest_entry_depth, vec2<i32>(at), 0);
        if (v.position.z >= nearest) {
            discard;
        }
        atomicStore(&raster_behind[at.y * textureDimensions(nearest_entry_depth).x + at.x], 1u);
    }
    return v.triangle;
}
