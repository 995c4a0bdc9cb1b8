//! One stereo frame → one estimate. The stages, in order:
//! 1. trace both centrelines from the projected base ([`crate::vision::centreline`]);
//! 2. measure: the weighted tube edges and ends the fit uses ([`measure`]);
//! 3. start: triangulate the centrelines and pick a starting bend ([`start`]);
//! 4. refine θ, ϕ, Lc against both images with the robust solver ([`refine`],
//!    residuals from [`image_model`]);
//! 5. look at the ends again along the fitted axis and refit ([`ends`]);
//! 6. check the mirrored bend when one view carries the fit ([`ambiguity`]);
//! 7. the estimate: tensions and their SDs from the covariance ([`estimate`],
//!    [`covariance`]).

mod acquire;
mod ambiguity;
mod check;
mod covariance;
mod ends;
mod estimate;
mod image_model;
mod measure;
mod refine;
mod rim;
mod shift;
mod start;
mod track;
mod width;

pub use check::{ImageCheck, ViewCheck};
pub(crate) use covariance::{bias_patterns, rim_bias_patterns, EdgeBias};
pub use estimate::{Estimate, RejectedShape, Status, Timings, PHI_UNDEFINED_BELOW_DEG};
pub use measure::ViewMeasure;
#[cfg(test)]
pub(crate) use measure::WeightedEdge;
pub(crate) use refine::Width;
pub use track::{MotionLimits, TimeCheck, TimeVerdict, Tracker};

use crate::model::{arc_point as model_point, Configuration, LoadModel};
use crate::vision::centreline::{Centreline, GreyView, Polarity, Reading, TraceFailure, TubeEnd};
use crate::vision::image::GreyImage;
use crate::vision::rig::{PoseExt, Rig, View};
use estimate::{MeasuredFrame, StageMarks};
use nalgebra::{Vector2, Vector3};
use start::Triangulated;
use std::time::Instant;

/// The trace starts this far below the base, clear of the mount's lower face …
const START_BELOW_BASE_MM: f64 = 4.0;
/// … but no farther than this many tube diameters, nor this share of the length,
/// whichever is more: on a small catheter 4 mm is a sixth of its length.
const START_BELOW_BASE_DIAMETERS: f64 = 1.0;
const START_BELOW_BASE_LENGTH: f64 = 0.05;
/// Station spacing along the tube (px).
const STEP_PX: f64 = 3.0;
/// … and when tracking, starting from the previous frame's shape: half the
/// stations and edges, for a third less time per pair (on the six light sweeps of #7
/// the mean θ errors moved by −0.09…+0.02°, and 38 frames were over 1° or 1 mm
/// off against the full search's 57; see docs/NOTES.md).
const TRACKED_STEP_PX: f64 = 6.0;
const MAX_STATIONS: usize = 400;
/// Fitted lengths outside this fraction of L0 are not taken: compressing the paper's
/// catheter by 20 % takes ~130 N of total tendon pull, stretching it is impossible
/// for tendons that only pull; a fit out there has latched onto something else.
const PLAUSIBLE_LENGTH: (f64, f64) = (0.8, 1.03);
/// A catheter found farther than this (tube widths) from the base's projection
/// cannot be fitted from that base: the frame is `base_off`. A registered base
/// puts it within ≈ 0.02 widths.
const BASE_OFF_WIDTHS: f64 = 0.5;
/// Another length whose ends' support is at least this share of the chosen one's
/// widens the length's uncertainty (on the tuning seeds 500 and 600 it covered two
/// of the six gross errors outside 3 SD, widening 44 of 795 frames).
const ALTERNATIVE_END_SHARE: f64 = 0.5;
/// A tube found only at the noise's threshold is this many widths long at least.
const FOUND_BY_NOISE_MIN_WIDTHS: f64 = 6.0;
/// A fit whose robust RMS exceeds this is rejected rather than reported.
pub const MAX_FIT_RMS_PX: f64 = 2.0;
/// An `ok` frame is traced again across gaps ([`Pipeline::fit_bridged`]) where a
/// view's trace stopped this many tube widths short of the fitted end: a trace
/// reaches the end face, within about half a width of the end's centre.
const TRACE_SHORT_WIDTHS: f64 = 1.0;
/// Each side's shift is fitted only where the cameras see the base from directions
/// at most this far apart: a stereo pair's 5–15°, not a rig that sees the tube from
/// two sides (the other lab's 90°: with the shifts its colour twin read θ 0.78°
/// mean against 0.37°), where each view's limbs face the light differently.
pub const SIDE_SHIFT_MAX_SEPARATION_DEG: f64 = 30.0;

/// The angle (°) at the base between the two cameras' centres; `None` without a
/// base frame.
fn views_separation_deg(rig: &Rig) -> Option<f64> {
    let centre = |v: View| {
        rig.cam_from_base(v)
            .ok()
            .map(|p| p.inverse().translation.vector)
    };
    let (a, b) = (centre(View::Left)?, centre(View::Right)?);
    let cos = a.dot(&b) / (a.norm() * b.norm());
    cos.is_finite()
        .then(|| cos.clamp(-1.0, 1.0).acos().to_degrees())
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PipelineOptions {
    pub polarity: Polarity,
    /// Refit each frame with each side's common shift taken out of its edges
    /// ([`shift`]): mends looks whose light pulls one side of the outline (a glossy
    /// tube lit from behind and aside), costs the depth of bends towards the
    /// cameras elsewhere (docs/NOTES.md, session 15). Off by default; only where
    /// the cameras look from nearly the same direction
    /// ([`SIDE_SHIFT_MAX_SEPARATION_DEG`]).
    pub side_shifts: bool,
    /// Fit each frame's last shape with the edges' common outward offset taken out
    /// ([`width`]), the base registration's last solve alike: the tube's apparent
    /// width then follows the light, not the shape's depth. Mends the light's pull
    /// on both limbs; through a base registered over clutter it can cost
    /// (docs/NOTES.md, session 32). Off by default; only where the cameras look
    /// from nearly the same direction and side shifts are not fitted.
    pub free_width: bool,
}

/// Where a view's trace starts: the projected point just below the base, the
/// projected axis direction there, and the tube's expected width (px).
#[derive(Debug, Clone, Copy)]
struct TraceStart {
    at_px: Vector2<f64>,
    along: Vector2<f64>,
    width_px: f64,
}

/// Both views' centrelines and how far each lies from the base's projection (px).
struct Traced {
    lines: Vec<Centreline>,
    base_offset_px: [f64; 2],
    /// How each view was read where its tube was found (the edge threshold, the
    /// profiles): the rest of the frame reads that view the same way.
    readings: [Reading; 2],
}

/// The pipeline for one rig and robot; everything per-rig is computed once.
pub struct Pipeline {
    rig: Rig,
    model: LoadModel,
    options: PipelineOptions,
    starts: [TraceStart; 2],
    /// Arc length (mm) where the trace starts: the body below is the mount's.
    start_s_mm: f64,
    /// The cameras see the base from directions within
    /// [`SIDE_SHIFT_MAX_SEPARATION_DEG`] of each other: the light then pulls each
    /// side of the outline alike in both views, as [`shift`] assumes.
    views_alike: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("{0}")]
    Rig(String),
}

impl Pipeline {
    pub fn new(
        rig: Rig,
        model: LoadModel,
        options: PipelineOptions,
    ) -> Result<Self, PipelineError> {
        let robot = model.robot();
        let below_mm = START_BELOW_BASE_MM.min(
            (START_BELOW_BASE_DIAMETERS * 2.0 * robot.outer_radius_mm)
                .max(START_BELOW_BASE_LENGTH * robot.length_mm),
        );
        let start = |view: View| -> Result<TraceStart, PipelineError> {
            let pose = rig
                .cam_from_base(view)
                .map_err(|e| PipelineError::Rig(e.to_string()))?;
            let cam = rig.camera(view);
            let a = pose.apply(&Vector3::new(0.0, 0.0, below_mm));
            let b = pose.apply(&Vector3::new(0.0, 0.0, below_mm + 2.0));
            let (Some(pa), Some(pb)) = (cam.project(&a), cam.project(&b)) else {
                return Err(PipelineError::Rig(format!(
                    "the catheter base is behind camera {}",
                    view.index()
                )));
            };
            Ok(TraceStart {
                at_px: pa,
                along: (pb - pa).normalize(),
                width_px: 2.0 * model.robot().outer_radius_mm * cam.fx() / a.z,
            })
        };
        let starts = [start(View::Left)?, start(View::Right)?];
        let views_alike =
            views_separation_deg(&rig).is_some_and(|d| d <= SIDE_SHIFT_MAX_SEPARATION_DEG);
        Ok(Pipeline {
            rig,
            model,
            options,
            starts,
            start_s_mm: below_mm,
            views_alike,
        })
    }

    pub fn rig(&self) -> &Rig {
        &self.rig
    }
    pub fn model(&self) -> &LoadModel {
        &self.model
    }

    /// Runs on two grey images.
    pub fn process(&self, left: GreyImage, right: GreyImage) -> Estimate {
        self.run(left, right, None, None)
    }

    /// [`Self::process`] starting the fit from `prior` (the previous frame's shape)
    /// instead of the triangulated centreline and the grid of starting bends: for
    /// tracking a recording or a live source, and for measuring a frame again that
    /// moved farther than the catheter can.
    pub fn process_from(
        &self,
        left: GreyImage,
        right: GreyImage,
        prior: &Configuration,
    ) -> Estimate {
        self.run(left, right, None, Some(prior))
    }

    /// [`Self::process`], and for an `ok` frame what its final fit used: the tube
    /// edges and the ends chosen among the candidates (not the traced ones, which
    /// clutter touching the tip can carry too far) — for the base registration.
    pub(crate) fn process_measured(
        &self,
        left: GreyImage,
        right: GreyImage,
    ) -> (Estimate, Option<Vec<ViewMeasure>>) {
        let mut kept = Vec::new();
        let e = self.run(left, right, Some(&mut kept), None);
        let m = (e.status == Status::Ok).then_some(kept);
        (e, m)
    }

    /// [`Self::run_once`]; and an `ok` frame measured without a prior whose trace
    /// stopped short of its fitted end in a view ([`Self::trace_stops_short`])
    /// measured again from its own shape, as a tracked frame is (the trace in
    /// longer steps, the fit from that shape): the second stands where both views
    /// see their ends and it misses its edges less.
    fn run(
        &self,
        left: GreyImage,
        right: GreyImage,
        mut kept: Option<&mut Vec<ViewMeasure>>,
        prior: Option<&Configuration>,
    ) -> Estimate {
        let first = self.run_once(left, right, kept.as_deref_mut(), prior);
        let e = first.estimate;
        let Some(q) = first.retrace_from.filter(|_| e.status == Status::Ok) else {
            return e;
        };
        let mut measures = Vec::new();
        let again = self
            .run_once(left, right, Some(&mut measures), Some(&q))
            .estimate;
        let better = again.status == Status::Ok
            && again.tip_seen == [true, true]
            && again.rms_px.zip(e.rms_px).is_some_and(|(a, b)| a < b);
        if !better {
            return e;
        }
        if let Some(k) = kept {
            *k = measures;
        }
        again
    }

    /// The stages in order; `kept` receives what an `ok` frame's final fit used.
    fn run_once(
        &self,
        left: GreyImage,
        right: GreyImage,
        mut kept: Option<&mut Vec<ViewMeasure>>,
        prior: Option<&Configuration>,
    ) -> Pass {
        let t0 = Instant::now();
        if !self.sizes_match(&left, &right) {
            return Pass::of(Estimate::without_shape(Status::SizeMismatch));
        }
        let views = [self.grey_view(left), self.grey_view(right)];
        let step_px = if prior.is_some() {
            TRACKED_STEP_PX
        } else {
            STEP_PX
        };
        match self.trace_pair(&views, step_px) {
            Ok(t) => {
                let mut read = views;
                for (v, r) in read.iter_mut().zip(t.readings) {
                    *v = v.read_as(r);
                }
                let mut e = self.fit_traced(&read, &t.lines, t0, kept.as_deref_mut(), prior);
                if matches!(e.status, Status::FitFailed | Status::Inconsistent) {
                    let again = self.fit_bridged(&read, &t.lines, step_px, t0, kept, prior);
                    if let Some(again) = again {
                        e = again;
                    }
                }
                let retrace_from = e.configuration().filter(|q| {
                    prior.is_none() && e.status == Status::Ok && self.trace_stops_short(&t.lines, q)
                });
                e.base_offset_px = Some(t.base_offset_px);
                let off = t
                    .base_offset_px
                    .iter()
                    .zip(&self.starts)
                    .any(|(o, s)| *o > BASE_OFF_WIDTHS * s.width_px);
                let e = match e.status {
                    Status::Ok if off => e.flagged(Status::BaseOff),
                    // A wrong base explains the disagreement: say that.
                    Status::Inconsistent if off => Estimate {
                        status: Status::BaseOff,
                        ..e
                    },
                    _ => e,
                };
                Pass {
                    estimate: e,
                    retrace_from,
                }
            }
            Err(TraceFailure::NoCatheter) => {
                Pass::of(Estimate::without_shape(Status::NoCatheter).with_total(t0.elapsed()))
            }
            Err(TraceFailure::BaseNotInView) => {
                Pass::of(Estimate::without_shape(Status::BaseNotInView).with_total(t0.elapsed()))
            }
        }
    }

    /// Whether a view's trace stopped more than [`TRACE_SHORT_WIDTHS`] short of the
    /// fitted end (its centreline's last point from the end's projection): the
    /// stretch it missed (the tube crossing clutter of its own grey) has given the
    /// fit no edges, and a bend turned in depth can fit the rest.
    fn trace_stops_short(&self, lines: &[Centreline], q: &Configuration) -> bool {
        let Some(poses) = self.poses() else {
            return false;
        };
        let end = model_point(q, q.length_mm);
        View::BOTH.into_iter().any(|view| {
            let k = view.index();
            let Some(last) = lines[k].points.last() else {
                return false;
            };
            self.rig
                .camera(view)
                .project(&poses[k].apply(&end))
                .is_some_and(|px| (px - last).norm() > TRACE_SHORT_WIDTHS * self.starts[k].width_px)
        })
    }

    /// A frame whose fit failed or that the images contradict, traced again across
    /// the gaps where the tube does not show (clutter crossing it ends a trace
    /// there). The fit from those traces stands if it passes every check and both
    /// views see their ends: a bridge can also reach past the true end onto clutter
    /// in line with it, and then the two views' ends disagree (on seed 10056 six
    /// of nine frames recovered with one end seen were gross errors, none of the
    /// six with both).
    /// `views` are read as the first traces (`first`) found them.
    fn fit_bridged(
        &self,
        views: &[GreyView; 2],
        first: &[Centreline],
        step_px: f64,
        t0: Instant,
        kept: Option<&mut Vec<ViewMeasure>>,
        prior: Option<&Configuration>,
    ) -> Option<Estimate> {
        let mut lines = first.to_vec();
        let mut read = *views;
        let mut changed = false;
        for k in 0..2 {
            let view = views[k].bridging();
            let Ok(a) = self.acquire(&view, &self.starts[k], step_px) else {
                continue;
            };
            if a.line.points.len() > lines[k].points.len() {
                lines[k] = a.line;
                read[k] = view;
                changed = true;
            }
        }
        if !changed {
            return None;
        }
        let e = self.fit_traced(&read, &lines, t0, kept, prior);
        (e.status == Status::Ok && e.tip_seen == [true, true]).then_some(e)
    }

    /// The stages after the trace.
    fn fit_traced(
        &self,
        views: &[GreyView; 2],
        lines: &[Centreline],
        t0: Instant,
        kept: Option<&mut Vec<ViewMeasure>>,
        prior: Option<&Configuration>,
    ) -> Estimate {
        let segment = t0.elapsed();
        let centrelines = [lines[0].points.clone(), lines[1].points.clone()];
        // Where neither view's trace reached its end with both edges, but one limb
        // ran on to an end (a limb lost against a background as bright as itself),
        // that end is the start: the ends along the fitted model and the checks
        // against the images then judge it like any other.
        let promoted: Vec<Centreline>;
        let lines = if lines.iter().all(|l| l.tip.is_none()) {
            if lines.iter().all(|l| l.tip_beyond.is_none()) {
                return Estimate::traced(Status::TipNotVisible, centrelines)
                    .with_total(t0.elapsed());
            }
            promoted = lines
                .iter()
                .map(|l| Centreline {
                    tip: l.tip_beyond,
                    ..l.clone()
                })
                .collect();
            &promoted[..]
        } else {
            lines
        };
        let measures = measure::measure(lines);
        // From a prior the centrelines need not be triangulated: it is the start.
        let tri = match prior {
            Some(_) => Triangulated {
                points: Vec::new(),
                arc: None,
            },
            None => match self.triangulate_centreline(lines) {
                Some(t) => t,
                None => return Estimate::without_shape(Status::FitFailed),
            },
        };
        let stereo = t0.elapsed();
        let q0 = match prior {
            Some(q) => *q,
            None => self.best_start(tri.arc.map(|f| f.configuration), &measures),
        };
        let refined = self.refine(q0, &measures);
        let implausible =
            |r: Option<refine::Refinement>| r.is_none_or(|r| !self.plausible(&r.configuration));
        // A fit from both ends that the body cannot take, or none at all: each
        // end alone is tried if looking along the fit does not mend it.
        let retry = implausible(refined).then(|| measures.clone());
        let mut settled = self.settle_ends(views, lines, refined, measures);
        if let Some(both) = retry.filter(|_| implausible(settled.refinement)) {
            if let Some((one_fit, one)) = self.plausible_with_one_end(q0, both) {
                settled = self.settle_ends(views, lines, Some(one_fit), one);
            }
        }
        let mut measures = settled.measures;
        let mut refinement = settled.refinement;
        // A faint end's reading may lie short of the outline's end: its bias
        // allowance, and so the fit's uncertainty, grow with the face's depth.
        if let Some(r) = refinement {
            if self.mark_faint_ends(views, &r.configuration, &mut measures) {
                refinement = self
                    .refine(r.configuration, &measures)
                    .filter(|a| self.plausible(&a.configuration))
                    .or(Some(r));
            }
        }
        // With the end placed, the rim of a face seen open says where it is across
        // the axis too: the fit again with its edges.
        if let Some(r) = refinement {
            if let Some(with_rims) = self.with_rims(views, &r.configuration, &measures) {
                if let Some(again) = self
                    .refine(r.configuration, &with_rims)
                    .filter(|a| self.plausible(&a.configuration))
                {
                    refinement = Some(again);
                    measures = with_rims;
                }
            }
        }
        // The ends placed and the rims in, the tube's apparent width free
        // ([`width`]): earlier, a width that follows the shape lets the ends' looks
        // slide an end seen end-on along the line of sight.
        if let Some(r) = refinement.filter(|_| self.fits_free_width()) {
            refinement = self
                .refine_with(r.configuration, &measures, refine::Width::FreeFromFit)
                .filter(|a| self.plausible(&a.configuration))
                .or(Some(r));
        }
        let mirror = self.check_mirror(refinement, &measures);
        let mut checked = self.check_line_of_sight(mirror, &measures);
        // The length rests on one view's end while the other view's own end lay
        // elsewhere: it is only as certain as the choice between the two.
        let tips = measures.iter().filter(|m| m.tip.is_some()).count();
        if let (Some(d), Some(r), 1) = (
            settled.end_disagreement_mm,
            checked.refinement.as_mut(),
            tips,
        ) {
            r.widen_along_the_arc(0.25 * d * d);
        }
        // Both views' ends agree on the length, but another length has much of that
        // support too: the length is as certain as the choice between the two, a
        // two-point mixture weighted by their supports.
        if let (Some(a), Some(r)) = (settled.end_alternative, checked.refinement.as_mut()) {
            if a.support_share >= ALTERNATIVE_END_SHARE {
                let p = a.support_share / (1.0 + a.support_share);
                r.widen_along_the_arc(p * (1.0 - p) * a.gap_mm * a.gap_mm);
            }
        }
        let fit = t0.elapsed();
        let marks = StageMarks {
            segment,
            stereo,
            fit,
        };
        let Some(mut refinement) = checked.refinement else {
            return Estimate::traced(Status::FitFailed, centrelines).with_total(t0.elapsed());
        };
        let rejected =
            if refinement.rms_px > MAX_FIT_RMS_PX || !self.plausible(&refinement.configuration) {
                Some(Status::FitFailed)
            } else if checked.ambiguous {
                Some(Status::Ambiguous)
            } else {
                None
            };
        if let Some(status) = rejected {
            let mut e = Estimate::traced(status, centrelines);
            e.rms_px = Some(refinement.rms_px);
            return e.with_total(t0.elapsed());
        }
        if let Some(k) = kept {
            k.clone_from(&measures);
        }
        let refinement_q = refinement.configuration;
        let overruled = [0, 1].map(|k| lines[k].tip.is_some() && measures[k].tip.is_none());
        let check = self.check_against_images(*views, &refinement_q, overruled);
        let contradicted = check.is_some_and(|c| !c.consistent());
        let tip_seen = [measures[0].tip.is_some(), measures[1].tip.is_some()];
        // What the images show at the end (a run without edges before it, limbs
        // running on past it): the end is as uncertain as that reaches.
        if let Some(c) = check.filter(|_| !contradicted) {
            let end_mm = c.end_uncertainty_mm(2.0 * self.model.robot().outer_radius_mm, tip_seen);
            if end_mm > 0.0 {
                refinement.widen_along_the_arc(end_mm * end_mm);
            }
        }
        if let Some(c) = self.rig.base_covariance {
            self.add_base_uncertainty(&mut refinement, &measures, &c);
        }
        let e = Estimate::measured(
            &self.model,
            MeasuredFrame {
                refinement,
                tip_seen,
                tip_near: [measures[0].tip_near, measures[1].tip_near],
                tip_faint: [measures[0].tip_faint, measures[1].tip_faint],
                rim_edges: [measures[0].rim.len(), measures[1].rim.len()],
                triangulated: tri.points.len(),
                rms_3d_mm: tri.arc.map(|f| f.rms_mm),
                centrelines,
            },
        );
        if e.status != Status::Ok {
            return e.with_total(t0.elapsed());
        }
        let mut e = e.with_timings(&marks, t0.elapsed());
        e.image_check = check;
        // A length that rests on one view's end, and that end faint: where the
        // tube stops cannot be told from the ground there. Over seven tuning seeds
        // (13 679 `ok` frames, true base) such frames were gross errors in 51 of 80.
        let on_one_faint_end =
            (0..2).any(|k| tip_seen[k] && !tip_seen[1 - k] && measures[k].tip_faint);
        if contradicted {
            e.flagged(Status::Inconsistent)
        } else if on_one_faint_end {
            e.flagged(Status::TipNotVisible)
        } else {
            e
        }
    }

    /// Whether fits take out each side's common shift ([`shift`]): asked for, and
    /// the cameras look from nearly the same direction.
    pub(crate) fn fits_side_shifts(&self) -> bool {
        self.options.side_shifts && self.views_alike
    }

    /// Whether the last fits take the tube's apparent width free ([`width`]): asked
    /// for, the cameras look from nearly the same direction, and no side shifts.
    pub(crate) fn fits_free_width(&self) -> bool {
        self.options.free_width && self.views_alike && !self.fits_side_shifts()
    }

    /// Both images have the rig's size.
    fn sizes_match(&self, left: &GreyImage, right: &GreyImage) -> bool {
        left.width == right.width
            && left.height == right.height
            && left.width == self.rig.image_width as usize
            && left.height == self.rig.image_height as usize
    }

    /// A grey image as the tracer reads it.
    fn grey_view<'a>(&self, img: GreyImage<'a>) -> GreyView<'a> {
        GreyView::new(
            img.data,
            img.width,
            img.height,
            self.options.polarity,
            match self.model.robot().tip_cap_mm {
                Some(_) => TubeEnd::Cap,
                None => TubeEnd::Free,
            },
        )
    }

    /// Traces the centreline in both views from the projected base (or, where the
    /// catheter is not there, from where the search finds it); also the distance of
    /// each view's catheter from the base's projection (px).
    /// `step_px` apart are the stations.
    fn trace_pair(&self, views: &[GreyView; 2], step_px: f64) -> Result<Traced, TraceFailure> {
        let mut lines = Vec::with_capacity(2);
        let mut offsets = [0.0; 2];
        let mut readings = [views[0].reading(), views[1].reading()];
        for (k, (img, start)) in views.iter().zip(&self.starts).enumerate() {
            let (a, used) = match self.acquire(img, start, step_px) {
                // Found only by the search, off the base: a tube at the base too dim
                // on one limb for the fixed threshold, found at its noise's, is the
                // catheter rather than what the search reached.
                Ok(a) if a.offset_px > BASE_OFF_WIDTHS * start.width_px => {
                    self.acquire_dim(img, start, step_px).unwrap_or((a, *img))
                }
                Ok(a) => (a, *img),
                Err(TraceFailure::NoCatheter) => self.acquire_dim(img, start, step_px)?,
                Err(e) => return Err(e),
            };
            lines.push(a.line);
            offsets[k] = a.offset_px;
            readings[k] = used.reading();
        }
        // A view whose trace found no end and did not run off the image may show a
        // tube dimmer than the fixed threshold allows: it is traced again with the
        // threshold its own noise allows, and that trace stands if it finds an end.
        for (k, (img, start)) in views.iter().zip(&self.starts).enumerate() {
            let l = &lines[k];
            if l.tip.is_some() || l.tip_beyond.is_some() || l.left_image {
                continue;
            }
            // Then, if that finds none either, read by its bands too.
            for view in dimmer_views(img) {
                if let Ok(a) = self.acquire(&view, start, step_px) {
                    if a.line.tip.is_some() {
                        lines[k] = a.line;
                        offsets[k] = a.offset_px;
                        readings[k] = view.reading();
                        break;
                    }
                }
            }
        }
        Ok(Traced {
            lines,
            base_offset_px: offsets,
            readings,
        })
    }

    /// A tube too dim for the fixed threshold is not found at all: it is looked for
    /// again at the threshold the image's noise allows. That trace stands where the
    /// base puts the tube and if it runs long enough to be one: at that threshold,
    /// in an empty scene, the search finds clutter farther off and a few widths of
    /// shading below the mount. A trace that finds an end is preferred; failing
    /// that, the first without one stands (clutter in line past the end can carry
    /// a trace on to the border), and the other view's end sets the length.
    fn acquire_dim<'a>(
        &self,
        img: &GreyView<'a>,
        start: &TraceStart,
        step_px: f64,
    ) -> Result<(acquire::Acquired, GreyView<'a>), TraceFailure> {
        let mut endless = None;
        for view in dimmer_views(img) {
            let Ok(a) = self.acquire(&view, start, step_px) else {
                continue;
            };
            if a.offset_px > BASE_OFF_WIDTHS * start.width_px
                || (a.line.points.len() as f64 * step_px)
                    < FOUND_BY_NOISE_MIN_WIDTHS * start.width_px
            {
                continue;
            }
            if a.line.tip.is_some() {
                return Ok((a, view));
            }
            if endless.is_none() {
                endless = Some((a, view));
            }
        }
        endless.ok_or(TraceFailure::NoCatheter)
    }

    /// Traces both views (from the rig's base frame) and returns what the fit uses.
    pub(crate) fn measure_pair(
        &self,
        left: GreyImage,
        right: GreyImage,
    ) -> Option<Vec<ViewMeasure>> {
        let traced = self
            .trace_pair(&[self.grey_view(left), self.grey_view(right)], STEP_PX)
            .ok()?;
        Some(measure::measure(&traced.lines))
    }

    /// A fit the body cannot take, from both views' ends, or none at all, that their
    /// look along the fit did not mend: a trace that stopped where clutter as bright
    /// as the tube crosses it (or ran on along the clutter) gives an end far from the
    /// other view's, and the two pull the fit to a long curl (seen: Lc 195–315 mm for
    /// 150–160 mm bends) or apart until it fails. Each view's end is left out in
    /// turn, the other deciding the length alone; the plausible fit that fits best,
    /// if any, is returned, for the ends along it to be looked at as for any fit.
    fn plausible_with_one_end(
        &self,
        q0: Configuration,
        measures: Vec<ViewMeasure>,
    ) -> Option<(refine::Refinement, Vec<ViewMeasure>)> {
        if measures.iter().filter(|m| m.tip.is_some()).count() < 2 {
            return None;
        }
        (0..measures.len())
            .filter_map(|k| {
                let mut one = measures.clone();
                one[k].drop_tip();
                let r = self.refine(q0, &one)?;
                self.plausible(&r.configuration).then_some((r, one))
            })
            .min_by(|a, b| a.0.rms_px.total_cmp(&b.0.rms_px))
    }

    /// Physically possible for this robot: bends up to 180°, lengths within what the
    /// body can be compressed to or stretched by.
    fn plausible(&self, q: &Configuration) -> bool {
        let l0 = self.model.robot().length_mm;
        q.theta_rad.is_finite()
            && q.theta_rad <= std::f64::consts::PI
            && q.length_mm >= PLAUSIBLE_LENGTH.0 * l0
            && q.length_mm <= PLAUSIBLE_LENGTH.1 * l0
    }

    /// Diagnostic: traces both views and reports, per view, how a known configuration
    /// fits that view's edges and tip — for checking a rig or a known pose.
    pub fn diagnose(
        &self,
        left: GreyImage,
        right: GreyImage,
        q: &Configuration,
    ) -> Option<[ViewDiagnosis; 2]> {
        let measures = self.measure_pair(left, right)?;
        let one = |view: View| {
            let only: Vec<ViewMeasure> = View::BOTH
                .iter()
                .map(|v| {
                    let m = &measures[v.index()];
                    if *v == view {
                        m.edges_only()
                    } else {
                        m.nothing()
                    }
                })
                .collect();
            let mut r = Vec::new();
            self.residuals(&image_model::to_params(q), &only, &mut r);
            let rms = (r.iter().map(|v| v * v).sum::<f64>() / r.len().max(1) as f64).sqrt();
            ViewDiagnosis {
                edge_rms_px: rms,
                tip_residual_px: measures[view.index()]
                    .tip
                    .and_then(|t| self.tip_residual_px(q, view, &t, false)),
                edges: r.len(),
            }
        };
        Some([one(View::Left), one(View::Right)])
    }
}

/// One pass of the stages over a frame: its estimate, and the frame's fitted
/// shape where, measured without a prior and `ok`, a view's trace stopped short of
/// its fitted end ([`Pipeline::trace_stops_short`]): the shape to measure it again
/// from.
struct Pass {
    estimate: Estimate,
    retrace_from: Option<Configuration>,
}

impl Pass {
    fn of(estimate: Estimate) -> Self {
        Pass {
            estimate,
            retrace_from: None,
        }
    }
}

/// How a known configuration fits one view (see [`Pipeline::diagnose`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewDiagnosis {
    /// RMS of the weighted edge residuals (px).
    pub edge_rms_px: f64,
    /// The traced tip's residual along the axis (px), if a tip was traced.
    pub tip_residual_px: Option<f64>,
    /// Edge residuals counted.
    pub edges: usize,
}

/// The view at the threshold its noise allows, where that is lower than its own.
fn more_sensitive<'a>(img: &GreyView<'a>) -> Option<GreyView<'a>> {
    let sensitive = img.sensitive();
    (sensitive.min_edge_gradient < img.min_edge_gradient).then_some(sensitive)
}

/// The ways to read a view whose edges found no tube or no end, in the order they
/// are tried: at the threshold its noise allows (where lower), then, at the lower
/// of the two, also by its bands; then the same with profiles averaged over a
/// longer stretch of the axis (their noise, and the threshold, √3 lower); last,
/// both banded views traced across stretches where the tube does not show.
fn dimmer_views<'a>(img: &GreyView<'a>) -> impl Iterator<Item = GreyView<'a>> {
    let sensitive = more_sensitive(img);
    let banded = sensitive.unwrap_or(*img).banded();
    let longer = img.along_longer();
    let long_sensitive = more_sensitive(&longer);
    let long_banded = long_sensitive.unwrap_or(longer).banded();
    let bridged = [banded.bridging(), long_banded.bridging()];
    sensitive
        .into_iter()
        .chain([banded])
        .chain(long_sensitive)
        .chain([long_banded])
        .chain(bridged)
}
