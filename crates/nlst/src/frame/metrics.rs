//! Error between two frames of the same view (docs/method.md, section 7).

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// Depth (ray parameter `t`; NaN where nothing was hit) and unit normals.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Per pixel `t`, NaN for no hit.
    pub depth: Vec<f64>,
    /// Per pixel unit normal (anything where nothing was hit).
    pub normal: Vec<DVec3>,
}

/// How far one frame is from another.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ErrorMetrics {
    /// Pixels hit in one frame and not the other, % of all pixels.
    pub hit_miss_pct: f64,
    /// Mean `|Δt|` over pixels both hit, relative to the object size.
    pub depth_err_mean: f64,
    /// 99th percentile of the same.
    pub depth_err_p99: f64,
    /// Largest of the same.
    pub depth_err_max: f64,
    /// Median angle between normals over pixels both hit, degrees.
    pub normal_err_median_deg: f64,
    /// Pixels both hit.
    pub both_hit: usize,
    /// Pixels hit in one frame only.
    pub hit_miss: usize,
    /// Pixels compared.
    pub pixels: usize,
}

/// The `q`-quantile (nearest rank) of ascending `sorted` values; 0 for none.
pub(crate) fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() { 0.0 } else { sorted[((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1] }
}

/// Compares `other` with `reference`; depth errors are divided by `object_size`.
/// Frames of different sizes compare as entirely different.
pub fn compare(reference: &FrameImage, other: &FrameImage, object_size: f64) -> ErrorMetrics {
    let n = reference.depth.len();
    if reference.width != other.width || reference.height != other.height || other.depth.len() != n {
        return ErrorMetrics { hit_miss_pct: 100.0, hit_miss: n, pixels: n, ..Default::default() };
    }
    let size = if object_size > 0.0 && object_size.is_finite() { object_size } else { 1.0 };
    let mut depth_errors = Vec::new();
    let mut normal_errors = Vec::new();
    let mut hit_miss = 0;
    for i in 0..n {
        let (a, b) = (reference.depth[i], other.depth[i]);
        match (a.is_nan(), b.is_nan()) {
            (true, true) => {}
            (false, false) => {
                depth_errors.push((a - b).abs() / size);
                let c =
                    reference.normal[i].normalize_or_zero().dot(other.normal[i].normalize_or_zero()).clamp(-1.0, 1.0);
                normal_errors.push(c.acos().to_degrees());
            }
            _ => hit_miss += 1,
        }
    }
    let both_hit = depth_errors.len();
    depth_errors.sort_by(f64::total_cmp);
    normal_errors.sort_by(f64::total_cmp);
    let pick = percentile;
    ErrorMetrics {
        hit_miss_pct: 100.0 * hit_miss as f64 / n.max(1) as f64,
        depth_err_mean: if both_hit > 0 { depth_errors.iter().sum::<f64>() / both_hit as f64 } else { 0.0 },
        depth_err_p99: pick(&depth_errors, 0.99),
        depth_err_max: depth_errors.last().copied().unwrap_or(0.0),
        normal_err_median_deg: pick(&normal_errors, 0.5),
        both_hit,
        hit_miss,
        pixels: n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_of_known_differences() {
        let a = FrameImage { width: 4, height: 1, depth: vec![1.0, 2.0, f64::NAN, 3.0], normal: vec![DVec3::Z; 4] };
        let tilted = DVec3::new(1.0f64.to_radians().sin(), 0.0, 1.0f64.to_radians().cos());
        let b = FrameImage {
            width: 4,
            height: 1,
            depth: vec![1.1, 2.0, 5.0, f64::NAN],
            normal: vec![tilted, tilted, DVec3::Z, DVec3::Z],
        };
        let m = compare(&a, &b, 2.0);
        assert_eq!((m.hit_miss, m.both_hit), (2, 2));
        assert!((m.hit_miss_pct - 50.0).abs() < 1e-12);
        assert!((m.depth_err_max - 0.05).abs() < 1e-12 && (m.depth_err_mean - 0.025).abs() < 1e-12);
        assert!((m.normal_err_median_deg - 1.0).abs() < 1e-9);
        let c = FrameImage { width: 2, height: 2, ..a.clone() };
        assert_eq!(compare(&a, &c, 1.0).hit_miss_pct, 100.0);
    }
}
