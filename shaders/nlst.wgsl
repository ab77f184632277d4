// Non-linear sphere tracing and undeformed sphere tracing, and the entry point
// of their shader: mirrors crates/nlst/src/trace/nlst.rs and sphere.rs.

// Adaptive Bogacki–Shampine substeps over rest length r (nlst.rs).
struct Advance {
    x: vec3<f32>,
    t: f32,
    h: f32,
    outcome: u32,
}

fn bogacki_shampine(x0: vec3<f32>, t0: f32, r: f32, k1_in: Slope, sig: f32, h_in: f32) -> Advance {
    let tau = max(params.tolerance * params.pixel_angle, 1e-12);
    var x = x0;
    var t = t0;
    var k1 = k1_in;
    var remaining = r;
    var h = min(h_in, r);
    var h_next = h_in;
    while (remaining > 1e-6 * r) {
        if (stats.substeps >= params.max_substeps) {
            return Advance(x, t, h_next, OUTCOME_BUDGET_EXHAUSTED);
        }
        stats.substeps += 1u;
        h = min(h, remaining);
        let k2 = eval_slope(x + k1.dir * (0.5 * h));
        let k3 = eval_slope(x + k2.dir * (0.75 * h));
        if (!k2.ok || !k3.ok) {
            return Advance(x, t, h_next, OUTCOME_FOLD_OVER);
        }
        let xn = x + (k1.dir * (2.0 / 9.0) + k2.dir * (1.0 / 3.0) + k3.dir * (4.0 / 9.0)) * h;
        let tn = t + (k1.dt * (2.0 / 9.0) + k2.dt / 3.0 + k3.dt * (4.0 / 9.0)) * h;
        let k4 = eval_slope(xn);
        if (!k4.ok) {
            return Advance(x, t, h_next, OUTCOME_FOLD_OVER);
        }
        let e = (k1.dir * -5.0 + k2.dir * 6.0 + k3.dir * 8.0 + k4.dir * -9.0) * (h / 72.0);
        let rate = sig * length(e) / max(h * k1.dt, 1e-30);
        var factor = 5.0;
        if (rate > 0.0) {
            factor = clamp(0.9 * sqrt(tau / rate), 0.2, 5.0);
        }
        if (rate <= tau) {
            x = xn;
            t = tn;
            k1 = k4;
            remaining -= h;
            h_next = h * factor;
        }
        h *= factor;
    }
    return Advance(x, t, h_next, OUTCOME_MISS);
}

fn trace_nlst() -> Result {
    find_segments(ray_o, ray_d);
    for (var si = 0u; si < segment_count; si++) {
        let seg = segments[si];
        let start = segment_start(seg);
        if (start.outcome != OUTCOME_MISS) {
            return ended(start.outcome);
        }
        var x = start.x;
        var t = select(seg.t_enter, 0.0, seg.starts_inside);
        var h = 3.4e38;
        loop {
            if (stats.steps >= params.max_steps) {
                return ended(OUTCOME_BUDGET_EXHAUSTED);
            }
            stats.steps += 1u;
            let r = sdf_distance(x);
            stats.sdf_evals += 1u;
            let d = deform(x);
            stats.jac_evals += 1u;
            let k1 = slope_of(d.j);
            if (!k1.ok) {
                return ended(OUTCOME_FOLD_OVER);
            }
            let sig = sigma_max(d.j);
            let eps_world = hit_epsilon(t);
            let eps = eps_world / sig;
            if (r < eps) {
                return finish_hit(x, t, r, si, true);
            }
            if (t > seg.t_exit + eps_world) {
                break;
            }
            if (r < 3.0 * eps) {
                stats.substeps += 1u;
                x += k1.dir * r;
                t += k1.dt * r;
            } else {
                let a = bogacki_shampine(x, t, r, k1, sig, h);
                if (a.outcome != OUTCOME_MISS) {
                    return ended(a.outcome);
                }
                x = a.x;
                t = a.t;
                h = a.h;
            }
        }
    }
    return ended(OUTCOME_MISS);
}

// sphere.rs: the undeformed shape, world space, the hull undeformed.
fn trace_sphere() -> Result {
    find_segments(ray_o, ray_d);
    for (var si = 0u; si < segment_count; si++) {
        let seg = segments[si];
        var t = seg.t_enter;
        loop {
            if (stats.steps >= params.max_steps) {
                return ended(OUTCOME_BUDGET_EXHAUSTED);
            }
            stats.steps += 1u;
            let r = sdf_distance(ray_o + ray_d * t);
            stats.sdf_evals += 1u;
            let eps = hit_epsilon(t);
            if (r < eps) {
                return finish_hit(ray_o + ray_d * t, t, r, si, true);
            }
            if (t > seg.t_exit + eps) {
                break;
            }
            t += r;
        }
    }
    return ended(OUTCOME_MISS);
}

@compute @workgroup_size(8, 8, 1)
fn trace_main(@builtin(global_invocation_id) invocation: vec3<u32>) {
    if (!begin_pixel(invocation)) {
        return;
    }
    if (params.method == TRACE_SPHERE) {
        end_pixel(trace_sphere());
    } else {
        end_pixel(trace_nlst());
    }
}
