//! Refinement of (θ cos ϕ, θ sin ϕ, Lc) against both images with the shared robust
//! solver, and the covariance of the result.

use super::covariance::{polar_jacobian, systematic, tip_noise, EdgeBias};
use super::image_model::{from_params, to_params};
use super::measure::ViewMeasure;
use super::shift::{remove_side_shifts, SideGroups, PRIOR_RESIDUALS};
use super::width::{remove_width_offset, WidthGroup};
use super::Pipeline;
use crate::fit::lsq::{
    self, huber_weight, Damping, JacobianRefresh, LsqOptions, StepControl, Termination,
};
use crate::model::Configuration;
use crate::vision::rig::{BaseCovariance, View};
use nalgebra::{Matrix3, SMatrix, Vector3};

const GN_ITERATIONS: usize = 12;
/// Gauss–Newton steps with a freshly computed Jacobian before it is held (fresh
/// again every third).
const FRESH_JACOBIAN_STEPS: usize = 2;
/// Steps below these (rad of curvature vector, mm) end the iterations: 0.006° and
/// 1 µm, twenty times below the smallest SDs the images give (0.1°, 0.02 mm).
const STOP: [f64; 3] = [1e-4, 1e-4, 1e-3];
/// Forward-difference steps (rad, rad, mm).
const STEPS: [f64; 3] = [1e-6, 1e-6, 1e-4];
/// Forward-difference steps of the base frame's motion (rad of turn, mm of shift),
/// as the registration steps it.
const BASE_STEPS: [f64; 6] = [1e-5, 1e-5, 1e-5, 1e-3, 1e-3, 1e-3];
/// Fewer residuals than this leave the three parameters undetermined.
const MIN_RESIDUALS: usize = 6;

const OPTIONS: LsqOptions = LsqOptions {
    max_iterations: GN_ITERATIONS,
    steps: &STEPS,
    stop: &STOP,
    held: &[],
    damping: Damping {
        relative: 1e-6,
        absolute: 1e-12,
    },
    refresh: JacobianRefresh::Held {
        fresh_steps: FRESH_JACOBIAN_STEPS,
        every: 3,
    },
    step_control: StepControl::Take,
    min_residuals: MIN_RESIDUALS,
};

/// Whether a fit takes the edges' common outward offset out ([`remove_width_offset`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Width {
    /// From `q0` with the outline as traced, then from there with the width free.
    Free,
    /// The width free at once: `q0` is already a fit with it held.
    FreeFromFit,
    Held,
}

/// A refined fit.
#[derive(Debug, Clone, Copy)]
pub struct Refinement {
    pub configuration: Configuration,
    /// Robust RMS image residual (px).
    pub rms_px: f64,
    /// Covariance of (θ, ϕ, Lc) from the residuals' scatter.
    pub scatter: Matrix3<f64>,
    /// Residuals the fit used.
    pub residuals: usize,
    /// Covariance of (θ, ϕ, Lc) an edge or tip bias would add (see
    /// [`super::covariance::systematic`]).
    pub systematic: Matrix3<f64>,
    /// Per view, how far (px) the measured edges lie inside the fitted silhouette
    /// on average (negative: outside), weighted as the fit weighs them. The fit
    /// cannot take it up (the radius is fixed), so it shows a pull on the edges, or
    /// a radius that is not the tube's.
    pub edges_inward_px: [Option<f64>; 2],
    /// How the fit read the outline: which residuals a later step must
    /// evaluate to stand where the fit stood.
    pub outline: Outline,
}

/// What a fit took out of the edges it was given.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outline {
    /// Nothing: the edges as traced.
    AsTraced,
    /// The edges' common outward offset ([`remove_width_offset`]).
    WidthFree,
    /// Each side's common shift ([`remove_side_shifts`]).
    SidesShifted,
}

impl Refinement {
    /// The reported covariance of (θ, ϕ, Lc): scatter plus systematic.
    pub fn covariance(&self) -> Matrix3<f64> {
        self.scatter + self.systematic
    }

    /// Allows for an end that may lie `variance_mm2` (mm², as a variance) elsewhere
    /// along the tube. The edges hold the fitted circle and the end slides along it:
    /// Lc changes by ΔL and θ with it by κ ΔL (κ = θ / Lc), so the widening is along
    /// (κ, 0, 1) — with Lc alone, a 7 mm slide at θ 82° kept a 0.2° θ SD.
    pub fn widen_along_the_arc(&mut self, variance_mm2: f64) {
        let q = &self.configuration;
        let u = Vector3::new(q.theta_rad / q.length_mm.max(1e-9), 0.0, 1.0);
        self.systematic += u * u.transpose() * variance_mm2;
    }
}

impl Pipeline {
    /// Robust Gauss–Newton from `q0` with the tube's apparent width held at its
    /// radius's; `None` when the model leaves the images, the residuals are too
    /// few, or the normal equations are singular. With
    /// [`super::PipelineOptions::side_shifts`] the fit runs twice: from `q0` with
    /// the outline as traced, then from there with each side's common shift taken
    /// out ([`remove_side_shifts`]), which started from afar could explain a wrong
    /// shape's misfit away.
    pub(super) fn refine(&self, q0: Configuration, measures: &[ViewMeasure]) -> Option<Refinement> {
        self.refine_with(q0, measures, Width::Held)
    }

    /// [`Pipeline::refine`], with [`Width::Free`] or [`Width::FreeFromFit`] the
    /// edges' common outward offset taken out ([`remove_width_offset`]) where the
    /// cameras look from nearly one direction (cameras far apart see the tube lit
    /// differently, and each view's width is then depth the other does not measure
    /// as well; side shifts, where fitted, take precedence). Held, the width is the
    /// tube's depth; free, the shape's depth comes from the disparity alone, and a
    /// fit started from afar, or one that still chooses its ends, can slide an end
    /// seen end-on along the line of sight — so the pipeline frees it once its
    /// ends are placed.
    pub(super) fn refine_with(
        &self,
        q0: Configuration,
        measures: &[ViewMeasure],
        width: Width,
    ) -> Option<Refinement> {
        let traced = |x0: Vector3<f64>| {
            lsq::solve_with_jacobian(
                x0,
                &OPTIONS,
                |x, out| self.residuals(x, measures, out),
                |x, out, jac| self.residuals_jacobian(x, measures, &STEPS, out, jac),
            )
            .ok()
        };
        let shifted = self.fits_side_shifts();
        let width_free = width != Width::Held && self.fits_free_width();
        let report = if shifted {
            let traced = traced(to_params(&q0))?;
            let noise_var = traced.scatter_variance(3);
            let groups = SideGroups::of(measures);
            lsq::solve(traced.x, &OPTIONS, |x, out| {
                let ok = self.residuals(x, measures, out);
                if ok {
                    remove_side_shifts(&groups, out, noise_var);
                }
                ok
            })
            .ok()?
        } else if width_free {
            let start = match width {
                Width::FreeFromFit => to_params(&q0),
                _ => traced(to_params(&q0))?.x,
            };
            let group = WidthGroup::of(measures);
            lsq::solve_with_jacobian(
                start,
                &OPTIONS,
                |x, out| {
                    let ok = self.residuals(x, measures, out);
                    if ok {
                        remove_width_offset(&group, out, None);
                    }
                    ok
                },
                |x, out, jac| {
                    let ok = self.residuals_jacobian(x, measures, &STEPS, out, jac);
                    if ok {
                        remove_width_offset(&group, out, Some(jac));
                    }
                    ok
                },
            )
            .ok()?
        } else {
            traced(to_params(&q0))?
        };
        if report.termination == Termination::MaxIterations {
            tracing::trace!(iterations = report.iterations, "refinement still moving");
        }
        let n = report.residuals.len();
        let s2 = report.scatter_variance(3);
        let rms = report
            .last_step_rms
            .min((s2 * (n as f64 - 3.0).max(1.0) / n as f64).sqrt());
        let inv = report.normal.try_inverse()?;
        if report.jacobian.len() != n || report.weights.len() != n {
            return None;
        }
        let cov_x = inv * s2 + tip_noise(&inv, &report.jacobian, &report.weights, measures, s2);
        let x = report.x;
        let q = from_params(&x);
        let capped = self.model.robot().tip_cap_mm.is_some();
        let faces = View::BOTH.map(|v| {
            let near = measures.get(v.index()).is_some_and(|m| m.tip_near);
            self.tip_geometry_in_rig(&q, v)
                .map_or(0.0, |g| g.face_depth_px(near, capped))
        });
        let sys = systematic(
            &inv,
            &report.jacobian,
            &report.weights,
            measures,
            &faces,
            if shifted {
                EdgeBias::Changing
            } else {
                EdgeBias::Common
            },
        );
        // The edges' misfit is the outline's as traced, shifts, width and all: the
        // solver's own residuals are that only where nothing was taken out of them.
        let recomputed;
        let unshifted: &[f64] = if shifted || width_free {
            let mut r = Vec::with_capacity(n);
            let priors = if shifted { PRIOR_RESIDUALS } else { 0 };
            if !self.residuals(&report.x, measures, &mut r) || r.len() + priors != n {
                return None;
            }
            recomputed = r;
            &recomputed
        } else {
            &report.residuals
        };
        let edges_inward_px = edges_inward_px(measures, unshifted, &report.weights);
        let t = polar_jacobian(&x, &q);
        Some(Refinement {
            configuration: q,
            rms_px: rms,
            scatter: t * cov_x * t.transpose(),
            residuals: unshifted.len(),
            systematic: t * sys * t.transpose(),
            edges_inward_px,
            outline: if shifted {
                Outline::SidesShifted
            } else if width_free {
                Outline::WidthFree
            } else {
                Outline::AsTraced
            },
        })
    }

    /// Adds to the fit's covariance what the base frame's own uncertainty makes of
    /// it: the images hold the tube where it is seen, so a base off by a small motion
    /// δ moves the fitted (θ, ϕ, Lc) by `G δ`, `G = −(JᵀWJ)⁻¹ JᵀW ∂r/∂δ` at the fit,
    /// and the shape's covariance gains `G C Gᵀ`. A registered base's error is
    /// shared by every frame; leaving it out makes a look whose base landed off
    /// confidently wrong throughout. Left as it is where the residuals cannot be
    /// evaluated again as the fit read them (side shifts taken out).
    pub(super) fn add_base_uncertainty(
        &self,
        refinement: &mut Refinement,
        measures: &[ViewMeasure],
        base_covariance: &BaseCovariance,
    ) {
        let Some(g) = self.base_sensitivity(refinement, measures) else {
            return;
        };
        let x = to_params(&refinement.configuration);
        let t = polar_jacobian(&x, &refinement.configuration);
        let tg = t * g;
        refinement.systematic += tg * base_covariance.0 * tg.transpose();
    }

    /// `G` of [`Self::add_base_uncertainty`] in the fit's parameters (kx, ky, Lc).
    fn base_sensitivity(
        &self,
        refinement: &Refinement,
        measures: &[ViewMeasure],
    ) -> Option<SMatrix<f64, 3, 6>> {
        let width = match refinement.outline {
            Outline::AsTraced => Width::Held,
            Outline::WidthFree => Width::FreeFromFit,
            Outline::SidesShifted => return None,
        };
        let base = self.rig.left_from_base?;
        let q = refinement.configuration;
        let x = to_params(&q);
        let (mut r0, mut jac) = (Vec::new(), Vec::new());
        if !self.residuals_jacobian(&x, measures, &STEPS, &mut r0, &mut jac) {
            return None;
        }
        if refinement.outline == Outline::WidthFree {
            remove_width_offset(&WidthGroup::of(measures), &mut r0, Some(&mut jac));
        }
        let weights: Vec<f64> = r0.iter().map(|r| huber_weight(*r)).collect();
        let mut normal = Matrix3::zeros();
        for (j, w) in jac.iter().zip(&weights) {
            normal += j * j.transpose() * *w;
        }
        let inverse = normal.try_inverse()?;
        let mut moved_residuals = Vec::with_capacity(r0.len());
        let mut cross = SMatrix::<f64, 3, 6>::zeros();
        for (k, step) in BASE_STEPS.iter().enumerate() {
            let mut delta = [0.0; 6];
            delta[k] = *step;
            let moved = BaseCovariance::moved(&base, &delta);
            if !self.residuals_for_base(&moved, &q, measures, width, &mut moved_residuals)
                || moved_residuals.len() != r0.len()
            {
                return None;
            }
            let mut column = Vector3::zeros();
            for ((j, w), (a, b)) in jac
                .iter()
                .zip(&weights)
                .zip(moved_residuals.iter().zip(&r0))
            {
                column += j * (*w * (a - b) / step);
            }
            cross.set_column(k, &column);
        }
        Some(-(inverse * cross))
    }
}

/// Each view's weighted mean of its edges' misses towards the axis (px): see
/// [`Refinement::edges_inward_px`]. `residuals` and `robust` are the fit's, in the
/// image model's order (each view's edges, then its tip).
fn edges_inward_px(
    measures: &[ViewMeasure],
    residuals: &[f64],
    robust: &[f64],
) -> [Option<f64>; 2] {
    let mut out = [None; 2];
    let mut at = 0;
    for (m, slot) in measures.iter().zip(out.iter_mut()) {
        let (mut sum, mut weight) = (0.0, 0.0);
        for (k, e) in m.edges.iter().enumerate() {
            let (Some(r), Some(h)) = (residuals.get(at + k), robust.get(at + k)) else {
                break;
            };
            if e.sqrt_weight <= 0.0 {
                continue;
            }
            let towards_axis = if e.side < 0.0 { 1.0 } else { -1.0 };
            let w = h * e.sqrt_weight * e.sqrt_weight;
            sum += w * towards_axis * r / e.sqrt_weight;
            weight += w;
        }
        at += m.edges.len() + usize::from(m.tip.is_some());
        *slot = (weight > 0.0).then(|| sum / weight);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::arc_point;
    use crate::pipeline::WeightedEdge;
    use nalgebra::Vector2;

    #[test]
    fn edges_inside_the_silhouette_on_both_sides_read_as_inwards() {
        // Left view: side −1 edges miss by +0.2 px (towards the axis for that side),
        // side +1 edges by −0.2 px (also towards it), weights 1 and 0.25 (√: 1, 0.5);
        // a tip follows and is not an edge. Right view: one edge 0.3 px outside.
        let edge = |side: f64, sqrt_weight: f64| WeightedEdge {
            px: Vector2::zeros(),
            side,
            sqrt_weight,
        };
        let left = ViewMeasure {
            edges: vec![edge(-1.0, 1.0), edge(1.0, 0.5)],
            tip: Some(Vector2::zeros()),
            tip_near: false,
            tip_sw: 1.0,
            tip_faint: false,
            g90: 1.0,
            rim: Vec::new(),
        };
        let right = ViewMeasure {
            edges: vec![edge(-1.0, 1.0)],
            tip: None,
            tip_near: false,
            tip_sw: 1.0,
            tip_faint: false,
            g90: 1.0,
            rim: Vec::new(),
        };
        // Weighted residuals: the miss times √weight; the tip's is 5 (ignored).
        let residuals = [0.2, -0.2 * 0.5, 5.0, -0.3];
        let robust = [1.0, 1.0, 1.0, 1.0];
        let m = edges_inward_px(&[left, right], &residuals, &robust);
        assert!((m[0].unwrap() - 0.2).abs() < 1e-12, "{m:?}");
        assert!((m[1].unwrap() + 0.3).abs() < 1e-12, "{m:?}");
        // A robust weight of 0 leaves an edge out: the right view then has none.
        let m = edges_inward_px(
            &[ViewMeasure {
                edges: vec![edge(-1.0, 1.0)],
                tip: None,
                tip_near: false,
                tip_sw: 1.0,
                tip_faint: false,
                g90: 1.0,
                rim: Vec::new(),
            }],
            &[0.4],
            &[0.0],
        );
        assert_eq!(m, [None, None]);
    }

    #[test]
    fn an_end_widened_along_the_arc_keeps_the_fitted_circle() {
        // The widening's direction, stepped along, must leave the tube where the
        // edges put it: every point of the old arc is still on the new one.
        let q = Configuration::from_degrees(82.0, 40.0, 152.0);
        let mut r = Refinement {
            configuration: q,
            rms_px: 0.1,
            scatter: Matrix3::zeros(),
            residuals: 100,
            systematic: Matrix3::zeros(),
            edges_inward_px: [None; 2],
            outline: Outline::AsTraced,
        };
        let dl_mm = 3.0;
        r.widen_along_the_arc(dl_mm * dl_mm);
        let c = r.covariance();
        // Rank one: its column for Lc, scaled to a 3 mm step, is the slide.
        let step = c.column(2) / dl_mm;
        assert!((step[2] - dl_mm).abs() < 1e-12, "{step}");
        assert!(step[1].abs() < 1e-12);
        let moved = Configuration {
            theta_rad: q.theta_rad + step[0],
            phi_rad: q.phi_rad + step[1],
            length_mm: q.length_mm + step[2],
        };
        for s in [10.0, 80.0, 152.0] {
            let miss = (arc_point(&moved, s) - arc_point(&q, s)).norm();
            assert!(miss < 1e-9, "s {s}: {miss} mm");
        }
        // And the end is the slide's length further along.
        let end = (arc_point(&moved, moved.length_mm) - arc_point(&q, q.length_mm)).norm();
        assert!((end - dl_mm).abs() < 0.01, "{end}");
    }
}
