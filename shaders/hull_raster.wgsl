// The deformed hull rasterised from the view, for NLST's start points
// (docs/design.md, "Start points"). Two passes of one vertex shader: the
// entries (triangles a ray from the eye meets from outside), keeping the
// nearest fragment per pixel, and recording per pixel, by atomics, the
// depths of the nearest entry and of the nearest one behind it; then (shader
// def `NLST_RASTER_NEXT`) the exits, keeping the nearest, flagged
// (RASTER_ENTRY_BIT) where an entry behind the nearest comes before it
// (the segments nest, the walk's case). So what the first pass's second
// depth shows is whether anything follows the first segment, and the second
// pass draws only the exits: on lavapipe each triangle drawn costs about a
// microsecond of setup, and the entries are half of them. Written are
// triangle indices plus one (0: none), never positions: the tracer
// (raster_starts.wgsl) recomputes each crossing with the BVH walk's own
// ray/triangle test, so a rasterised start is the walked one to the bit.
// The images are the view's, kept from object to object: each pass first
// clears them over the object's screen rectangle alone (`clear_rect_vertex`).

@group(0) @binding(0) var<storage, read> words: array<u32>;
@group(0) @binding(1) var<uniform> object_layout: GpuLayout;
@group(0) @binding(2) var<storage, read> deformed: array<vec4<f32>>;
@group(1) @binding(0) var<uniform> params: TraceParams;
// Per view entry: the traced screen rectangle (origin.xy, extent.xy), from
// rects.wgsl: the part of the images a pass clears (`clear_rect_vertex`).
@group(1) @binding(1) var<storage, read> rects: array<vec4<u32>>;
// Per pixel (row-major over the view, whose size the images have): the bits
// of the nearest entry's depth, then of the nearest entry's strictly behind
// it (0: none; zero before the first pass: the list pass zeroes each pixel
// of the rectangle once it has read it). Reverse Z: the nearer, the
// greater, and a positive f32's bits order as its value does. Written by
// every entry fragment, whether or not it wins the depth test: a shader with
// side effects runs before the depth test unless it asks for early tests.
@group(2) @binding(0) var<storage, read_write> entry_depths: array<atomic<u32>>;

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
    // the triangle's plane sees the same side, and so does every ray of an
    // orthographic view, all parallel.
    let n = cross(b.xyz - a.xyz, c.xyz - a.xyz);
    let orthographic = params.orthographic != 0u;
    var toward = a.xyz - params.eye_object;
    if (orthographic) {
        let ray = view_space_ray(vec2<u32>(0u), params.size, params.view_from_clip, true);
        toward = (params.object_from_world * vec4<f32>(view_to_world(ray.dir, params.right, params.up, params.forward), 0.0)).xyz;
    }
    let entry = dot(toward, n) < 0.0;
#ifdef NLST_RASTER_NEXT
    let drawn = !entry;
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
    // the view depth, z/w = near / depth). An orthographic view's w is 1:
    // its depths, affine along the parallel rays, map the object's depths
    // onto [1, 0.5] (`GpuTraceParams::raster_depth_near`), and what lies
    // before the plane the rays start on goes past the near plane, clipped
    // as the walk never meets it.
    if (orthographic) {
        clip.z = 1.0 - (-view.z - params.raster_depth_near) / params.raster_depth_span;
    } else {
        let scale = length(params.world_from_object[0].xyz);
        clip.z = 1e-6 * params.object_size * scale;
    }
    return RasterVertex(clip, (triangle + 1u) | select(0u, RASTER_ENTRY_BIT, entry));
}

// This pixel's two depths in `entry_depths`.
fn depths_at(position: vec4<f32>) -> u32 {
    let at = vec2<u32>(position.xy);
    return 2u * (at.y * params.size.x + at.x);
}

// The entries pass: the nearest wins the depth test. Each fragment also
// keeps the two nearest distinct depths: whichever of it and the nearest so
// far loses goes on to the second (every depth but the nearest loses once;
// the first fragment of a pixel has nothing to push, the usual case).
@fragment
fn raster_triangle(v: RasterVertex) -> @location(0) u32 {
    let i = depths_at(v.position);
    let depth = bitcast<u32>(v.position.z);
    let nearest = atomicMax(&entry_depths[i], depth);
    if (nearest != 0u && nearest != depth) {
        atomicMax(&entry_depths[i + 1u], min(nearest, depth));
    }
    return v.triangle;
}

// The second pass: the exits; the nearest wins the depth test, flagged
// where the nearest entry behind the first comes before it.
@fragment
fn raster_nearest_exit(v: RasterVertex) -> @location(0) u32 {
    let behind = atomicLoad(&entry_depths[depths_at(v.position) + 1u]);
    return v.triangle | select(0u, RASTER_ENTRY_BIT, behind > bitcast<u32>(v.position.z));
}

// Each pass starts by clearing its images over the object's rectangle alone,
// drawn as two triangles (depth 0, the far plane of reverse Z, and no
// triangle), not by clearing the whole images: on lavapipe a cleared
// attachment costs every tile of the view (docs/design.md, "Start points").
// The list pass reads nothing outside the rectangle.
@vertex
fn clear_rect_vertex(@builtin(vertex_index) index: u32) -> @builtin(position) vec4<f32> {
    let rect = rects[params.slot];
    // Two triangles' corners, in units of the rectangle's extent.
    var across = array<u32, 6>(0u, 1u, 0u, 1u, 1u, 0u);
    var down = array<u32, 6>(0u, 0u, 1u, 0u, 1u, 1u);
    let corner = vec2<u32>(across[index % 6u], down[index % 6u]);
    let at = vec2<f32>(rect.xy + rect.zw * corner) / vec2<f32>(params.size);
    return vec4<f32>(at.x * 2.0 - 1.0, 1.0 - at.y * 2.0, 0.0, 1.0);
}

@fragment
fn clear_rect() -> @location(0) u32 {
    return 0u;
}
