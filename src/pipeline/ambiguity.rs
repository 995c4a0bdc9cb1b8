//! One view carrying the fit (the other's edges few, or its end lost) leaves depth
//! along that view's rays to the other's remnant: the bend mirrored through that
//! view's image plane can fit nearly as well. It is fitted too; if it does better it
//! is the answer, if about as well the frame is ambiguous.

use super::measure::ViewMeasure;
use super::refine::{Refinement, Width};
use super::Pipeline;
use crate::model::{arc_frame, arc_point, Configuration};
use crate::vision::rig::View;
use nalgebra::Vector3;

/// A view carries the fit alone when the other has under this share of its edges.
const CARRYING_SHARE: f64 = 0.5;
/// The mirrored bend is clearly worse when its robust RMS exceeds the fit's by
/// this factor; within it, the frame is ambiguous.
const MIRROR_CLEAR: f64 = 1.15;
/// ... and only when the two tips lie this far apart (mm): closer, both answers
/// are about the same shape.
const MIRROR_APART_MM: f64 = 3.0;
/// A tip is seen end-on where its tangent and a view's ray are this near parallel
/// (|cos|): within ≈ 30°.
const END_ON_COS: f64 = 0.87;
/// The fit is started again this many of the length's SDs away, along the length's
/// direction of uncertainty.
const SIGHT_SDS: [f64; 4] = [-6.0, -3.0, 3.0, 6.0];
/// As [`MIRROR_CLEAR`], for an answer along the line of sight.
const SIGHT_CLEAR: f64 = 1.15;

/// The fit after the mirror check.
pub(super) struct Checked {
    pub refinement: Option<Refinement>,
    pub ambiguous: bool,
}

impl Pipeline {
    /// Fits the mirrored bend when one view carries the fit; keeps the better of the
    /// two and says whether they are too close to tell apart.
    pub(super) fn check_mirror(
        &self,
        refined: Option<Refinement>,
        measures: &[ViewMeasure],
    ) -> Checked {
        let unchanged = Checked {
            refinement: refined,
            ambiguous: false,
        };
        let Some(fit) = refined else {
            return unchanged;
        };
        let Some(view) = carrying_view(measures) else {
            return unchanged;
        };
        let q = fit.configuration;
        // The refit is the mirror if its tip lies on the other side of that view's
        // image plane (it may instead fall back to `q`, or to another length on the
        // same side: not this ambiguity).
        let depth = |c: &Configuration| self.depth_from_base_mm(c, view);
        let distinct = |m: &Refinement| {
            let (a, b) = (depth(&q), depth(&m.configuration));
            a * b < 0.0 && (a - b).abs() > MIRROR_APART_MM
        };
        let refit = self
            .mirrored(&q, view)
            .and_then(|m| self.refine_with(m, measures, Width::Free));
        match refit.filter(distinct) {
            Some(m) if m.rms_px < fit.rms_px => Checked {
                refinement: Some(m),
                ambiguous: m.rms_px > fit.rms_px / MIRROR_CLEAR,
            },
            Some(m) => Checked {
                refinement: Some(fit),
                ambiguous: m.rms_px < fit.rms_px * MIRROR_CLEAR,
            },
            None => unchanged,
        }
    }

    /// A tip seen end-on slides along the line of sight with hardly a change in
    /// either image: a shorter, less bent arc whose end lies nearer the cameras can
    /// fit nearly as well as the fitted one, and the linearised covariance sees only
    /// the curvature at the fit's own minimum. Where the fitted tip's tangent lies
    /// within [`END_ON_COS`] of a view's ray, the fit is started again
    /// [`SIGHT_SDS`] of the length's SD away along the length's direction of
    /// uncertainty. A distinct answer that fits clearly better is taken; one about
    /// as good ([`SIGHT_CLEAR`]) leaves the better of the two, as uncertain as the
    /// choice between them. Where the fit takes the tube's apparent width free, the
    /// width can hide such a slide (a slightly wider tube at the wrong length), so
    /// the search is made once more with the width held, and a second answer found
    /// there widens the fit's uncertainty as well.
    pub(super) fn check_line_of_sight(
        &self,
        checked: Checked,
        measures: &[ViewMeasure],
    ) -> Checked {
        let Some(fit) = checked.refinement.filter(|_| !checked.ambiguous) else {
            return checked;
        };
        if !self.seen_end_on(&fit.configuration) {
            return checked;
        }
        let mut kept = match self.along_the_line_of_sight(&fit, measures, Width::Free) {
            Some(other) if other.rms_px < fit.rms_px => {
                let mut other = other;
                if other.rms_px > fit.rms_px / SIGHT_CLEAR {
                    widen_by_the_choice(&mut other, &fit.configuration);
                }
                other
            }
            Some(other) => {
                let mut fit = fit;
                widen_by_the_choice(&mut fit, &other.configuration);
                fit
            }
            None => fit,
        };
        if self.fits_free_width() {
            let held = self.refine_with(kept.configuration, measures, Width::Held);
            if let Some(held) = held.filter(|h| self.plausible(&h.configuration)) {
                if let Some(other) = self.along_the_line_of_sight(&held, measures, Width::Held) {
                    // The held family's two answers, whichever fits better: the
                    // free fit may lie at either.
                    let spread = difference(&held.configuration, &other.configuration);
                    kept.systematic += spread * spread.transpose() * 0.25;
                }
            }
        }
        Checked {
            refinement: Some(kept),
            ambiguous: false,
        }
    }

    /// The best distinct answer (tip more than [`MIRROR_APART_MM`] from `fit`'s)
    /// of fits started [`SIGHT_SDS`] of the length's SD away from `fit` along the
    /// length's direction of uncertainty, if it fits within [`SIGHT_CLEAR`] of
    /// `fit` or better.
    fn along_the_line_of_sight(
        &self,
        fit: &Refinement,
        measures: &[ViewMeasure],
        width: Width,
    ) -> Option<Refinement> {
        let q = fit.configuration;
        let tip = arc_point(&q, q.length_mm);
        // Along the length's own direction of uncertainty: Lc moved by SIGHT_SDS of
        // its SD, θ and ϕ by what the covariance says goes with that.
        let cov = fit.covariance();
        let var_l = cov[(2, 2)];
        if !(var_l > 0.0) || !var_l.is_finite() {
            return None;
        }
        let along = cov.column(2) / var_l.sqrt();
        let mut best: Option<Refinement> = None;
        for k in SIGHT_SDS {
            let step = along * k;
            let start = Configuration {
                theta_rad: q.theta_rad + step[0],
                phi_rad: q.phi_rad + step[1],
                length_mm: q.length_mm + step[2],
            };
            if start.theta_rad <= 0.0 || !self.plausible(&start) {
                continue;
            }
            let Some(r) = self.refine_with(start, measures, width).filter(|r| {
                self.plausible(&r.configuration)
                    && (arc_point(&r.configuration, r.configuration.length_mm) - tip).norm()
                        > MIRROR_APART_MM
            }) else {
                continue;
            };
            if best.as_ref().is_none_or(|b| r.rms_px < b.rms_px) {
                best = Some(r);
            }
        }
        best.filter(|m| m.rms_px < fit.rms_px * SIGHT_CLEAR)
    }

    /// Whether the tip of `q` is seen end-on in either view: its tangent within
    /// [`END_ON_COS`] of the view's ray.
    pub(super) fn seen_end_on(&self, q: &Configuration) -> bool {
        let tip = arc_frame(q, q.length_mm);
        View::BOTH.into_iter().any(|view| {
            self.rig.cam_from_base(view).is_ok_and(|pose| {
                let centre = pose.inverse().translation.vector;
                let ray = (tip.point_mm - centre).normalize();
                tip.tangent.dot(&ray).abs() >= END_ON_COS
            })
        })
    }

    /// How far the tip of `q` lies off the base axis along `view`'s optical axis
    /// (mm; + away from the camera; the axis's own component left out, so that a
    /// bend and its mirror get opposite signs).
    fn depth_from_base_mm(&self, q: &Configuration, view: View) -> f64 {
        self.rig.cam_from_base(view).map_or(0.0, |pose| {
            let axis = pose.rotation.matrix().transpose() * Vector3::z();
            let tip = arc_point(q, q.length_mm);
            tip.x * axis.x + tip.y * axis.y
        })
    }

    /// `q` with its bend mirrored through the image plane of `view` (the plane
    /// through the base axis across that camera's view direction): the tip as far
    /// behind that plane as it was in front.
    fn mirrored(&self, q: &Configuration, view: View) -> Option<Configuration> {
        let pose = self.rig.cam_from_base(view).ok()?;
        // The camera's optical axis in the base frame, in the base's xy-plane.
        let axis = pose.rotation.matrix().transpose() * Vector3::z();
        if axis.x.hypot(axis.y) < 0.1 {
            return None;
        }
        let phi_view = axis.y.atan2(axis.x);
        let phi =
            (2.0 * phi_view + std::f64::consts::PI - q.phi_rad).rem_euclid(std::f64::consts::TAU);
        let m = Configuration { phi_rad: phi, ..*q };
        // A bend across the view (or hardly a bend) mirrors onto itself: no second
        // answer to fear.
        let apart = (arc_point(&m, m.length_mm) - arc_point(q, q.length_mm)).norm();
        (apart > MIRROR_APART_MM).then_some(m)
    }
}

/// (θ, ϕ, Lc) of `b` less `a`, ϕ the short way round.
fn difference(a: &Configuration, b: &Configuration) -> Vector3<f64> {
    Vector3::new(
        b.theta_rad - a.theta_rad,
        (b.phi_rad - a.phi_rad + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI,
        b.length_mm - a.length_mm,
    )
}

/// Widens `kept` by the choice between it and an answer about as good at `other`
/// (an even two-point mixture: a quarter of their difference squared).
fn widen_by_the_choice(kept: &mut Refinement, other: &Configuration) {
    let d = difference(&kept.configuration, other);
    kept.systematic += d * d.transpose() * 0.25;
}

/// The view that carries the fit alone, if one does: the other has under
/// [`CARRYING_SHARE`] of its edges, or the other's end is lost.
fn carrying_view(measures: &[ViewMeasure]) -> Option<View> {
    let n = [measures[0].edges.len(), measures[1].edges.len()];
    let (big, small) = if n[0] >= n[1] { (0, 1) } else { (1, 0) };
    let few = (n[small] as f64) < CARRYING_SHARE * n[big] as f64;
    let lost_end = measures[big].tip.is_some() && measures[small].tip.is_none();
    (few || lost_end).then_some(View::BOTH[big])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::measure::WeightedEdge;
    use nalgebra::Vector2;

    fn view_with(edges: usize, tip: bool) -> ViewMeasure {
        ViewMeasure {
            edges: vec![
                WeightedEdge {
                    px: Vector2::zeros(),
                    side: 1.0,
                    sqrt_weight: 1.0
                };
                edges
            ],
            tip: tip.then(Vector2::zeros),
            tip_near: false,
            tip_sw: 1.0,
            tip_faint: false,
            g90: 1.0,
            rim: Vec::new(),
        }
    }

    #[test]
    fn a_view_carries_the_fit_with_most_edges_or_the_only_end() {
        assert_eq!(
            carrying_view(&[view_with(100, true), view_with(100, true)]),
            None
        );
        assert_eq!(
            carrying_view(&[view_with(100, true), view_with(40, true)]),
            Some(View::Left)
        );
        assert_eq!(
            carrying_view(&[view_with(90, false), view_with(100, true)]),
            Some(View::Right)
        );
    }
}
