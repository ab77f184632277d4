// A pixel's camera ray from the view's inverse projection, as
// frame/camera.rs `Camera::ray` forms it: through the pixel centre (rows from
// the top); perspective rays start at the eye, orthographic ones on the near
// plane, parallel. Working from the projection itself (not a rebuilt
// symmetric frustum) makes off-axis, orthographic and jittered projections
// alike; view space keeps the numbers small wherever the camera stands.

struct ViewRay {
    // View space (x right, y up, z backwards, towards the eye), or the world
    // (`world_ray`).
    origin: vec3<f32>,
    dir: vec3<f32>,
}

fn view_space_ray(pixel: vec2<u32>, size: vec2<u32>, view_from_clip: mat4x4<f32>, orthographic: bool) -> ViewRay {
    let ndc = vec2<f32>(
        (f32(pixel.x) + 0.5) / f32(size.x) * 2.0 - 1.0,
        1.0 - (f32(pixel.y) + 0.5) / f32(size.y) * 2.0,
    );
    // Reverse Z: depth 1 is the near plane; 0.5 lies beyond it on every projection.
    let a = view_from_clip * vec4<f32>(ndc, 1.0, 1.0);
    let b = view_from_clip * vec4<f32>(ndc, 0.5, 1.0);
    let near = a.xyz / a.w;
    let dir = normalize(b.xyz / b.w - near);
    return ViewRay(select(vec3<f32>(0.0), near, orthographic), dir);
}

// A view-space vector in the world, given the view's basis.
fn view_to_world(v: vec3<f32>, right: vec3<f32>, up: vec3<f32>, forward: vec3<f32>) -> vec3<f32> {
    return right * v.x + up * v.y - forward * v.z;
}

// A pixel's ray in the world, as the trace formed it: from the view's eye
// (or, orthographic, its plane), `basis` the view's right, up and forward.
fn world_ray(
    pixel: vec2<u32>,
    size: vec2<u32>,
    view_from_clip: mat4x4<f32>,
    orthographic: bool,
    eye: vec3<f32>,
    basis: mat3x3<f32>,
) -> ViewRay {
    let view = view_space_ray(pixel, size, view_from_clip, orthographic);
    let origin = eye + view_to_world(view.origin, basis[0], basis[1], basis[2]);
    return ViewRay(origin, view_to_world(view.dir, basis[0], basis[1], basis[2]));
}

// A world point's reverse-Z depth, on the near plane where nearer.
fn clip_depth(clip_from_world: mat4x4<f32>, p: vec3<f32>) -> f32 {
    let clip = clip_from_world * vec4<f32>(p, 1.0);
    return clamp(clip.z / clip.w, 0.0, 1.0);
}

// The pixel an invocation of an 8×8 workgroup takes, relative to the
// workgroup grid's origin: lavapipe runs 8 invocations in lock step (local
// index order), and these take a 4×2 block, not a row of 8, whose pixels'
// work differs less (a silhouette crosses fewer 4×2 blocks): the grabbed
// sphere's trace pass 3 to 4% faster on lavapipe, the undeformed bar's
// within the noise (docs/design.md, "Where lavapipe spends its time").
fn tile_pixel(id: vec2<u32>) -> vec2<u32> {
    let lane = id & vec2<u32>(7u);
    return (id & vec2<u32>(~7u)) + vec2<u32>((lane.y & 1u) * 4u + (lane.x & 3u), (lane.y >> 1u) * 2u + (lane.x >> 2u));
}
