// What every tracer shares, one invocation per pixel: mirrors
// crates/nlst/src/trace/mod.rs. Writes per pixel the ray parameter and world
// normal of the hit, and outcome and work counts. The tracers themselves are in
// nlst.wgsl (NLST, undeformed) and inverse.wgsl (the inverse-mapping
// baselines): two shaders, so neither inlines the other's deformer calls.

// Every object of a view writes into the same per-pixel buffers; the nearest
// hit wins, and a pixel stamped with an older frame is empty (no clearing).
@group(1) @binding(0) var<uniform> params: TraceParams;
// Per pixel: (world t, world normal.xyz); for a fringe (INFO_FRINGE_BIT), a
// miss within a pixel of the surface: (world t, footprints, 0, 0) of its
// closest approach.
@group(1) @binding(1) var<storage, read_write> out_hit: array<vec4<f32>>;
// Per pixel: (outcome | segment << 8, steps, SDF evaluations, Jacobian evaluations).
@group(1) @binding(2) var<storage, read_write> out_info: array<vec4<u32>>;
// Per pixel: (frame stamp, the slot of the object that wrote it).
@group(1) @binding(3) var<storage, read_write> out_owner: array<vec2<u32>>;
// Per slot: the traced screen rectangle (origin.xy, extent.xy), from rects.wgsl.
@group(1) @binding(4) var<storage, read> rects: array<vec4<u32>>;
// Per pixel, where `params.write_rest` (a deformed object in a view with
// motion vectors): its hit's rest point (xyz, 1), from which
// deformation_motion.wgsl finds where the point was a frame ago.
@group(1) @binding(5) var<storage, read_write> out_rest: array<vec4<f32>>;

struct Stats {
    steps: u32,
    substeps: u32,
    sdf_evals: u32,
    jac_evals: u32,
    // Substeps forced across a jump in J (TraceStats::forced_steps).
    forced: u32,
    // The first segment came from the rasterised hull (raster_starts.wgsl).
    rasterised: bool,
    // The raster decided the whole ray: no walk (nlst.wgsl `trace_decided`).
    decided: bool,
}

var<private> stats: Stats;
// The ray in object space, and object units per world unit along it.
var<private> ray_o: vec3<f32>;
var<private> ray_d: vec3<f32>;
var<private> ray_scale: f32;
// The pixel's width where the ray starts, object units (0: perspective).
var<private> pixel_width: f32;
var<private> pixel: vec2<u32>;
// The ray's closest approach to the surface so far: (distance in pixel
// footprints, object-space t) (trace/mod.rs `Closest`). A miss within a
// pixel of the surface keeps it, for the composite's silhouette coverage.
var<private> closest: vec2<f32>;

struct Slope {
    dir: vec3<f32>,
    dt: f32,
    ok: bool,
}

// v̂ = J⁻¹ω (nlst.rs `slope`) from J's factors (object.wgsl `cramer3`); not
// ok where J folds.
fn slope_from(c: Cramer3) -> Slope {
    if (!(c.det > params.fold_det)) {
        return Slope(vec3<f32>(0.0), 0.0, false);
    }
    let s = cramer_solve(c, ray_d);
    let len = length(s.x);
    if (!s.ok || !(len > 0.0) || len > 3.0e38) {
        return Slope(vec3<f32>(0.0), 0.0, false);
    }
    let inv = 1.0 / len;
    return Slope(s.x * inv, inv, true);
}

// An upper bound of j's largest singular value, within 10%
// (math.rs `sigma_max_bound`: Gershgorin, then Newton steps down to the
// largest eigenvalue of jᵀj): no acos or cos, which lavapipe runs at every
// evaluation of D (docs/design.md, "Where lavapipe spends its time").
fn sigma_max(j: mat3x3<f32>) -> f32 {
    let m = transpose(j) * j;
    let o = abs(vec3<f32>(m[1].x, m[2].x, m[2].y));
    let bound = max(max(m[0].x + o.x + o.y, m[1].y + o.x + o.z), m[2].z + o.y + o.z);
    if (!(bound > 0.0)) {
        return sqrt(max(bound, 0.0));
    }
    // In units of the bound: the cubic's terms near 1, far from f32's limits.
    let k = 1.0 / bound;
    let a = vec3<f32>(m[0].x, m[1].y, m[2].z) * k;
    let off = o * k;
    let least = max(max(a.x, a.y), a.z);
    let trace = a.x + a.y + a.z;
    let minors = a.x * a.y - off.x * off.x + a.x * a.z - off.y * off.y + a.y * a.z - off.z * off.z;
    let d = determinant(j) * k * sqrt(k);
    let det = d * d;
    var l = 1.0;
    for (var i = 0u; i < SIGMA_BOUND_NEWTON_STEPS; i++) {
        let p = ((l - trace) * l + minors) * l - det;
        let dp = (3.0 * l - 2.0 * trace) * l + minors;
        if (p > 0.0 && dp > 0.0) {
            l = max(l - p / dp, least);
        }
    }
    return sqrt(max(l * bound, 0.0));
}

// The pixel footprint at object-space distance `t` (trace/mod.rs `Ray::footprint`).
fn footprint(t: f32) -> f32 {
    return pixel_width + t * params.pixel_angle;
}

// A sphere step's distance `distance` (object units) at `t` (mod.rs `Closest::note`).
fn note_closest(distance: f32, t: f32) {
    let q = distance / max(footprint(t), 1e-30);
    if (q < closest.x) {
        closest = vec2<f32>(q, t);
    }
}

fn hit_epsilon(t: f32) -> f32 {
    return max(params.hit_fraction * footprint(t), 1e-7 * params.object_size);
}

struct Result {
    outcome: u32,
    t: f32,
    normal: vec3<f32>,
    // The rest-space hit point.
    rest: vec3<f32>,
    segment: u32,
}

fn ended(outcome: u32) -> Result {
    return Result(outcome, 0.0, vec3<f32>(0.0), vec3<f32>(0.0), 0u);
}

// mod.rs `hit` at rest point `x` given the gradient `g` and Jacobian `j` at
// the (refined) hit.
fn hit_result(t: f32, x: vec3<f32>, g: vec3<f32>, j: mat3x3<f32>, segment: u32) -> Result {
    let n = solve3(transpose(j), g);
    var normal = vec3<f32>(0.0);
    if (n.ok && length(n.x) > 0.0) {
        normal = normalize(n.x);
    }
    return Result(OUTCOME_HIT, t, normal, x, segment);
}

// mod.rs `hit`'s refinement: the forward Newton step along the curve of slope
// v = J⁻¹ω onto the surface, by at most 16 r. `ok` false: no step.
struct Refined {
    x: vec3<f32>,
    t: f32,
    ok: bool,
}

fn refine_hit(x: vec3<f32>, t: f32, r: f32, g: vec3<f32>, j: mat3x3<f32>) -> Refined {
    let v = solve3(j, ray_d);
    if (r > 0.0 && v.ok) {
        let len = length(v.x);
        let slope = dot(g, v.x / len);
        if (slope < -0.05 * length(g) && len > 0.0) {
            let ds = min(r / -slope, 16.0 * r);
            return Refined(x + v.x / len * ds, t + ds / len, true);
        }
    }
    return Refined(x, t, false);
}

// refine_hit along a slope already known at x (`k`, ok: J⁻¹ω normalised).
fn refine_along(x: vec3<f32>, t: f32, r: f32, g: vec3<f32>, k: Slope) -> Refined {
    if (r > 0.0) {
        let slope = dot(g, k.dir);
        if (slope < -0.05 * length(g)) {
            let ds = min(r / -slope, 16.0 * r);
            return Refined(x + k.dir * ds, t + ds * k.dt, true);
        }
    }
    return Refined(x, t, false);
}

// mod.rs `hit` for tracers that have not evaluated D at x yet.
fn finish_hit(x: vec3<f32>, t: f32, r: f32, segment: u32) -> Result {
    let g = sdf_gradient(x, params.gradient_step);
    stats.sdf_evals += 4u;
    var at = Refined(x, t, true);
    var refined = false;
    // D at x, then (if the refinement moves) at the refined point: one call site.
    loop {
        let d = deform(at.x);
        stats.jac_evals += 1u;
        if (refined) {
            return hit_result(at.t, at.x, g, d.j, segment);
        }
        at = refine_hit(x, t, r, g, d.j);
        if (!at.ok) {
            return hit_result(t, x, g, d.j, segment);
        }
        refined = true;
    }
    return ended(OUTCOME_FAILED);
}

// Damped Newton on D(x̂) = goal (inverse.rs `invert`), one evaluation of D
// at a time (`newton_update`), so that NLST's tracer runs it inside the loop
// around its one evaluation of D: a second inlined copy of the deformer
// stack doubled lavapipe's compile time.
struct Newton {
    // The accepted iterate, and where D is evaluated next.
    x: vec3<f32>,
    trial: vec3<f32>,
    step: vec3<f32>,
    lambda: f32,
    residual: f32,
    first: bool,
    done: u32,
}

// What `newton_update` says.
const NEWTON_EVALUATE: u32 = 0u;   // evaluate D at `trial` next
const NEWTON_CONVERGED: u32 = 1u;  // `x` is the answer (unless `residual` is not finite)
const NEWTON_FOLD: u32 = 2u;       // J folds at `x`
const NEWTON_STALLED: u32 = 3u;    // `iterations` steps and not within `tolerance` (inverse.rs `NotConverged`)

fn newton_begin(guess: vec3<f32>) -> Newton {
    return Newton(guess, guess, vec3<f32>(0.0), 1.0, 0.0, true, 0u);
}

// One evaluation `d` of D at n.trial (`cj` the factors of its J): the
// trial accepted (then the Newton step from it) or the line search halved.
fn newton_update(n: ptr<function, Newton>, d: Deformed, cj: Cramer3, goal: vec3<f32>, tolerance: f32, iterations: u32) -> u32 {
    let rn = length(d.p - goal);
    if (!((*n).first || rn < (*n).residual || (*n).lambda < 1.0 / 64.0)) {
        (*n).lambda *= 0.5;
        (*n).trial = (*n).x - (*n).step * (*n).lambda;
        return NEWTON_EVALUATE;
    }
    if (!(*n).first) {
        (*n).done += 1u;
    }
    (*n).first = false;
    (*n).x = (*n).trial;
    (*n).residual = rn;
    if (rn <= tolerance) {
        return NEWTON_CONVERGED;
    }
    if ((*n).done >= iterations) {
        return NEWTON_STALLED;
    }
    if (!(cj.det > params.fold_det)) {
        return NEWTON_FOLD;
    }
    let s = cramer_solve(cj, d.p - goal);
    if (!s.ok) {
        return NEWTON_FOLD;
    }
    (*n).step = s.x;
    (*n).lambda = 1.0;
    (*n).trial = (*n).x - s.x;
    return NEWTON_EVALUATE;
}

// `d`: D and J at `x`, Newton's last evaluation (inverse.rs
// `invert_with_jacobian`).
struct Start {
    x: vec3<f32>,
    outcome: u32,
    d: Deformed,
}

// The whole of `invert` as one loop around one evaluation of D.
fn invert(goal: vec3<f32>, guess: vec3<f32>, tolerance: f32, iterations: u32) -> Start {
    var n = newton_begin(guess);
    var d = Deformed(guess, IDENTITY3);
    loop {
        d = deform(n.trial);
        stats.jac_evals += 1u;
        let state = newton_update(&n, d, cramer3(d.j), goal, tolerance, iterations);
        if (state == NEWTON_FOLD) {
            return Start(n.x, OUTCOME_FOLD_OVER, d);
        }
        if (state == NEWTON_STALLED) {
            return Start(n.x, OUTCOME_FAILED, d);
        }
        if (state == NEWTON_CONVERGED) {
            break;
        }
    }
    if (!(n.residual < 3.0e38)) {
        return Start(n.x, OUTCOME_FAILED, d);
    }
    // Converged: the last evaluation was at n.x (`newton_update` accepts
    // the trial it was given before it stops).
    return Start(n.x, OUTCOME_MISS, d);
}

// mod.rs `segment_start` for a ray starting inside the hull: continuation
// from the exit back to the eye (`start_goals` goals, each solved from the
// last one's answer); at an entry, one goal (`entry_start`).
fn start_goals(seg: Segment) -> u32 {
    return select(1u, 16u, seg.starts_inside);
}

// The i-th goal, i = 1..=start_goals(seg).
fn start_goal(seg: Segment, i: u32) -> vec3<f32> {
    if (seg.starts_inside) {
        return mix(ray_o + ray_d * seg.t_exit, ray_o, f32(i) / 16.0);
    }
    return ray_o + ray_d * seg.t_enter;
}

fn start_guess(seg: Segment) -> vec3<f32> {
    return select(seg.rest_guess, seg.rest_exit, seg.starts_inside);
}

// mod.rs `segment_start` from inside the hull: Newton to 1e-6 of the size,
// up to 32 iterations per goal.
fn inside_start_tolerance() -> f32 {
    return 1e-6 * max(params.object_size, 1.0);
}

const INSIDE_START_ITERATIONS: u32 = 32u;

// mod.rs `entry_start`: from one evaluation `d` of D at the hull's rest
// point `guess` (`cj` the factors of its J), the start one Newton step from
// it, cut to START_STEP_OF_MARGIN times the hull's margin, with `d` (J at the
// guess) for the first sphere step. No loop: llvmpipe runs a loop's body,
// masked, at least once, and carries what it assigns (docs/design.md,
// "Where lavapipe spends its time").
fn entry_start(seg: Segment, guess: vec3<f32>, d: Deformed, cj: Cramer3) -> Start {
    if (!(length(d.p) < 3.0e38)) {
        return Start(guess, OUTCOME_FAILED, d);
    }
    if (!(cj.det > params.fold_det)) {
        return Start(guess, OUTCOME_FOLD_OVER, d);
    }
    let s = cramer_solve(cj, d.p - start_goal(seg, 1u));
    if (!s.ok) {
        return Start(guess, OUTCOME_FOLD_OVER, d);
    }
    let max_step = START_STEP_OF_MARGIN * floats[object_layout.hull_margin];
    let len = length(s.x);
    var step = s.x;
    if (len > max_step) {
        step *= max_step / len;
    }
    return Start(guess - step, OUTCOME_MISS, d);
}

// mod.rs `segment_start`, for the tracers that take it before their loop.
// A decided ray (`decided`, a constant at each call: the shader compiler
// keeps one side) starts at an entry: `entry_start` in straight-line code.
// Any other ray: one loop around one evaluation of D (one copy of the
// stack), `entry_start` after its first evaluation at an entry, Newton goal
// after goal from inside.
fn segment_start(seg: Segment, decided: bool) -> Start {
    if (decided) {
        let d = deform(seg.rest_guess);
        stats.jac_evals += 1u;
        return entry_start(seg, seg.rest_guess, d, cramer3(d.j));
    }
    var n = newton_begin(start_guess(seg));
    var goal = 1u;
    loop {
        let d = deform(n.trial);
        stats.jac_evals += 1u;
        let cj = cramer3(d.j);
        if (!seg.starts_inside) {
            return entry_start(seg, n.trial, d, cj);
        }
        let state = newton_update(&n, d, cj, start_goal(seg, goal), inside_start_tolerance(), INSIDE_START_ITERATIONS);
        if (state == NEWTON_FOLD) {
            return Start(n.x, OUTCOME_FOLD_OVER, d);
        }
        if (state == NEWTON_STALLED) {
            return Start(n.x, OUTCOME_FAILED, d);
        }
        if (state == NEWTON_CONVERGED) {
            if (!(n.residual < 3.0e38)) {
                return Start(n.x, OUTCOME_FAILED, d);
            }
            if (goal >= start_goals(seg)) {
                // The last evaluation was at n.x (`newton_update` accepts
                // the trial it was given before it stops).
                return Start(n.x, OUTCOME_MISS, d);
            }
            goal += 1u;
            n = newton_begin(n.x);
        }
    }
    // Only where the driver ends the loop unasked (llvmpipe's loop limit,
    // docs/design.md "Where lavapipe spends its time"): no start.
    return Start(n.x, OUTCOME_FAILED, Deformed(n.x, IDENTITY3));
}

// camera.rs `ray` for this invocation's pixel, moved into object space
// (trace/mod.rs `Placement`); false outside the traced rectangle.
fn begin_pixel(invocation: vec3<u32>) -> bool {
    // Only the object's screen rectangle is dispatched.
    let rect = rects[params.slot];
    let at = tile_pixel(invocation.xy);
    pixel = at + rect.xy;
    if (at.x >= rect.z || at.y >= rect.w) {
        return false;
    }
    return begin_ray();
}

// begin_pixel for `pixel`, already set; false outside the view.
fn begin_ray() -> bool {
    if (pixel.x >= params.size.x || pixel.y >= params.size.y) {
        return false;
    }
    let view = view_space_ray(pixel, params.size, params.view_from_clip, params.orthographic != 0u);
    // From the eye in object space (rebased on the CPU in f64), plus the
    // orthographic offset on the near plane: no large world coordinates here.
    let offset = view_to_world(view.origin, params.right, params.up, params.forward);
    let dir = view_to_world(view.dir, params.right, params.up, params.forward);
    ray_o = params.eye_object + (params.object_from_world * vec4<f32>(offset, 0.0)).xyz;
    let d = (params.object_from_world * vec4<f32>(dir, 0.0)).xyz;
    ray_scale = length(d);
    ray_d = d / ray_scale;
    // Lengths along the ray scale into object space; angles do not.
    pixel_width = params.pixel_width * ray_scale;
    stats = Stats(0u, 0u, 0u, 0u, 0u, false, false);
    closest = vec2<f32>(3.4e38, 0.0);
    unknown_encoding = false;
    return ray_scale > 0.0 && ray_scale < 3.0e38;
}

// Whether the driver ended this invocation's loops unasked: llvmpipe
// (lavapipe) ends every loop of a group of 8 invocations, without a word,
// once their loops together have run 65,535 iterations (Mesa's
// LP_MAX_TGSI_LOOP_ITERATIONS), and from then on each loop it meets after
// one iteration. So a loop of two iterations at the pixel's end tells
// whether any loop of its group was cut: a walk, a march, a solve, an SDF or
// a stack interpreted. Such pixels are flagged, never drawn from a trace cut
// short (all 8 of the group: some may have finished first, none is wrong).
// Its count is read from a uniform (2, max_steps being at least 1), so that
// the compiler keeps the loop. Other devices have no such limit.
fn loops_were_cut() -> bool {
    let want = select(2u, 3u, params.max_steps == 0u);
    var ran = 0u;
    loop {
        ran += 1u;
        if (ran >= want) {
            break;
        }
    }
    return ran < want;
}

// Writes the pixel unless an earlier object of the view holds a nearer hit
// (or this one missed where another was judged).
fn end_pixel(traced: Result) {
    var result = traced;
    if (loops_were_cut()) {
        result = ended(OUTCOME_BUDGET_EXHAUSTED);
    }
    if (unknown_encoding) {
        result = ended(OUTCOME_FAILED);
    }
    let i = pixel.y * params.size.x + pixel.x;
    // A miss that passed within a pixel of the surface: a silhouette's fringe.
    let fringe = result.outcome == OUTCOME_MISS && closest.x < 1.0;
    // The view's first object has nothing to resolve against (a uniform
    // branch: lavapipe skips the read for every pixel).
    if (params.first_in_view == 0u && out_owner[i].x == params.stamp) {
        let held_info = out_info[i].x;
        let held = held_info & 0xffu;
        let nearer = result.outcome == OUTCOME_HIT && (held != OUTCOME_HIT || result.t / ray_scale < out_hit[i].x);
        let flagged = result.outcome != OUTCOME_MISS && result.outcome != OUTCOME_HIT && held == OUTCOME_MISS;
        // Of two misses, the one that passed nearer a surface.
        let closer = fringe && held == OUTCOME_MISS
            && ((held_info & INFO_FRINGE_BIT) == 0u || closest.x < out_hit[i].y);
        if (!nearer && !flagged && !closer) {
            return;
        }
    }
    var normal = vec3<f32>(0.0);
    let n = transpose(mat3x3<f32>(params.object_from_world[0].xyz, params.object_from_world[1].xyz, params.object_from_world[2].xyz)) * result.normal;
    if (length(n) > 0.0) {
        normal = normalize(n);
    }
    // A fringe's (world t, footprints) of its closest approach.
    out_hit[i] = select(vec4<f32>(result.t / ray_scale, normal), vec4<f32>(closest.y / ray_scale, closest.x, 0.0, 0.0), fringe);
    let flags = select(0u, INFO_FORCED_BIT, stats.forced > 0u) | select(0u, INFO_RASTER_BIT, stats.rasterised)
        | select(0u, INFO_DECIDED_BIT, stats.decided) | select(0u, INFO_FRINGE_BIT, fringe);
    out_info[i] = vec4<u32>(result.outcome | (result.segment << 8u) | flags, stats.steps, stats.sdf_evals, stats.jac_evals);
    out_owner[i] = vec2<u32>(params.stamp, params.slot);
    if (params.write_rest != 0u && result.outcome == OUTCOME_HIT) {
        out_rest[i] = vec4<f32>(result.rest, 1.0);
    }
}

// The SDF gradient by the tetrahedron stencil, as SdfProgram::gradient on the
// CPU. One call site in a loop: sdf_distance is inlined once here, not four
// times (compile time, code size).
fn sdf_gradient(p: vec3<f32>, h: f32) -> vec3<f32> {
    var g = vec3<f32>(0.0);
    for (var k = 0u; k < 4u; k++) {
        // (1,-1,-1), (-1,-1,1), (-1,1,-1), (1,1,1)
        let c = vec3<f32>(select(-1.0, 1.0, k == 0u || k == 3u), select(-1.0, 1.0, k >= 2u), select(-1.0, 1.0, k == 1u || k == 3u));
        g += c * sdf_distance(p + c * h);
    }
    return g / (4.0 * h);
}
