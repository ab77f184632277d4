// Per view, one invocation per object: the object's screen rectangle from its
// deformed bounds (written by the GPU hull update, so the CPU never needs
// them), and the indirect dispatch that traces just that rectangle.

@group(0) @binding(0) var<storage, read> all_params: array<TraceParams>;
// Per bounds slot: (min, 0), (max, 0) of the deformed hull in object space.
@group(0) @binding(1) var<storage, read> object_bounds: array<vec4<f32>>;
// Per entry: origin.xy, extent.xy.
@group(0) @binding(2) var<storage, read_write> out_rects: array<vec4<u32>>;
// Per entry: workgroups x, y, z of the trace dispatch.
@group(0) @binding(3) var<storage, read_write> out_args: array<u32>;
@group(0) @binding(4) var<uniform> entry_count: vec4<u32>;

fn write_rect(k: u32, rect: vec4<u32>) {
    out_rects[k] = rect;
    out_args[3u * k] = (rect.z + 7u) / 8u;
    out_args[3u * k + 1u] = (rect.w + 7u) / 8u;
    out_args[3u * k + 2u] = 1u;
}

@compute @workgroup_size(64, 1, 1)
fn object_rects(@builtin(global_invocation_id) id: vec3<u32>) {
    let k = id.x;
    if (k >= entry_count.x) {
        return;
    }
    let p = all_params[k];
    let lo = object_bounds[2u * p.bounds_slot].xyz;
    let hi = object_bounds[2u * p.bounds_slot + 1u].xyz;
    if (any(lo > hi)) {
        write_rect(k, vec4<u32>(0u));
        return;
    }
    let clip_from_object = p.clip_from_world * p.world_from_object;
    var ndc_lo = vec2<f32>(3.4e38);
    var ndc_hi = vec2<f32>(-3.4e38);
    for (var c = 0u; c < 8u; c++) {
        let corner = select(lo, hi, vec3<bool>((c & 1u) != 0u, (c & 2u) != 0u, (c & 4u) != 0u));
        let clip = clip_from_object * vec4<f32>(corner, 1.0);
        // A box reaching behind the camera covers the view.
        if (!(clip.w > 1e-6)) {
            write_rect(k, vec4<u32>(0u, 0u, p.size));
            return;
        }
        let ndc = clip.xy / clip.w;
        ndc_lo = min(ndc_lo, ndc);
        ndc_hi = max(ndc_hi, ndc);
    }
    let s = vec2<f32>(p.size);
    // NDC y points up, pixel rows go down.
    let x0 = clamp(floor((ndc_lo.x * 0.5 + 0.5) * s.x), 0.0, s.x);
    let x1 = clamp(ceil((ndc_hi.x * 0.5 + 0.5) * s.x), 0.0, s.x);
    let y0 = clamp(floor((0.5 - ndc_hi.y * 0.5) * s.y), 0.0, s.y);
    let y1 = clamp(ceil((0.5 - ndc_lo.y * 0.5) * s.y), 0.0, s.y);
    if (!(x1 > x0 && y1 > y0)) {
        write_rect(k, vec4<u32>(0u));
        return;
    }
    write_rect(k, vec4<u32>(u32(x0), u32(y0), u32(x1 - x0), u32(y1 - y0)));
}
