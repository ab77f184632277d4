// The inverse-mapping baselines and the entry point of their shader: mirrors
// crates/nlst/src/trace/inverse.rs.

// March the straight world ray, x̂ = D⁻¹(o + tω) by continuation
// Newton, step λ·f(x̂) as if it were a world distance.
fn trace_inverse(lambda: f32) -> Result {
    begin_walk();
    for (var si = 0u; si < MAX_SEGMENTS; si++) {
        let seg = next_segment(ray_o, ray_d);
        if (!seg.ok) {
            break;
        }
        let start = segment_start(seg, false);
        if (start.outcome != OUTCOME_MISS) {
            return ended(start.outcome);
        }
        var x = start.x;
        var t = select(seg.t_enter, 0.0, seg.starts_inside);
        loop {
            if (stats.steps >= params.max_steps) {
                return ended(OUTCOME_BUDGET_EXHAUSTED);
            }
            stats.steps += 1u;
            let eps_world = hit_epsilon(t);
            // The CPU solves to 1% of the hit threshold; f32 stops at ~1e-6 of the size.
            let s = invert(ray_o + ray_d * t, x, max(0.01 * eps_world, 1e-6 * params.object_size), 32u);
            if (s.outcome != OUTCOME_MISS) {
                return ended(s.outcome);
            }
            x = s.x;
            let d = deform(x);
            stats.jac_evals += 1u;
            let r = sdf_distance(x);
            stats.sdf_evals += 1u;
            if (!(abs(r) < 3.0e38)) {
                return ended(OUTCOME_FAILED);
            }
            // Overshooting into the shape (r < 0) also stops here: a wrong hit.
            if (r < eps_world / sigma_max(d.j)) {
                return finish_hit(x, t, r, si);
            }
            if (t > seg.t_exit + eps_world) {
                break;
            }
            t += lambda * r;
        }
    }
    return ended(OUTCOME_MISS);
}

@compute @workgroup_size(8, 8, 1)
fn trace_main(@builtin(global_invocation_id) invocation: vec3<u32>) {
    if (!begin_pixel(invocation)) {
        return;
    }
    end_pixel(trace_inverse(select(1.0, params.step_factor, params.method == TRACE_REDUCED)));
}
