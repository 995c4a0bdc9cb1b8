//! One robust least-squares solver for every fit of the project (the shape against
//! both images, the base registration): Gauss–Newton on forward-difference
//! Jacobians, iteratively reweighted with the Huber loss so that an edge pushed by
//! clutter counts for less, with a report that says how it stopped.

use nalgebra::allocator::Allocator;
use nalgebra::{DefaultAllocator, Dim, OMatrix, OVector, U1};

/// Threshold of the Huber loss on image residuals (px): good edges sit within ~0.1 px
/// of the model; an edge pushed by clutter or a dim limb is down-weighted. (A
/// redescending Cauchy loss gave better medians but local minima: 30° ϕ outliers.)
pub const HUBER_PX: f64 = 0.3;

/// Huber cost of one residual (px).
pub fn huber_cost(r: f64) -> f64 {
    if r.abs() <= HUBER_PX {
        0.5 * r * r
    } else {
        HUBER_PX * (r.abs() - 0.5 * HUBER_PX)
    }
}

/// IRLS weight of the Huber loss.
pub fn huber_weight(r: f64) -> f64 {
    if r.abs() <= HUBER_PX {
        1.0
    } else {
        HUBER_PX / r.abs()
    }
}

/// When the Jacobian is computed afresh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JacobianRefresh {
    Always,
    /// Fresh for the first `fresh_steps` steps and every `every`-th after: near the
    /// solution the residuals are close to linear and a held Jacobian converges as
    /// well, for a fraction of the cost per step.
    Held {
        fresh_steps: usize,
        every: usize,
    },
}

/// Levenberg-style damping added to the normal matrix's diagonal: `d · relative +
/// absolute` (keeps a parameter the data barely see from running away).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Damping {
    pub relative: f64,
    pub absolute: f64,
}

/// What becomes of a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepControl {
    /// Every Gauss–Newton step is taken: for fits that start close (each frame
    /// from its neighbour or its measured start), one evaluation per step.
    Take,
    /// Levenberg–Marquardt: a step that raises the robust cost, or takes the model
    /// where it cannot be evaluated, is undone and retried with the damping ×10; a
    /// step taken lowers it ÷10 (not below `Damping::relative`). For fits that start
    /// far (a rough base frame), where undamped steps overshoot into curls and
    /// behind the cameras.
    Descend,
}

/// How many times a step is retried with more damping before the fit is at a
/// minimum no step improves on.
const DESCEND_RETRIES: usize = 12;

#[derive(Debug, Clone)]
pub struct LsqOptions<'a> {
    pub max_iterations: usize,
    /// Forward-difference step per parameter.
    pub steps: &'a [f64],
    /// The iterations end when every parameter's step is below its entry here.
    pub stop: &'a [f64],
    /// Parameters held at their start value (a zero Jacobian column, a zero step);
    /// empty for none.
    pub held: &'a [bool],
    pub damping: Damping,
    pub refresh: JacobianRefresh,
    pub step_control: StepControl,
    /// Fewer residuals than this is a failure (the problem is not determined).
    pub min_residuals: usize,
}

/// How the iterations ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Termination {
    /// Every step fell below its stop threshold.
    Converged,
    /// The iteration budget ran out first: the answer may still be moving.
    MaxIterations,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LsqError {
    #[error("the model could not be evaluated (it left the images)")]
    ModelFailed,
    #[error("{got} residuals, at least {need} needed")]
    TooFewResiduals { got: usize, need: usize },
    #[error("the residual count changed from {before} to {after} between evaluations")]
    ResidualCountChanged { before: usize, after: usize },
    #[error("the normal equations are singular")]
    Singular,
}

/// The solution and what the covariance needs.
#[derive(Debug, Clone)]
pub struct LsqReport<D: Dim>
where
    DefaultAllocator: Allocator<D> + Allocator<D, D>,
{
    pub x: OVector<f64, D>,
    pub termination: Termination,
    pub iterations: usize,
    /// JᵀWJ of the last step, undamped.
    pub normal: OMatrix<f64, D, D>,
    /// Rows of the last Jacobian computed.
    pub jacobian: Vec<OVector<f64, D>>,
    /// Residuals at `x` and their Huber weights.
    pub residuals: Vec<f64>,
    pub weights: Vec<f64>,
    /// Robust RMS of the residuals the last step started from.
    pub last_step_rms: f64,
}

impl<D: Dim> LsqReport<D>
where
    DefaultAllocator: Allocator<D> + Allocator<D, D>,
{
    /// Σ w r² / (n − p): the residuals' variance, p the parameters.
    pub fn scatter_variance(&self, parameters: usize) -> f64 {
        let n = self.residuals.len() as f64;
        self.residuals
            .iter()
            .zip(&self.weights)
            .map(|(v, w)| v * v * w)
            .sum::<f64>()
            / (n - parameters as f64).max(1.0)
    }
}

/// Residuals and their Jacobian at one point: `fresh(x, r, rows)` fills the
/// residuals `r` and one row of derivatives per residual, false where the model
/// cannot be evaluated.
pub type FreshJacobian<'a, D> =
    dyn FnMut(&OVector<f64, D>, &mut Vec<f64>, &mut Vec<OVector<f64, D>>) -> bool + 'a;

/// Residuals at one point, false where the model cannot be evaluated.
type Residuals<'a, D> = dyn FnMut(&OVector<f64, D>, &mut Vec<f64>) -> bool + 'a;

/// Minimises Σ ρ(rᵢ(x)) from `x0`. `residuals(x, out)` fills `out` and returns false
/// where the model cannot be evaluated. The Jacobian is by forward differences.
pub fn solve<D: Dim>(
    x0: OVector<f64, D>,
    options: &LsqOptions,
    mut residuals: impl FnMut(&OVector<f64, D>, &mut Vec<f64>) -> bool,
) -> Result<LsqReport<D>, LsqError>
where
    DefaultAllocator: Allocator<D> + Allocator<D, D> + Allocator<U1, D>,
{
    solve_core(x0, options, &mut residuals, None)
}

/// [`solve`] with the Jacobian from the model (`fresh`, at the steps the options'
/// refresh schedules), where it gives one more cheaply than forward differences.
pub fn solve_with_jacobian<D: Dim>(
    x0: OVector<f64, D>,
    options: &LsqOptions,
    mut residuals: impl FnMut(&OVector<f64, D>, &mut Vec<f64>) -> bool,
    mut fresh: impl FnMut(&OVector<f64, D>, &mut Vec<f64>, &mut Vec<OVector<f64, D>>) -> bool,
) -> Result<LsqReport<D>, LsqError>
where
    DefaultAllocator: Allocator<D> + Allocator<D, D> + Allocator<U1, D>,
{
    solve_core(x0, options, &mut residuals, Some(&mut fresh))
}

fn solve_core<D: Dim>(
    x0: OVector<f64, D>,
    options: &LsqOptions,
    residuals: &mut Residuals<'_, D>,
    mut model_jacobian: Option<&mut FreshJacobian<'_, D>>,
) -> Result<LsqReport<D>, LsqError>
where
    DefaultAllocator: Allocator<D> + Allocator<D, D> + Allocator<U1, D>,
{
    let (dim, _) = x0.shape_generic();
    let p = x0.len();
    let held = |k: usize| options.held.get(k).copied().unwrap_or(false);
    let mut x = x0;
    let mut r = Vec::new();
    let mut rp = Vec::new();
    let mut normal = OMatrix::<f64, D, D>::zeros_generic(dim, dim);
    let mut jac: Vec<OVector<f64, D>> = Vec::new();
    let mut rms = f64::MAX;
    let mut termination = Termination::MaxIterations;
    let mut iterations = 0;
    let mut lambda = options.damping.relative;
    for it in 0..options.max_iterations {
        iterations = it + 1;
        let fresh = match options.refresh {
            JacobianRefresh::Always => true,
            JacobianRefresh::Held { fresh_steps, every } => it < fresh_steps || it % every == 0,
        } || jac.is_empty();
        let from_model = match model_jacobian.as_mut() {
            Some(f) if fresh => {
                if !f(&x, &mut r, &mut jac) {
                    return Err(LsqError::ModelFailed);
                }
                true
            }
            _ => {
                if !residuals(&x, &mut r) {
                    return Err(LsqError::ModelFailed);
                }
                false
            }
        };
        if r.len() < options.min_residuals {
            return Err(LsqError::TooFewResiduals {
                got: r.len(),
                need: options.min_residuals,
            });
        }
        let w: Vec<f64> = r.iter().map(|v| huber_weight(*v)).collect();
        if from_model {
            if jac.len() != r.len() {
                return Err(LsqError::ResidualCountChanged {
                    before: r.len(),
                    after: jac.len(),
                });
            }
            for row in jac.iter_mut() {
                for k in (0..p).filter(|k| held(*k)) {
                    row[k] = 0.0;
                }
            }
        } else if fresh || jac.len() != r.len() {
            jac = vec![OVector::<f64, D>::zeros_generic(dim, U1); r.len()];
            for k in (0..p).filter(|k| !held(*k)) {
                let mut xp = x.clone();
                xp[k] += options.steps[k];
                if !residuals(&xp, &mut rp) {
                    return Err(LsqError::ModelFailed);
                }
                if rp.len() != r.len() {
                    return Err(LsqError::ResidualCountChanged {
                        before: r.len(),
                        after: rp.len(),
                    });
                }
                for i in 0..r.len() {
                    jac[i][k] = (rp[i] - r[i]) / options.steps[k];
                }
            }
        }
        normal = OMatrix::<f64, D, D>::zeros_generic(dim, dim);
        let mut jtr = OVector::<f64, D>::zeros_generic(dim, U1);
        for i in 0..r.len() {
            normal += &jac[i] * jac[i].transpose() * w[i];
            jtr += &jac[i] * (r[i] * w[i]);
        }
        let step = |relative: f64| -> Result<OVector<f64, D>, LsqError> {
            let damping = normal
                .diagonal()
                .map(|d| d * relative + options.damping.absolute);
            let damped = &normal + OMatrix::<f64, D, D>::from_diagonal(&damping);
            let mut delta = damped.try_inverse().ok_or(LsqError::Singular)? * &jtr;
            for k in (0..p).filter(|k| held(*k)) {
                delta[k] = 0.0;
            }
            Ok(delta)
        };
        rms = (r.iter().zip(&w).map(|(v, w)| v * v * w).sum::<f64>() / r.len() as f64).sqrt();
        let delta = match options.step_control {
            StepControl::Take => step(options.damping.relative)?,
            StepControl::Descend => {
                let cost: f64 = r.iter().map(|v| huber_cost(*v)).sum();
                let mut taken = None;
                for _ in 0..DESCEND_RETRIES {
                    let delta = step(lambda)?;
                    let lower = residuals(&(&x - &delta), &mut rp)
                        && rp.len() == r.len()
                        && rp.iter().map(|v| huber_cost(*v)).sum::<f64>() <= cost;
                    if lower {
                        lambda = (lambda / 10.0).max(options.damping.relative);
                        taken = Some(delta);
                        break;
                    }
                    lambda *= 10.0;
                }
                match taken {
                    Some(delta) => delta,
                    // No step lowers the cost: x is the minimum.
                    None => {
                        termination = Termination::Converged;
                        break;
                    }
                }
            }
        };
        x -= &delta;
        if (0..p).all(|k| delta[k].abs() < options.stop[k]) {
            termination = Termination::Converged;
            break;
        }
    }
    if !residuals(&x, &mut r) {
        return Err(LsqError::ModelFailed);
    }
    let weights = r.iter().map(|v| huber_weight(*v)).collect();
    Ok(LsqReport {
        x,
        termination,
        iterations,
        normal,
        jacobian: jac,
        residuals: r,
        weights,
        last_step_rms: rms,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DVector, Vector2, Vector3};

    const OPTIONS: LsqOptions = LsqOptions {
        max_iterations: 50,
        steps: &[1e-6, 1e-6, 1e-6],
        stop: &[1e-10, 1e-10, 1e-10],
        held: &[],
        damping: Damping {
            relative: 1e-6,
            absolute: 1e-12,
        },
        refresh: JacobianRefresh::Always,
        step_control: StepControl::Take,
        min_residuals: 3,
    };

    /// Samples of y = a·exp(b·t) + c, the last one pushed far off by an outlier.
    fn samples(outlier: f64) -> Vec<(f64, f64)> {
        (0..40)
            .map(|i| {
                let t = i as f64 * 0.05;
                let y = 2.0 * (-1.3 * t).exp() + 0.5;
                (t, if i == 39 { y + outlier } else { y })
            })
            .collect()
    }

    fn model(data: &[(f64, f64)]) -> impl FnMut(&Vector3<f64>, &mut Vec<f64>) -> bool + '_ {
        move |x, out| {
            out.clear();
            out.extend(data.iter().map(|(t, y)| x[0] * (x[1] * t).exp() + x[2] - y));
            true
        }
    }

    #[test]
    fn recovers_a_synthetic_curve_and_says_it_converged() {
        let data = samples(0.0);
        let rep = solve(Vector3::new(1.0, -0.5, 0.0), &OPTIONS, model(&data)).unwrap();
        assert_eq!(rep.termination, Termination::Converged);
        assert!(
            (rep.x - Vector3::new(2.0, -1.3, 0.5)).amax() < 1e-8,
            "{}",
            rep.x
        );
        assert!(rep.last_step_rms < 1e-6);
    }

    #[test]
    fn a_model_jacobian_reaches_the_same_minimum_and_is_called_when_fresh() {
        // The curve's derivatives in closed form, the Jacobian held after two fresh
        // steps (fresh again every third): the same answer as forward differences,
        // and the model's Jacobian asked for exactly at the scheduled steps.
        let data = samples(0.3);
        let opts = LsqOptions {
            refresh: JacobianRefresh::Held {
                fresh_steps: 2,
                every: 3,
            },
            ..OPTIONS
        };
        let start = Vector3::new(1.7, -1.1, 0.4);
        let by_differences = solve(start, &opts, model(&data)).unwrap();
        let mut calls = 0;
        let exact = solve_with_jacobian(start, &opts, model(&data), |x, out, rows| {
            calls += 1;
            out.clear();
            rows.clear();
            for (t, y) in &data {
                let e = (x[1] * t).exp();
                out.push(x[0] * e + x[2] - y);
                rows.push(Vector3::new(e, x[0] * t * e, 1.0));
            }
            true
        })
        .unwrap();
        assert!(
            (exact.x - by_differences.x).amax() < 1e-6,
            "{} against {}",
            exact.x,
            by_differences.x
        );
        let scheduled = (0..exact.iterations)
            .filter(|it| *it < 2 || it % 3 == 0)
            .count();
        assert_eq!(calls, scheduled);
    }

    #[test]
    fn huber_caps_an_outliers_pull_at_its_threshold() {
        // y = 1 + 0.5 t, t = 0…39, the sample at t = 20 pushed up by 5. Least squares
        // would lift the line's centre (t̄ = 19.5) by 5/40 = 0.125; under Huber the
        // outlier pulls with ψ = HUBER_PX only, balanced by the 39 others: 0.3/39.
        let data: Vec<(f64, f64)> = (0..40)
            .map(|i| {
                let t = i as f64;
                (t, 1.0 + 0.5 * t + if i == 20 { 5.0 } else { 0.0 })
            })
            .collect();
        let rep = solve(Vector2::new(0.0, 0.0), &OPTIONS, |x, out: &mut Vec<f64>| {
            out.clear();
            out.extend(data.iter().map(|(t, y)| x[0] + x[1] * t - y));
            true
        })
        .unwrap();
        let lift = rep.x[0] + rep.x[1] * 19.5 - (1.0 + 0.5 * 19.5);
        assert!(
            (lift - HUBER_PX / 39.0).abs() < 1e-3,
            "centre lifted by {lift}"
        );
        assert!(rep.weights[20] < 0.1, "outlier weight {}", rep.weights[20]);
    }

    #[test]
    fn descending_steps_reach_a_minimum_that_undamped_steps_overshoot() {
        // r = atan(x): Gauss–Newton steps x ← x − atan(x)(1 + x²) overshoot from
        // |x| > 1.39 and grow (2 → −3.5 → 13.8 …); a step that raises the cost is
        // retried more damped, so the fit walks down to 0.
        let opts = LsqOptions {
            steps: &[1e-7],
            stop: &[1e-9],
            min_residuals: 1,
            max_iterations: 60,
            ..OPTIONS
        };
        let atan = |x: &nalgebra::Vector1<f64>, out: &mut Vec<f64>| {
            out.clear();
            out.push(x[0].atan());
            true
        };
        let start = nalgebra::Vector1::new(2.0);
        let taken = solve(start, &opts, atan).unwrap();
        assert!(taken.x[0].abs() > 10.0, "undamped: {}", taken.x[0]);
        let descend = LsqOptions {
            step_control: StepControl::Descend,
            ..opts
        };
        let rep = solve(start, &descend, atan).unwrap();
        assert_eq!(rep.termination, Termination::Converged);
        assert!(rep.x[0].abs() < 1e-6, "descended to {}", rep.x[0]);
    }

    #[test]
    fn reports_running_out_of_iterations() {
        let data = samples(0.0);
        let opts = LsqOptions {
            max_iterations: 1,
            ..OPTIONS
        };
        let rep = solve(Vector3::new(1.0, -0.5, 0.0), &opts, model(&data)).unwrap();
        assert_eq!(rep.termination, Termination::MaxIterations);
        assert_eq!(rep.iterations, 1);
    }

    #[test]
    fn a_held_parameter_keeps_its_start_and_a_dynamic_size_works() {
        // y = a + b t, b held at 0.5 while the data have slope 1: a fits the mean offset.
        let data: Vec<(f64, f64)> = (0..10).map(|i| (i as f64, 1.0 + i as f64)).collect();
        let opts = LsqOptions {
            held: &[false, true],
            steps: &[1e-6, 1e-6],
            stop: &[1e-12, 1e-12],
            ..OPTIONS
        };
        let rep = solve(DVector::from_vec(vec![0.0, 0.5]), &opts, |x, out| {
            out.clear();
            out.extend(data.iter().map(|(t, y)| x[0] + x[1] * t - y));
            true
        })
        .unwrap();
        assert_eq!(rep.x[1], 0.5);
        // The residuals a − 1 − 0.5 t (t = 0…9) are symmetric about their mean, so
        // the Huber solution is the least-squares one: a = 1 + 0.5 · 4.5.
        assert!((rep.x[0] - 3.25).abs() < 1e-6, "a = {}", rep.x[0]);
    }

    #[test]
    fn model_failure_and_too_few_residuals_are_errors() {
        let fail = solve(Vector2::new(0.0, 0.0), &OPTIONS, |_, _| false);
        assert_eq!(fail.unwrap_err(), LsqError::ModelFailed);
        let few = solve(Vector2::new(0.0, 0.0), &OPTIONS, |_, out: &mut Vec<f64>| {
            out.clear();
            out.push(1.0);
            true
        });
        assert_eq!(
            few.unwrap_err(),
            LsqError::TooFewResiduals { got: 1, need: 3 }
        );
    }

    #[test]
    fn huber_cost_is_quadratic_then_linear_and_continuous() {
        assert!((huber_cost(0.1) - 0.5 * 0.01).abs() < 1e-15);
        let eps = 1e-9;
        assert!((huber_cost(HUBER_PX + eps) - huber_cost(HUBER_PX - eps)).abs() < 1e-9);
        assert!((huber_cost(3.0) - HUBER_PX * (3.0 - 0.5 * HUBER_PX)).abs() < 1e-15);
        assert_eq!(huber_weight(0.2), 1.0);
        assert!((huber_weight(0.6) - 0.5).abs() < 1e-15);
    }
}
