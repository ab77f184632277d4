// Ray crossings with the deformed hull and their pairing into segments:
// mirrors crates/nlst/src/hull/entries.rs and bvh.rs. The BVH's topology is the
// CPU's, uploaded once; its boxes and the vertices are hull_update.wgsl's.
//
// No per-ray arrays and no traversal stack: the BVH is walked by escape links,
// and the crossings are found one at a time, nearest first, as the segments
// are consumed (the CPU sorts all of them; the order and pairing are the same).

// Where the crossing is on its triangle: the barycentrics (u, v) of the
// triangle's second and third vertex. Its rest point (`crossing_rest`) is
// read only for the crossings a segment keeps: the walk tests many more
// triangles than it keeps, and each rest point is nine more scattered reads.
struct Crossing {
    t: f32,
    front: bool,
    triangle: u32,
    uv: vec2<f32>,
    ok: bool,
}

struct Segment {
    t_enter: f32,
    rest_guess: vec3<f32>,
    starts_inside: bool,
    t_exit: f32,
    rest_exit: vec3<f32>,
    ok: bool,
}

const FAR: f32 = 3.4e38;

// The walk through the ray's crossings: those at t ≤ walk_t are consumed, and
// so are those on the side of the last one consumed up to walk_same_until
// (its duplicates on triangles that share its edge).
var<private> walk_t: f32;
var<private> walk_same_until: f32;
var<private> walk_front: bool;
var<private> walk_depth: u32;
var<private> walk_emitted: bool;
var<private> walk_done: bool;

fn hull_vertex(i: u32) -> vec4<f32> {
    return deformed[i];
}

// A BVH node's box corner (0: lower, 1: upper; an empty box has min > max),
// its w the node's walk links (hull_update.wgsl `refit_nodes`).
fn node_corner(node: u32, corner: u32) -> vec4<f32> {
    return deformed[object_layout.hull_vertex_count + 2u * node + corner];
}

fn node_min(node: u32) -> vec3<f32> {
    return node_corner(node, 0u).xyz;
}

fn node_max(node: u32) -> vec3<f32> {
    return node_corner(node, 1u).xyz;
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
fn triangle_crossing(tri: u32, o: vec3<f32>, d: vec3<f32>) -> Crossing {
    let none = Crossing(0.0, false, 0u, vec2<f32>(0.0), false);
    let base = object_layout.hull_triangles + 3u * tri;
    let i0 = words[base];
    let i1 = words[base + 1u];
    let i2 = words[base + 2u];
    let va = hull_vertex(i0);
    let vb = hull_vertex(i1);
    let vc = hull_vertex(i2);
    // w = 0: the deformation sent the vertex to NaN or infinity.
    if (va.w * vb.w * vc.w == 0.0) {
        return none;
    }
    let a = va.xyz;
    let e1 = vb.xyz - a;
    let e2 = vc.xyz - a;
    let pv = cross(d, e2);
    let det = dot(e1, pv);
    if (abs(det) < 1e-30) {
        return none;
    }
    let inv = 1.0 / det;
    let tv = o - a;
    let u = dot(tv, pv) * inv;
    let slack = 1e-6;
    if (!(u >= -slack && u <= 1.0 + slack)) {
        return none;
    }
    let qv = cross(tv, e1);
    let v = dot(d, qv) * inv;
    if (!(v >= -slack && u + v <= 1.0 + slack)) {
        return none;
    }
    let t = dot(e2, qv) * inv;
    if (!(t > 0.0)) {
        return none;
    }
    // The hull faces outward: its front side is an entry.
    return Crossing(t, det > 0.0, tri, vec2<f32>(u, v), true);
}

// The rest-space point of crossing `c` (entries.rs `Crossing::rest`, which
// the CPU computes with every crossing).
fn crossing_rest(c: Crossing) -> vec3<f32> {
    let base = object_layout.hull_triangles + 3u * c.triangle;
    let u = c.uv.x;
    let v = c.uv.y;
    return load_vec3(object_layout.hull_rest + 3u * words[base]) * (1.0 - u - v)
        + load_vec3(object_layout.hull_rest + 3u * words[base + 1u]) * u
        + load_vec3(object_layout.hull_rest + 3u * words[base + 2u]) * v;
}

// The two nearest entries and the two nearest exits beyond t_min: one
// stackless walk, skipping boxes that start beyond all four. Every crossing up
// to `until` (the nearer of the second entry and the second exit) is then known
// in order: for a ray through a simple part, one walk finds its whole segment.
struct Known {
    f1: Crossing,
    f2: Crossing,
    b1: Crossing,
    b2: Crossing,
    until: f32,
}

var<private> known: Known;

fn no_crossing() -> Crossing {
    return Crossing(FAR, false, 0u, vec2<f32>(0.0), false);
}

fn nearest_crossings(o: vec3<f32>, d: vec3<f32>, t_min: f32) -> Known {
    var n = Known(no_crossing(), no_crossing(), no_crossing(), no_crossing(), FAR);
    let count = object_layout.bvh_node_count;
    let inv = 1.0 / d;
    var node = 0u;
    // Each node is visited at most once. Its box's corners carry its links
    // (hull_update.wgsl `refit_nodes`): lavapipe reads a storage buffer lane
    // by lane inside a loop, so each load saved is one such loop less per
    // node (docs/design.md, "Where lavapipe spends its time").
    for (var guard = 0u; guard < count && node < count; guard++) {
        let lo = node_corner(node, 0u);
        let hi = node_corner(node, 1u);
        let escape = u32(lo.w);
        let span = box_interval(lo.xyz, hi.xyz, o, inv);
        if (span.x > span.y || span.y <= t_min || span.x > max(n.f2.t, n.b2.t)) {
            node = escape;
            continue;
        }
        if (hi.w < 0.0) {
            // An inner node: its first child.
            node = u32(-1.0 - hi.w);
            continue;
        }
        let first = u32(hi.w);
        let prims = words[object_layout.bvh_nodes + 2u * node];
        for (var i = 0u; i < prims; i++) {
            let c = triangle_crossing(words[object_layout.bvh_prims + first + i], o, d);
            if (!(c.ok && c.t > t_min) || (c.front == walk_front && c.t <= walk_same_until)) {
                continue;
            }
            if (c.front) {
                if (c.t < n.f1.t) {
                    n.f2 = n.f1;
                    n.f1 = c;
                } else if (c.t < n.f2.t) {
                    n.f2 = c;
                }
            } else if (c.t < n.b1.t) {
                n.b2 = n.b1;
                n.b1 = c;
            } else if (c.t < n.b2.t) {
                n.b2 = c;
            }
        }
        node = escape;
    }
    n.until = min(n.f2.t, n.b2.t);
    return n;
}

fn begin_walk() {
    walk_t = 0.0;
    walk_same_until = 0.0;
    walk_front = false;
    walk_depth = 0u;
    walk_emitted = false;
    walk_done = false;
    known = Known(no_crossing(), no_crossing(), no_crossing(), no_crossing(), -1.0);
}

// The nearest known crossing that is certain (t ≤ until), taken out of
// `known` with its same-side duplicates within `scale` (a ray through a
// shared edge meets both triangles: one crossing).
fn pop_known(scale: f32) -> Crossing {
    var c = no_crossing();
    if (known.f1.ok && known.f1.t <= known.until) {
        c = known.f1;
    }
    if (known.b1.ok && known.b1.t <= known.until && known.b1.t < c.t) {
        c = known.b1;
    }
    if (!c.ok) {
        return c;
    }
    if (c.front) {
        known.f1 = known.f2;
        known.f2 = no_crossing();
        if (known.f1.ok && known.f1.t - c.t <= scale) {
            known.f1 = no_crossing();
        }
    } else {
        known.b1 = known.b2;
        known.b2 = no_crossing();
        if (known.b1.ok && known.b1.t - c.t <= scale) {
            known.b1 = no_crossing();
        }
    }
    return c;
}

// Crossings closer than this along the ray from `o` are one crossing (a ray
// through an edge that two triangles share meets both).
fn crossing_scale(o: vec3<f32>) -> f32 {
    return 1e-5 * (1.0 + length(o));
}

// Consumes the walk's crossings up to `c`: the walk resumes behind it, and
// skips `c`'s duplicates within `scale`, but not a crossing of the other side
// there: a hull folded into layers thinner than `scale` (the GPU's is far
// coarser than the CPU's f64 one) keeps every layer's entry and exit.
fn consume_crossing(c: Crossing, scale: f32) {
    walk_t = max(walk_t, c.t);
    walk_same_until = c.t + scale;
    walk_front = c.front;
}

// The next crossing in t order.
fn next_crossing(o: vec3<f32>, d: vec3<f32>) -> Crossing {
    let scale = crossing_scale(o);
    var c = pop_known(scale);
    if (!c.ok && !walk_done) {
        known = nearest_crossings(o, d, walk_t);
        // No second entry and no second exit: no box was skipped for its
        // distance, so the walk saw every crossing beyond walk_t and `known`
        // holds them all. Once they are consumed there is nothing left to
        // find, and no walk runs just to say so (the twisted bar's walk list
        // 13 to 24% faster, the same pixels: docs/design.md, "Where
        // lavapipe spends its time").
        let saw_all = known.until >= FAR;
        c = pop_known(scale);
        walk_done = !c.ok || saw_all;
    }
    if (c.ok) {
        consume_crossing(c, scale);
    }
    return c;
}

// The next interval in which the ray is inside the hull (`segments` on the
// CPU): nested entries extend it; a ray starting inside gets a first segment
// from t = 0; an entry without an exit ends where the ray leaves the hull's box.
fn next_segment(o: vec3<f32>, d: vec3<f32>) -> Segment {
    var open = false;
    var t_enter = 0.0;
    var rest_guess = vec3<f32>(0.0);
    for (var guard = 0u; guard < MAX_CROSSINGS; guard++) {
        let c = next_crossing(o, d);
        if (!c.ok) {
            break;
        }
        if (c.front) {
            if (walk_depth == 0u) {
                open = true;
                t_enter = c.t;
                rest_guess = crossing_rest(c);
            }
            walk_depth += 1u;
        } else {
            if (walk_depth == 0u && !walk_emitted && !open) {
                walk_emitted = true;
                let rest = crossing_rest(c);
                return Segment(0.0, rest, true, c.t, rest, true);
            }
            walk_depth = max(walk_depth, 1u) - 1u;
            if (walk_depth == 0u && open) {
                walk_emitted = true;
                return Segment(t_enter, rest_guess, false, c.t, crossing_rest(c), true);
            }
        }
    }
    if (open) {
        walk_emitted = true;
        walk_done = true;
        let span = box_interval(node_min(0u), node_max(0u), o, 1.0 / d);
        return Segment(t_enter, rest_guess, false, max(span.y, t_enter), rest_guess, true);
    }
    return Segment(0.0, vec3<f32>(0.0), false, 0.0, vec3<f32>(0.0), false);
}
