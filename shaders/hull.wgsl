// Ray crossings with the deformed hull and their pairing into segments:
// mirrors crates/nlst/src/hull/entries.rs and bvh.rs. The BVH's topology is the
// CPU's, uploaded once; its boxes and the vertices are hull_update.wgsl's.

struct Crossing {
    t: f32,
    front: bool,
    rest: vec3<f32>,
}

struct Segment {
    t_enter: f32,
    rest_guess: vec3<f32>,
    starts_inside: bool,
    t_exit: f32,
    rest_exit: vec3<f32>,
}

var<private> crossings: array<Crossing, MAX_CROSSINGS>;
var<private> crossing_count: u32;
var<private> segments: array<Segment, MAX_SEGMENTS>;
var<private> segment_count: u32;

fn hull_vertex(i: u32) -> vec4<f32> {
    return deformed[i];
}

// A BVH node's box corners (an empty box has min > max).
fn node_min(node: u32) -> vec3<f32> {
    return deformed[object_layout.hull_vertex_count + 2u * node].xyz;
}

fn node_max(node: u32) -> vec3<f32> {
    return deformed[object_layout.hull_vertex_count + 2u * node + 1u].xyz;
}

fn hull_rest_vertex(i: u32) -> vec3<f32> {
    return load_vec3(object_layout.hull_rest + 3u * i);
}

// The ray's parameter interval inside a box, or an empty one.
fn box_interval(lo: vec3<f32>, hi: vec3<f32>, o: vec3<f32>, inv: vec3<f32>) -> vec2<f32> {
    let ta = (lo - o) * inv;
    let tb = (hi - o) * inv;
    let t0 = min(ta, tb);
    let t1 = max(ta, tb);
    return vec2<f32>(max(max(t0.x, t0.y), t0.z), min(min(t1.x, t1.y), t1.z));
}

// Möller–Trumbore with a small edge slack, as on the CPU (`intersect`).
fn add_crossing(tri: u32, o: vec3<f32>, d: vec3<f32>) {
    let base = object_layout.hull_triangles + 3u * tri;
    let i0 = words[base];
    let i1 = words[base + 1u];
    let i2 = words[base + 2u];
    let va = hull_vertex(i0);
    let vb = hull_vertex(i1);
    let vc = hull_vertex(i2);
    // w = 0: the deformation sent the vertex to NaN or infinity.
    if (va.w * vb.w * vc.w == 0.0) {
        return;
    }
    let a = va.xyz;
    let e1 = vb.xyz - a;
    let e2 = vc.xyz - a;
    let pv = cross(d, e2);
    let det = dot(e1, pv);
    if (abs(det) < 1e-30) {
        return;
    }
    let inv = 1.0 / det;
    let tv = o - a;
    let u = dot(tv, pv) * inv;
    let slack = 1e-6;
    if (u < -slack || u > 1.0 + slack) {
        return;
    }
    let qv = cross(tv, e1);
    let v = dot(d, qv) * inv;
    if (v < -slack || u + v > 1.0 + slack) {
        return;
    }
    let t = dot(e2, qv) * inv;
    if (!(t > 0.0)) {
        return;
    }
    let front = det > 0.0;
    // Merge a duplicate on a shared edge.
    let scale = 1e-5 * (1.0 + length(o));
    for (var k = 0u; k < crossing_count; k++) {
        if (abs(crossings[k].t - t) <= scale && crossings[k].front == front) {
            return;
        }
    }
    let rest = hull_rest_vertex(i0) * (1.0 - u - v) + hull_rest_vertex(i1) * u + hull_rest_vertex(i2) * v;
    // Insert sorted, keeping the nearest MAX_CROSSINGS.
    var k = min(crossing_count, MAX_CROSSINGS - 1u);
    if (crossing_count == MAX_CROSSINGS && t >= crossings[k].t) {
        return;
    }
    while (k > 0u && crossings[k - 1u].t > t) {
        crossings[k] = crossings[k - 1u];
        k -= 1u;
    }
    crossings[k] = Crossing(t, front, rest);
    crossing_count = min(crossing_count + 1u, MAX_CROSSINGS);
}

fn find_crossings(o: vec3<f32>, d: vec3<f32>) {
    crossing_count = 0u;
    if (object_layout.bvh_node_count == 0u) {
        return;
    }
    let inv = 1.0 / d;
    var stack: array<u32, BVH_STACK>;
    var top = 1u;
    stack[0] = 0u;
    while (top > 0u) {
        top -= 1u;
        let node = stack[top];
        let span = box_interval(node_min(node), node_max(node), o, inv);
        if (span.x > span.y || span.y <= 0.0) {
            continue;
        }
        let count = words[object_layout.bvh_nodes + 2u * node];
        let first = words[object_layout.bvh_nodes + 2u * node + 1u];
        if (count == 0u) {
            if (top + 2u <= BVH_STACK) {
                stack[top] = first;
                stack[top + 1u] = first + 1u;
                top += 2u;
            }
        } else {
            for (var i = 0u; i < count; i++) {
                add_crossing(words[object_layout.bvh_prims + first + i], o, d);
            }
        }
    }
}

// Pairs crossings into inside intervals (`segments` on the CPU).
fn find_segments(o: vec3<f32>, d: vec3<f32>) {
    find_crossings(o, d);
    segment_count = 0u;
    var depth = 0u;
    var open = false;
    var t_enter = 0.0;
    var rest_guess = vec3<f32>(0.0);
    for (var i = 0u; i < crossing_count; i++) {
        let c = crossings[i];
        if (c.front) {
            if (depth == 0u) {
                open = true;
                t_enter = c.t;
                rest_guess = c.rest;
            }
            depth += 1u;
        } else {
            if (depth == 0u && segment_count == 0u && !open) {
                segments[0] = Segment(0.0, c.rest, true, c.t, c.rest);
                segment_count = 1u;
                continue;
            }
            depth = max(depth, 1u) - 1u;
            if (depth == 0u && open && segment_count < MAX_SEGMENTS) {
                segments[segment_count] = Segment(t_enter, rest_guess, false, c.t, c.rest);
                segment_count += 1u;
                open = false;
            }
        }
    }
    if (open && segment_count < MAX_SEGMENTS) {
        let span = box_interval(node_min(0u), node_max(0u), o, 1.0 / d);
        segments[segment_count] = Segment(t_enter, rest_guess, false, max(span.y, t_enter), rest_guess);
        segment_count += 1u;
    }
}
