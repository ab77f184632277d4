// Non-linear sphere tracing and undeformed sphere tracing, and the entry point
// of their shader: mirrors crates/nlst/src/trace/nlst.rs and sphere.rs.

// What the next evaluation of D is for.
const AT_STEP: u32 = 0u;   // a sphere step's start x (its slope k1, the hit test)
const AT_STAGE: u32 = 1u;  // a substep's Euler end point (its Newton step back)
const AT_START: u32 = 2u;  // the segment's start point (trace.wgsl `segment_start`)
const AT_BEGIN: u32 = 3u;  // nothing evaluated yet: D at the start's guess next

// nlst.rs `trace`, written as one loop around one evaluation of D (and one of
// the SDF), so the deformer stack is inlined once, not at every use: the
// segment's start point (Newton), the sphere steps and the predictor–corrector
// substeps of each (nlst.rs `predictor_corrector`: an Euler step, then one
// Newton step back onto the ray with that one evaluation's D and J). The hit
// is refined and shaded with the J of the sphere step that found it
// (mod.rs `hit`), with no evaluation of D of its own.
//
// `decided` (a constant at each call, so the shader compiler drops the code
// it excludes): the ray is the raster's one segment with nothing behind it
// (raster_list.wgsl), traced without the hull walk; where the raster's
// segment does not hold up, the pixel is deferred to the walking tracer.
fn trace_nlst(decided: bool) -> Result {
    if (!decided) {
        begin_walk();
    }
    // The first segment from the rasterised hull where it can tell
    // (raster_starts.wgsl), the rest by the walk.
    let raster = raster_start(ray_o, ray_d, decided);
    if (raster.kind == RASTER_EMPTY) {
        return ended(OUTCOME_MISS);
    }
    if (decided && raster.kind != RASTER_SEGMENT) {
        deferred_to_walk = true;
        return ended(OUTCOME_MISS);
    }
    stats.decided = decided;
    let segments = select(MAX_SEGMENTS, 1u, decided);
    for (var si = 0u; si < segments; si++) {
        var seg = raster.segment;
        if (!decided && (si > 0u || raster.kind != RASTER_SEGMENT)) {
            seg = next_segment(ray_o, ray_d);
        }
        if (!seg.ok) {
            break;
        }
#ifdef NLST_START_BEFORE_LOOP
        // The start point before the loop (a second copy of the deformer
        // stack: faster to run, slower to compile; specialised tracers): at
        // an entry one evaluation of D, straight-line code.
        let start = segment_start(seg, decided);
        if (start.outcome != OUTCOME_MISS) {
            return ended(start.outcome);
        }
        var newton = newton_begin(start.x);
        var at = AT_STEP;
        // D and J at the hull's rest point (entry_start) or at Newton's
        // last iterate (from inside): the first sphere step evaluates no
        // more (mod.rs `segment_start`).
        var d = start.d;
#else
        // The start point first, in the loop: D at the hull's rest point,
        // then one Newton step (at an entry) or Newton goal after goal
        // (from inside).
        var newton = newton_begin(start_guess(seg));
        var at = AT_BEGIN;
        var goal = 1u;
        var d = Deformed(newton.x, IDENTITY3);
#endif
        var x = newton.x;
        var t = select(seg.t_enter, 0.0, seg.starts_inside);
        // The sphere step's slope at x (from J at x, or at the last
        // substep's Euler end beside it).
        var k1 = Slope(vec3<f32>(0.0), 0.0, false);
        var r_step = 0.0;
        var remaining = 0.0;
        var h = 0.0;
        // The smallest substep (the hit threshold in rest units), and the
        // centre of the sphere step's surface-free ball.
        var h_min = 0.0;
        var x_ball = x;
        // The hit: the distance of the sphere step that found it (its J is
        // d's: the loop ends before the next evaluation). Whatever the loop
        // assigns, lavapipe carries from iteration to iteration for each of
        // the 8 invocations it runs in lock step, so it keeps no copy of J
        // and no Euler end point (docs/design.md, "Where lavapipe spends its
        // time").
        var hit_r = 0.0;
        // The loop ends at a hit or past the segment's exit. A hit's
        // gradient (four SDF evaluations) and refinement come after it, not
        // in it, where lavapipe would run them at every evaluation
        // (docs/design.md, "Where lavapipe spends its time").
        var found = false;
        // Whether the loop ended for a reason of its own: llvmpipe
        // (lavapipe) ends every loop of a group of 8 invocations, without a
        // word, once their loops together have run 65,535 iterations (Mesa's
        // LP_MAX_TGSI_LOOP_ITERATIONS). A pixel whose loop it ends so is
        // flagged, not drawn where it stopped (docs/design.md, "Where
        // lavapipe spends its time"). Other devices have no such limit.
        var left = false;
        // Each iteration evaluates D once, at its end (`continuing`), where
        // the next one needs it: the first uses the start's, so the stack
        // has one call site here and the start's last evaluation is not
        // repeated.
        loop {
            if (at == AT_STEP && stats.steps >= params.max_steps) {
                return ended(OUTCOME_BUDGET_EXHAUSTED);
            }
#ifndef NLST_START_BEFORE_LOOP
            if (at == AT_BEGIN) {
                at = AT_START;
                continue;
            }
#endif
            // J's factors, for the slope and the Newton step back: one
            // evaluation, one factoring.
            let cj = cramer3(d.j);
            let k = slope_from(cj);
#ifndef NLST_START_BEFORE_LOOP
            if (at == AT_START) {
                if (seg.starts_inside) {
                    let state = newton_update(&newton, d, cj, start_goal(seg, goal), inside_start_tolerance(), INSIDE_START_ITERATIONS);
                    if (state == NEWTON_FOLD) {
                        return ended(OUTCOME_FOLD_OVER);
                    }
                    if (state == NEWTON_STALLED) {
                        return ended(OUTCOME_FAILED);
                    }
                    if (state == NEWTON_EVALUATE) {
                        continue;
                    }
                    if (!(newton.residual < 3.0e38)) {
                        return ended(OUTCOME_FAILED);
                    }
                    if (goal < start_goals(seg)) {
                        goal += 1u;
                        newton = newton_begin(newton.x);
                        continue;
                    }
                } else {
                    // At an entry: one Newton step from this first
                    // evaluation, at the hull's rest point.
                    let start = entry_start(seg, newton.x, d, cj);
                    if (start.outcome != OUTCOME_MISS) {
                        return ended(start.outcome);
                    }
                    newton.x = start.x;
                }
                // The first sphere step takes D and J from the start's last
                // evaluation: at x from inside, at the hull's rest point
                // one unevaluated step from x at an entry (mod.rs
                // `entry_start`).
                x = newton.x;
                x_ball = x;
                at = AT_STEP;
                if (stats.steps >= params.max_steps) {
                    return ended(OUTCOME_BUDGET_EXHAUSTED);
                }
            }
#endif
            if (at == AT_STAGE) {
                if (!k.ok) {
                    return ended(OUTCOME_FOLD_OVER);
                }
                // The Newton step from the Euler end q (where `continuing`
                // evaluated D) back to the ray point nearest D(q); t is read
                // off D, not integrated.
                let q = x + k1.dir * h;
                let t_star = dot(d.p - ray_o, ray_d);
                let back = cramer_solve(cj, d.p - (ray_o + ray_d * t_star));
                let max_back = MAX_CORRECTION_RATIO * r_step;
                if (back.ok && dot(back.x, back.x) <= max_back * max_back) {
                    var xc = q - back.x;
                    var tc = t_star;
                    let from_centre = length(xc - x_ball);
                    if (from_centre > r_step) {
                        // Back into the ball, along the chord; t by the slope.
                        tc -= (from_centre - r_step) * k.dt;
                        xc = x_ball + (xc - x_ball) * (r_step / from_centre);
                    }
                    x = xc;
                    t = tc;
                    remaining -= h;
                    h *= 2.0;
                } else if (h <= h_min) {
                    // A jump in J (nlst.rs `predictor_corrector`): the
                    // Euler step across it, with the Newton step cut to
                    // the largest kept, where it stays in the ball.
                    stats.forced += 1u;
                    x = q;
                    t += k1.dt * h;
                    if (back.ok) {
                        let cut = back.x * min(MAX_CORRECTION_RATIO * r_step / length(back.x), 1.0);
                        let from_ball = q - cut - x_ball;
                        if (dot(from_ball, from_ball) < r_step * r_step) {
                            x = q - cut;
                        }
                    }
                    remaining -= h;
                } else {
                    if (stats.substeps >= params.max_substeps) {
                        return ended(OUTCOME_BUDGET_EXHAUSTED);
                    }
                    stats.substeps += 1u;
                    h = max(h * 0.5, h_min);
                    continue;
                }
                k1 = k;
                if (remaining > 1e-6 * r_step) {
                    if (stats.substeps >= params.max_substeps) {
                        return ended(OUTCOME_BUDGET_EXHAUSTED);
                    }
                    stats.substeps += 1u;
                    h = min(h, remaining);
                    continue;
                }
                at = AT_STEP;
                // The sphere step below takes J from this evaluation.
                if (stats.steps >= params.max_steps) {
                    continue;
                }
            } else {
                // AT_STEP's own evaluation, at x.
                k1 = k;
            }
            // AT_STEP: the sphere step from x.
            stats.steps += 1u;
            let r = sdf_distance(x);
            stats.sdf_evals += 1u;
            if (!k1.ok) {
                return ended(OUTCOME_FOLD_OVER);
            }
            let sig = sigma_max(d.j);
            note_closest(r * sig, t);
            let eps_world = hit_epsilon(t);
            let eps = eps_world / sig;
            if (r < eps) {
                hit_r = r;
                found = true;
                break;
            }
            if (t > seg.t_exit + eps_world) {
                left = true;
                break;
            }
            if (r < 3.0 * eps) {
                stats.substeps += 1u;
                x += k1.dir * r;
                t += k1.dt * r;
                continue;
            }
            if (stats.substeps >= params.max_substeps) {
                return ended(OUTCOME_BUDGET_EXHAUSTED);
            }
            stats.substeps += 1u;
            r_step = r;
            remaining = r;
            h_min = eps;
            x_ball = x;
            h = r;
            at = AT_STAGE;
            continuing {
                var q = x;
#ifndef NLST_START_BEFORE_LOOP
                if (at == AT_START) {
                    q = newton.trial;
                }
#endif
                if (at == AT_STAGE) {
                    q = x + k1.dir * h;
                }
                // A sphere step past the budget ends the trace unevaluated.
                if (!(at == AT_STEP && stats.steps >= params.max_steps)) {
                    d = deform(q);
                    stats.jac_evals += 1u;
                }
            }
        }
        if (!found && !left) {
            return ended(OUTCOME_BUDGET_EXHAUSTED);
        }
        if (found) {
            // mod.rs `hit`: the gradient at x, the refinement along the
            // step's slope, the normal from the step's J.
            let g = sdf_gradient(x, params.gradient_step);
            stats.sdf_evals += 4u;
            let refined = refine_along(x, t, hit_r, g, k1);
            if (refined.ok) {
                x = refined.x;
                t = refined.t;
            }
            return hit_result(t, x, g, d.j, si);
        }
    }
    return ended(OUTCOME_MISS);
}

// sphere.rs `undeformed_hit`: the straight ray's Newton step, no deformation.
fn finish_hit_undeformed(t0: f32, r: f32, segment: u32) -> Result {
    let g = sdf_gradient(ray_o + ray_d * t0, params.gradient_step);
    stats.sdf_evals += 4u;
    var t = t0;
    let slope = dot(g, ray_d);
    if (r > 0.0 && slope < -0.05 * length(g)) {
        t += min(r / -slope, 16.0 * r);
    }
    return hit_result(t, ray_o + ray_d * t, g, IDENTITY3, segment);
}

// sphere.rs `trace`'s inner loop: the straight ray from t_start to t_exit: a hit, a spent
// budget, or OUTCOME_MISS where it leaves the interval. The loop ends at a
// hit, whose gradient (four SDF evaluations) comes after it: in it,
// lavapipe would run them at every step (docs/design.md, "Where lavapipe
// spends its time").
fn march_straight(t_start: f32, t_exit: f32, segment: u32) -> Result {
    var t = t_start;
    var r = 0.0;
    loop {
        if (stats.steps >= params.max_steps) {
            return ended(OUTCOME_BUDGET_EXHAUSTED);
        }
        stats.steps += 1u;
        r = sdf_distance(ray_o + ray_d * t);
        stats.sdf_evals += 1u;
        note_closest(r, t);
        let eps = hit_epsilon(t);
        if (r < eps) {
            break;
        }
        if (t > t_exit + eps) {
            return ended(OUTCOME_MISS);
        }
        t += r;
    }
    return finish_hit_undeformed(t, r, segment);
}

// sphere.rs: the undeformed shape, world space, the hull undeformed.
fn trace_sphere() -> Result {
    begin_walk();
    for (var si = 0u; si < MAX_SEGMENTS; si++) {
        let seg = next_segment(ray_o, ray_d);
        if (!seg.ok) {
            break;
        }
        let result = march_straight(seg.t_enter, seg.t_exit, si);
        if (result.outcome != OUTCOME_MISS) {
            return result;
        }
    }
    return ended(OUTCOME_MISS);
}

// An object with no deformer layers (sphere.rs on one segment): the straight
// ray sphere traced through the hull's bounding box, which encloses the hull
// and so the shape. One box test per pixel instead of the hull walk: the
// distance itself skips the empty space inside the box.
fn trace_rigid() -> Result {
    let span = box_interval(node_min(0u), node_max(0u), ray_o, 1.0 / ray_d);
    if (!(span.x <= span.y) || span.y < 0.0) {
        return ended(OUTCOME_MISS);
    }
    return march_straight(max(span.x, 0.0), span.y, 0u);
}

@compute @workgroup_size(8, 8, 1)
fn trace_main(@builtin(global_invocation_id) invocation: vec3<u32>) {
#ifdef NLST_UNDEFORMED
    // No deformer layers: the ray is straight, NLST is sphere tracing. Such
    // objects are never rasterised: without the list's code, which lavapipe
    // would run for every group of pixels, the trace takes a tenth less.
    if (begin_pixel(invocation)) {
        end_pixel(trace_rigid());
    }
#else
    var inside = false;
    if (params.raster_starts != 0u) {
        // The listed pixels the raster does not decide alone.
        inside = begin_listed_pixel(invocation, false);
    } else {
        inside = begin_pixel(invocation);
    }
    if (!inside) {
        return;
    }
#ifndef NLST_ONLY
    // The undeformed method, for the parity tests' comparisons. The plugin's
    // pipelines leave it out (shader def NLST_ONLY): lavapipe would run its
    // code, a second hull walk among it, for every pixel NLST traces.
    if (params.method == TRACE_SPHERE) {
        end_pixel(trace_sphere());
        return;
    }
#endif
    end_pixel(trace_nlst(false));
#endif
}

// A rasterised object's pixels whose ray the raster decides (one segment,
// nothing behind it): NLST without the hull walk, whose code lavapipe would
// otherwise run for every one of them (docs/design.md, "Where lavapipe
// spends its time"). Dispatched before trace_main, which takes the pixels
// it defers.
@compute @workgroup_size(8, 8, 1)
fn trace_decided(@builtin(global_invocation_id) invocation: vec3<u32>) {
    if (!begin_listed_pixel(invocation, true)) {
        return;
    }
    let result = trace_nlst(true);
    if (deferred_to_walk) {
        defer_to_walk();
        return;
    }
    end_pixel(result);
}
