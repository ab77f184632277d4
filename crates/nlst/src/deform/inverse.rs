//! Newton inversion of a forward map: `x̂` with `D(x̂) = x`, never forming `D⁻¹`.

use glam::{DMat3, DVec3};
use thiserror::Error;

use super::{Deformation, is_folded};
use crate::math::solve;

/// Controls of the Newton solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InverseSettings {
    /// Converged when `|D(x̂) − x| ≤ tolerance`.
    pub tolerance: f64,
    /// Newton iterations allowed.
    pub max_iterations: u32,
    /// `det J` at or below this is a fold-over.
    pub fold_det: f64,
}

impl Default for InverseSettings {
    fn default() -> Self {
        InverseSettings { tolerance: 1e-9, max_iterations: 32, fold_det: super::DEFAULT_FOLD_DET }
    }
}

/// Why an inversion failed.
#[derive(Clone, Copy, Debug, PartialEq, Error)]
pub enum InverseError {
    /// Newton stopped short of the tolerance.
    #[error("Newton did not converge (residual {residual})")]
    NotConverged {
        /// The last residual `|D(x̂) − x|`.
        residual: f64,
        /// The last iterate, the best point found.
        last: DVec3,
    },
    /// The Jacobian folds over (`det J ≤ fold_det`) on the way.
    #[error("the deformation folds over (det J ≤ threshold)")]
    Folded,
    /// An input or intermediate value was not finite.
    #[error("non-finite input or value")]
    NonFinite,
}

/// Solves `D(x̂) = target` by damped Newton from `guess`. Adds the Jacobian
/// evaluations it made to `jac_evals`.
pub fn invert(
    d: &impl Deformation,
    target: DVec3,
    guess: DVec3,
    settings: &InverseSettings,
    jac_evals: &mut u32,
) -> Result<DVec3, InverseError> {
    invert_with_jacobian(d, target, guess, settings, jac_evals).0
}

/// As [`invert`], also giving `J` at the point it returns, or at the `last`
/// iterate of [`InverseError::NotConverged`]: Newton evaluated it there, so a
/// caller that needs it there (NLST's first sphere step) does not evaluate
/// `D` again. `None` where it failed otherwise.
pub fn invert_with_jacobian(
    d: &impl Deformation,
    target: DVec3,
    guess: DVec3,
    settings: &InverseSettings,
    jac_evals: &mut u32,
) -> (Result<DVec3, InverseError>, Option<DMat3>) {
    if !target.is_finite() || !guess.is_finite() {
        return (Err(InverseError::NonFinite), None);
    }
    let mut x = guess;
    let (mut p, mut j) = d.apply_with_jacobian(x);
    *jac_evals += 1;
    let mut residual = (p - target).length();
    for _ in 0..settings.max_iterations {
        if !residual.is_finite() {
            return (Err(InverseError::NonFinite), None);
        }
        if residual <= settings.tolerance {
            return (Ok(x), Some(j));
        }
        if is_folded(&j, settings.fold_det) {
            return (Err(InverseError::Folded), None);
        }
        let Some(dx) = solve(&j, p - target) else { return (Err(InverseError::Folded), None) };
        // Backtrack until the residual falls: plain Newton can diverge far from the root.
        let mut lambda = 1.0;
        loop {
            let xn = x - dx * lambda;
            let (pn, jn) = d.apply_with_jacobian(xn);
            *jac_evals += 1;
            let rn = (pn - target).length();
            if rn < residual || lambda < 1.0 / 64.0 {
                (x, p, j, residual) = (xn, pn, jn, rn);
                break;
            }
            lambda *= 0.5;
        }
    }
    if residual <= settings.tolerance {
        (Ok(x), Some(j))
    } else {
        (Err(InverseError::NotConverged { residual, last: x }), Some(j))
    }
}

/// Solves `D(x̂) = to` by continuation from a known pair `D(from_rest) = from`:
/// Newton along `steps` points of the straight segment `from → to`, each
/// starting from the last solution (a homotopy that follows one branch of `D⁻¹`).
pub fn invert_along(
    d: &impl Deformation,
    from: DVec3,
    from_rest: DVec3,
    to: DVec3,
    steps: u32,
    settings: &InverseSettings,
    jac_evals: &mut u32,
) -> Result<DVec3, InverseError> {
    invert_along_with_jacobian(d, from, from_rest, to, steps, settings, jac_evals).map(|(x, _)| x)
}

/// As [`invert_along`], also giving `J` at the answer (the last Newton
/// solve's, [`invert_with_jacobian`]).
pub fn invert_along_with_jacobian(
    d: &impl Deformation,
    from: DVec3,
    from_rest: DVec3,
    to: DVec3,
    steps: u32,
    settings: &InverseSettings,
    jac_evals: &mut u32,
) -> Result<(DVec3, DMat3), InverseError> {
    let steps = steps.max(1);
    let (mut x, mut j) = (from_rest, DMat3::IDENTITY);
    for i in 1..=steps {
        let target = from.lerp(to, i as f64 / steps as f64);
        let (solved, at) = invert_with_jacobian(d, target, x, settings, jac_evals);
        x = solved?;
        j = at.unwrap_or(j);
    }
    Ok((x, j))
}
