// The deformer layers, one function `<kind>_layer(x, o)` per kind: mirrors
// crates/nlst/src/deform/, layer for layer. Each kind's floats are read at the
// generated offsets <KIND>_<FIELD> (nlst::gpu::layer_layout), where
// nlst::gpu::encode_layer writes them; `o` is the layer's first float among
// the stack's, read through `layer_float` (object.wgsl). The stack of layers
// is deform_stack.wgsl.

struct Deformed {
    p: vec3<f32>,
    j: mat3x3<f32>,
}

fn skew3(q: vec3<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(vec3<f32>(0.0, q.z, -q.y), vec3<f32>(-q.z, 0.0, q.x), vec3<f32>(q.y, -q.x, 0.0));
}

fn diag3(v: f32) -> mat3x3<f32> {
    return IDENTITY3 * v;
}

// Rodrigues: rotation by `theta` about unit `a`.
fn rotation3(a: vec3<f32>, theta: f32) -> mat3x3<f32> {
    let c = cos(theta);
    let s = sin(theta);
    return diag3(c) + skew3(a) * s + outer3(a, a) * (1.0 - c);
}

fn twist_layer(x: vec3<f32>, o: u32) -> Deformed {
    let origin = layer_vec3(o + TWIST_ORIGIN);
    let a = layer_vec3(o + TWIST_AXIS);
    let rate = layer_float(o + TWIST_RATE);
    let r = x - origin;
    let rot = rotation3(a, rate * dot(r, a));
    let rr = rot * r;
    return Deformed(origin + rr, rot + outer3(cross(a, rr), a * rate));
}

fn bend_layer(x: vec3<f32>, o: u32) -> Deformed {
    let origin = layer_vec3(o + BEND_ORIGIN);
    let e = layer_mat3(o + BEND_FRAME);
    let k = layer_float(o + BEND_CURVATURE);
    let ramp = layer_float(o + BEND_RAMP);
    let l = transpose(e) * (x - origin);
    // warp.rs `BendRegion::bent_length`: rise, full part, fall.
    var bent = l.y;
    var ds = 1.0;
    if (ramp > 0.0) {
        let start = layer_float(o + BEND_START);
        let end = layer_float(o + BEND_END);
        let ys = vec2<f32>(l.y, 0.0);
        let rise = clamp(ys - vec2<f32>(start - ramp), vec2<f32>(0.0), vec2<f32>(ramp));
        let fall = clamp(ys - vec2<f32>(end), vec2<f32>(0.0), vec2<f32>(ramp));
        let full = clamp(ys, vec2<f32>(start), vec2<f32>(end)) - vec2<f32>(start);
        let profile = rise * rise / (2.0 * ramp) + full + fall - fall * fall / (2.0 * ramp);
        bent = profile.x - profile.y;
        ds = (rise.x - fall.x) / ramp;
    }
    let theta = k * bent;
    let s = sin(theta);
    let c = cos(theta);
    var sinc = 1.0 - theta * theta / 6.0;
    var cosc = theta * (0.5 - theta * theta / 24.0);
    if (abs(theta) >= 1e-2) {
        sinc = s / theta;
        cosc = (1.0 - c) / theta;
    }
    let straight = l.y - bent;
    let local = vec3<f32>(l.x * c + bent * cosc + straight * s, bent * sinc - l.x * s + straight * c, l.z);
    let g = 1.0 - k * l.x * ds;
    let n = k * ds * straight;
    let jl = mat3x3<f32>(vec3<f32>(c, -s, 0.0), vec3<f32>(g * s + n * c, g * c - n * s, 0.0), vec3<f32>(0.0, 0.0, 1.0));
    return Deformed(origin + e * local, e * jl * transpose(e));
}

fn affine_layer(x: vec3<f32>, o: u32) -> Deformed {
    let m = layer_mat3(o + AFFINE_LINEAR);
    return Deformed(m * x + layer_vec3(o + AFFINE_TRANSLATION), m);
}

// One Kelvinlet step x + u(x)/k about `center` (kelvinlet.rs `step`), in
// powers of 1/r_ε: one division per falloff term, not a dozen (lavapipe runs
// them all at every evaluation of D; docs/design.md, "Where lavapipe spends
// its time").
fn kelvinlet_step(x: vec3<f32>, center: vec3<f32>, fraction: f32, o: u32, brush: u32, n_terms: u32) -> Deformed {
    let b = layer_float(o + KELVINLET_B);
    let raw = layer_mat3(o + KELVINLET_RAW);
    let r = x - center;
    let r2 = dot(r, r);
    var u = vec3<f32>(0.0);
    var du = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    for (var i = 0u; i < n_terms; i++) {
        let eps = layer_float(o + KELVINLET_TERMS + 2u * i);
        let ws = layer_float(o + KELVINLET_TERMS + 2u * i + 1u) * fraction;
        let e2 = eps * eps;
        // 1/r_ε and its powers.
        let i1 = 1.0 / sqrt(r2 + e2);
        let i2 = i1 * i1;
        let i3 = i2 * i1;
        let i5 = i3 * i2;
        let alpha = i3 + 1.5 * e2 * i5;
        let beta = 3.0 * i5 + 7.5 * e2 * i5 * i2;
        switch brush {
            case BRUSH_GRAB: {
                let f = raw[0] * ws;
                let aa = (1.0 - b) * i1 + 0.5 * e2 * i3;
                let da = -(1.0 - b) * i2 - 1.5 * e2 * i2 * i2;
                let bb = b * i3;
                let rf = dot(r, f);
                u += f * aa + r * (bb * rf);
                du += outer3(f, r) * (da * i1) + (diag3(rf) + outer3(r, f)) * bb + outer3(r, r) * (rf * (-3.0 * b * i5));
            }
            case BRUSH_TWIST: {
                let q = raw[0] * ws;
                let qr = cross(q, r);
                u += qr * (-alpha);
                du += (skew3(q) * alpha - outer3(qr, r) * beta) * -1.0;
            }
            case BRUSH_SCALE: {
                let c = (2.0 * b - 1.0) * raw[0].x * ws;
                u += r * (c * alpha);
                du += (diag3(alpha) - outer3(r, r) * beta) * c;
            }
            default: {
                let f = raw * ws;
                let fr = f * r;
                let rfr = dot(r, fr);
                let i6 = i5 * i1;
                let p = (2.0 * b - 1.0) * i3 - 1.5 * e2 * i5;
                let dp = -3.0 * (2.0 * b - 1.0) * i2 * i2 + 7.5 * e2 * i6;
                let qq = -3.0 * b * i5;
                let dq = 15.0 * b * i6;
                u += fr * p + r * (qq * rfr);
                du += f * p + outer3(fr, r) * (dp * i1) + (diag3(rfr) + outer3(r, fr * 2.0)) * qq + outer3(r, r) * (rfr * dq * i1);
            }
        }
    }
    return Deformed(x + u, IDENTITY3 + du);
}

fn kelvinlet_layer(x: vec3<f32>, o: u32) -> Deformed {
    let steps = max(u32(layer_float(o + KELVINLET_STEPS)), 1u);
    return kelvinlet_layer_of(x, o, u32(layer_float(o + KELVINLET_BRUSH)), u32(layer_float(o + KELVINLET_TERM_COUNT)), steps);
}

// kelvinlet_layer with its brush, term count and steps given: a generated
// stack (nlst::gpu::specialised_stack_wgsl) passes them as literals, so the
// shader keeps one brush's code, unrolls the terms and, for one step (the
// usual brush), has no loop over steps and no product of their Jacobians.
fn kelvinlet_layer_of(x: vec3<f32>, o: u32, brush: u32, n_terms: u32, steps: u32) -> Deformed {
    let center = layer_vec3(o + KELVINLET_CENTER);
    let shift = layer_vec3(o + KELVINLET_SHIFT);
    let fraction = 1.0 / f32(steps);
    var d = kelvinlet_step(x, center, fraction, o, brush, n_terms);
    for (var i = 1u; i < steps; i++) {
        let s = kelvinlet_step(d.p, center + shift * (f32(i) * fraction), fraction, o, brush, n_terms);
        d = Deformed(s.p, s.j * d.j);
    }
    return d;
}

struct Closest {
    d2: f32,
    c: vec3<f32>,
}

// The point of joint `jo`'s bone nearest x.
fn bone_closest(x: vec3<f32>, jo: u32) -> Closest {
    let head = layer_vec3(jo + JOINT_HEAD);
    let ba = layer_vec3(jo + JOINT_TAIL) - head;
    let len2 = dot(ba, ba);
    var h = 0.0;
    if (len2 > 0.0) {
        h = clamp(dot(x - head, ba) / len2, 0.0, 1.0);
    }
    let c = head + ba * h;
    return Closest(dot(x - c, x - c), c);
}

// The joints, then the volume if any (SKIN_*, JOINT_*, VOLUME_*). lbs.rs
// `bone_weights`: wⱼ = φⱼ/S, or below S = SKIN_FALLBACK_INFLUENCE the C¹
// blend (φⱼ + β qⱼ)/(S + β) into the fallback weights qⱼ = ψⱼ/Σψ.
fn skin_layer(x: vec3<f32>, o: u32) -> Deformed {
    return skin_layer_of(x, o, layer_float(o + SKIN_MODE) != 0.0);
}

// skin_layer with its weight mode given (a literal in a generated stack: the
// shader then keeps only that mode's code).
fn skin_layer_of(x: vec3<f32>, o: u32, volume: bool) -> Deformed {
    let n = u32(layer_float(o + SKIN_JOINT_COUNT));
    if (n == 0u) {
        return Deformed(x, IDENTITY3);
    }
    if (volume) {
        return skin_volume(x, o, n);
    }
    let support = layer_float(o + SKIN_SUPPORT);
    let r2 = support * support;
    // One pass gives S = Σφ and, at and above the fallback threshold, D and J
    // themselves: with wⱼ = φⱼ/S, D = Σ φⱼ(Mⱼx + tⱼ)/S and
    // J = (Σ φⱼMⱼ + (Mⱼx + tⱼ)∇φⱼᵀ − D ∇Sᵀ)/S. Only below it are the joints
    // visited again (lavapipe runs every branch's code: two more passes over
    // the joints at every evaluation, one with a `pow` per joint, even where
    // no lane falls back; the 16-joint snake's decided pixels about 12%
    // faster without them, docs/design.md "Where lavapipe spends its time").
    var sum = 0.0;
    var sum_grad = vec3<f32>(0.0);
    var nearest_d2 = 3.4e38;
    var p_phi = vec3<f32>(0.0);
    var j_phi = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    for (var i = 0u; i < n; i++) {
        let jo = o + SKIN_JOINTS + JOINT_LEN * i;
        let c = bone_closest(x, jo);
        nearest_d2 = min(nearest_d2, c.d2);
        if (c.d2 < r2) {
            let g = 1.0 - c.d2 / r2;
            let phi = g * g * g;
            let dphi = (x - c.c) * (-6.0 * g * g / r2);
            sum += phi;
            sum_grad += dphi;
            let m = layer_mat3(jo + JOINT_MATRIX);
            let mx = m * x + layer_vec3(jo + JOINT_TRANSLATION);
            p_phi += mx * phi;
            j_phi += m * phi + outer3(mx, dphi);
        }
    }
    if (sum >= SKIN_FALLBACK_INFLUENCE) {
        let p = p_phi / sum;
        return Deformed(p, (j_phi - outer3(p, sum_grad)) * (1.0 / sum));
    }
    let a = 1.0 - sum / SKIN_FALLBACK_INFLUENCE;
    let beta = SKIN_FALLBACK_INFLUENCE * a * a * a;
    let dbeta = -3.0 * a * a;
    var psi_sum = 0.0;
    var mean_log_grad = vec3<f32>(0.0);
    for (var i = 0u; i < n; i++) {
        let c = bone_closest(x, o + SKIN_JOINTS + JOINT_LEN * i);
        let psi = pow((r2 + nearest_d2) / (r2 + c.d2), SKIN_FALLBACK_POWER);
        psi_sum += psi;
        mean_log_grad += (x - c.c) * (-2.0 * SKIN_FALLBACK_POWER / (r2 + c.d2) * psi);
    }
    mean_log_grad /= psi_sum;
    let total = sum + beta;
    let total_grad = sum_grad * (1.0 + dbeta);
    var p = vec3<f32>(0.0);
    var j = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    for (var i = 0u; i < n; i++) {
        let jo = o + SKIN_JOINTS + JOINT_LEN * i;
        let c = bone_closest(x, jo);
        var phi = 0.0;
        var dphi = vec3<f32>(0.0);
        if (c.d2 < r2) {
            let g = 1.0 - c.d2 / r2;
            phi = g * g * g;
            dphi = (x - c.c) * (-6.0 * g * g / r2);
        }
        let q = pow((r2 + nearest_d2) / (r2 + c.d2), SKIN_FALLBACK_POWER) / psi_sum;
        let dq = ((x - c.c) * (-2.0 * SKIN_FALLBACK_POWER / (r2 + c.d2)) - mean_log_grad) * q;
        let w = (phi + beta * q) / total;
        let grad = (dphi + sum_grad * (dbeta * q) + dq * beta - total_grad * w) / total;
        let m = layer_mat3(jo + JOINT_MATRIX);
        let mx = m * x + layer_vec3(jo + JOINT_TRANSLATION);
        p += mx * w;
        j += m * w + outer3(mx, grad);
    }
    return Deformed(p, j);
}

// weight_volume.rs: D = Σ_v Σ_entries w·b_v(x)·M_j x, J = Σ w·(b_v A_j +
// (M_j x) ∇b_vᵀ), b_v the quadratic B-spline of the 3×3×3 vertices nearest x
// (clamped to the box, taps mirrored at its faces). The volume follows the
// joints (VOLUME_*).
fn skin_volume(x: vec3<f32>, o: u32, n: u32) -> Deformed {
    let v = o + SKIN_JOINTS + JOINT_LEN * n;
    let lo = layer_vec3(v + VOLUME_MIN);
    let cell = layer_float(v + VOLUME_CELL);
    let dims = vec3<u32>(layer_vec3(v + VOLUME_DIMS));
    let entries = v + VOLUME_ENTRIES;
    let q = (x - lo) / cell;
    let hi = vec3<f32>(dims - vec3<u32>(1u));
    let qc = clamp(q, vec3<f32>(0.0), hi);
    // Outside the box along an axis the weights do not change along it.
    let inside = select(vec3<f32>(0.0), vec3<f32>(1.0), q == qc);
    let centre = round(qc);
    let u = qc - centre;
    // Weights and derivatives of the vertices at −1, 0, +1 per axis.
    let b0 = 0.5 * (vec3<f32>(0.5) - u) * (vec3<f32>(0.5) - u);
    let b1 = vec3<f32>(0.75) - u * u;
    let b2 = 0.5 * (vec3<f32>(0.5) + u) * (vec3<f32>(0.5) + u);
    let d0 = u - vec3<f32>(0.5);
    let d1 = -2.0 * u;
    let d2 = vec3<f32>(0.5) + u;
    let c = vec3<i32>(centre);
    let top = vec3<i32>(dims) - vec3<i32>(1);
    var p = vec3<f32>(0.0);
    var j = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    for (var t = 0u; t < 27u; t++) {
        let d = vec3<u32>(t % 3u, (t / 3u) % 3u, t / 9u);
        let bx = select(select(b2.x, b1.x, d.x == 1u), b0.x, d.x == 0u);
        let by = select(select(b2.y, b1.y, d.y == 1u), b0.y, d.y == 0u);
        let bz = select(select(b2.z, b1.z, d.z == 1u), b0.z, d.z == 0u);
        let gx = select(select(d2.x, d1.x, d.x == 1u), d0.x, d.x == 0u);
        let gy = select(select(d2.y, d1.y, d.y == 1u), d0.y, d.y == 0u);
        let gz = select(select(d2.z, d1.z, d.z == 1u), d0.z, d.z == 0u);
        let b = bx * by * bz;
        let gb = vec3<f32>(gx * by * bz, bx * gy * bz, bx * by * gz) * inside / cell;
        // Taps past the border mirror about it (weight_volume.rs `mirrored`).
        let tap = c + vec3<i32>(d) - vec3<i32>(1);
        let folded = select(tap, -tap, tap < vec3<i32>(0));
        let at = vec3<u32>(clamp(select(folded, 2 * top - folded, folded > top), vec3<i32>(0), top));
        let vi = at.x + dims.x * (at.y + dims.y * at.z);
        for (var e = 0u; e < SKIN_VOLUME_JOINTS; e++) {
            let slot = entries + 2u * (vi * SKIN_VOLUME_JOINTS + e);
            let w = layer_float(slot + 1u);
            let joint = u32(layer_float(slot));
            if (w == 0.0 || joint >= n) {
                continue;
            }
            let jo = o + SKIN_JOINTS + JOINT_LEN * joint;
            let m = layer_mat3(jo + JOINT_MATRIX);
            let mx = m * x + layer_vec3(jo + JOINT_TRANSLATION);
            p += mx * (w * b);
            j += m * (w * b) + outer3(mx, gb * w);
        }
    }
    return Deformed(p, j);
}

// Basis function i of the Bernstein basis of degree n at s, continued by
// `beyond` along its tangent (ffd.rs `bernstein`, C¹ beyond the box), and its
// derivative: (value, derivative). In closed form, from the two functions of
// degree n − 1 beside it, B'ᵢⁿ = n(Bᵢ₋₁ⁿ⁻¹ − Bᵢⁿ⁻¹) and Bᵢⁿ = s Bᵢ₋₁ⁿ⁻¹ +
// (1 − s) Bᵢⁿ⁻¹, so that no basis is held in an array: lavapipe keeps a
// function's arrays in memory and reads them lane by lane (docs/design.md,
// "Specialised programs").
fn bernstein_at(n: u32, i: u32, s: f32, beyond: f32) -> vec2<f32> {
    let t = 1.0 - s;
    // s^(i-1) t^(n-i) and s^i t^(n-1-i), zero where the index is out of the
    // degree n − 1 basis, with their binomials C(n−1, i−1) and C(n−1, i).
    var left = select(0.0, 1.0, i > 0u);
    var right = select(0.0, 1.0, i < n);
    var c_left = left;
    var c_right = right;
    for (var k = 0u; k + 1u < n; k++) {
        left *= select(t, s, k + 1u < i);
        right *= select(t, s, k < i);
        if (k + 1u < i) {
            c_left *= f32(n - 1u - k) / f32(k + 1u);
        }
        if (k < i) {
            c_right *= f32(n - 1u - k) / f32(k + 1u);
        }
    }
    let lower_left = c_left * left;
    let lower_right = c_right * right;
    let value = s * lower_left + t * lower_right;
    let derivative = f32(n) * (lower_left - lower_right);
    return vec2<f32>(value + derivative * beyond, derivative);
}

// ffd.rs: outside the box each axis's basis continues along its tangent at
// the face (C¹).
fn lattice_layer(x: vec3<f32>, o: u32) -> Deformed {
    let res = vec3<u32>(layer_vec3(o + LATTICE_RESOLUTION));
    return lattice_layer_of(x, o, res.x, res.y, res.z);
}

// lattice_layer with the control points per axis given: where they are
// literals (a specialised stack of a lattice too fine to be written out,
// gpu_specialised_stack.rs) every loop below has constant bounds. Each
// control point's basis functions are computed where it is read, not kept
// in arrays (bernstein_at).
fn lattice_layer_of(x: vec3<f32>, o: u32, rx: u32, ry: u32, rz: u32) -> Deformed {
    let res = vec3<u32>(rx, ry, rz);
    let lo = layer_vec3(o + LATTICE_MIN);
    let size = layer_vec3(o + LATTICE_MAX) - lo;
    let raw = (x - lo) / size;
    let st = clamp(raw, vec3<f32>(0.0), vec3<f32>(1.0));
    let beyond = raw - st;
    var u = vec3<f32>(0.0);
    var du = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    var k = o + LATTICE_DISPLACEMENTS;
    for (var iz = 0u; iz < res.z; iz++) {
        let bz = bernstein_at(res.z - 1u, iz, st.z, beyond.z);
        for (var iy = 0u; iy < res.y; iy++) {
            let by = bernstein_at(res.y - 1u, iy, st.y, beyond.y);
            for (var ix = 0u; ix < res.x; ix++) {
                let bx = bernstein_at(res.x - 1u, ix, st.x, beyond.x);
                let d = layer_vec3(k);
                k += 3u;
                u += d * (bx.x * by.x * bz.x);
                let g = vec3<f32>(bx.y * by.x * bz.x, bx.x * by.y * bz.x, bx.x * by.x * bz.y);
                du += outer3(d, g / size);
            }
        }
    }
    return Deformed(x + u, IDENTITY3 + du);
}
