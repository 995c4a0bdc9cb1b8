//! One stereo frame → one estimate: trace both centrelines from the projected base,
//! match and triangulate (initial arc), refine θ, ϕ, Lc against both images
//! (centre points and tip edge, robust Gauss–Newton), propagate the covariance to
//! the tensions, and report status, quality and per-stage timings.

use crate::fit::fit_arc;
use crate::model::{arc_frame, arc_point, Configuration, LoadModel, SlackRule};
use crate::vision::centreline::{
    end_candidates, end_gradient, trace, Centreline, GreyView, Polarity, TraceFailure,
};
use crate::vision::rig::{Pose, Rig};
use crate::vision::stereo::{match_epipolar, normalise, triangulate};
use nalgebra::{Matrix3, Vector2, Vector3};
use serde::Serialize;
use std::time::Instant;

/// Trace starts this far below the base, clear of the mount's lower face.
const START_BELOW_BASE_MM: f64 = 4.0;
/// Station spacing along the tube (px).
const STEP_PX: f64 = 3.0;
const MAX_STATIONS: usize = 400;
/// Centre points this close to the tip edge (in tube widths) see the end face, not
/// the body, and are left out of the fit.
const TIP_EXCLUSION_WIDTHS: f64 = 0.7;
/// Model samples along the arc for the image residuals.
const MODEL_SAMPLES: usize = 40;
/// Threshold of the robust (Huber) loss on image residuals (px): good edges sit within
/// ~0.1 px of the model; an edge pushed by clutter or a dim limb is down-weighted.
/// (A redescending Cauchy loss gave better medians but local minima: 30° ϕ outliers.)
const HUBER_PX: f64 = 0.3;
/// Weight of a tip as sharp as the view's sharp edges, relative to one edge: the tip
/// is the only measurement of length along the axis. A dimmer end counts for less,
/// (its gradient / the edges')², see [`ViewMeasure::tip_sw`].
const TIP_WEIGHT: f64 = 8.0;
const GN_ITERATIONS: usize = 12;
/// Gauss–Newton steps with a freshly computed Jacobian before it is held.
const FRESH_JACOBIAN_STEPS: usize = 2;
/// Steps below these (rad of curvature vector, mm) end the iterations: 0.0006° and
/// 0.1 µm, far below what the images resolve.
const GN_STOP: (f64, f64) = (1e-5, 1e-4);
/// Rim points sampled to find the end of the tube's outline (15°: < 0.01 r error).
const RIM_SAMPLES: usize = 24;
/// A tip residual above this (px) and this many times the other view's is an outlier.
const TIP_OUTLIER_PX: f64 = 1.5;
const TIP_OUTLIER_RATIO: f64 = 3.0;
/// The second end search starts this many tube radii before the fitted tip (clear of
/// the end face) and reaches this many widths beyond it.
const END_SEARCH_FROM_RADII: f64 = 2.5;
const END_SEARCH_REACH_WIDTHS: f64 = 1.5;
/// Starting bends tried besides the triangulated arc (cost evaluated, best refined).
const START_THETAS_DEG: [f64; 3] = [5.0, 35.0, 70.0];
const START_PHIS: usize = 6;
/// A triangulated start whose mean robust cost is below that of a residual this large
/// (px) is used directly.
const GOOD_START_PX: f64 = 1.5;
/// Width outliers: neighbours on either side, and the departure (px, or fraction).
const ODD_WIDTH_WINDOW: usize = 12;
const ODD_WIDTH_PX: f64 = 0.7;
const ODD_WIDTH_FRACTION: f64 = 0.03;
/// Looks at the ends along the fitted axis (again while the length moves by more than
/// this, mm).
const END_LOOKS: usize = 3;
const END_LOOK_AGAIN_MM: f64 = 1.0;
/// Two views' tips agree when their implied lengths are this close (mm).
const TIP_AGREE_MM: f64 = 2.0;
const NEAR_RIM_VOTE: f64 = 0.9;
/// A reading's vote falls off as a Gaussian around it, of this width (mm) plus a
/// fraction of the length change it implies (read off a model that far from it,
/// the linearised change is that much less certain).
const TIP_VOTE_MM: f64 = 0.4;
const TIP_VOTE_PER_MM: f64 = 0.2;
/// Below this support from either view (a full vote is 1) the views disagree.
const DISAGREE_SUPPORT: f64 = 0.3;
/// A near-rim and a far-rim reading this close (mm) are one face's two rims.
const BOTH_RIMS_MM: f64 = 1.0;
/// A near-rim reading's vote (a far rim's is 1): the far rim is the usual end.
/// Fitted lengths outside this fraction of L0 are not taken: compressing the paper's
/// catheter by 20 % takes ~130 N of total tendon pull, stretching it is impossible
/// for tendons that only pull; a fit out there has latched onto something else.
const PLAUSIBLE_LENGTH: (f64, f64) = (0.8, 1.03);
/// A fit whose robust RMS exceeds this is rejected rather than reported.
pub const MAX_FIT_RMS_PX: f64 = 2.0;
/// A view carries the fit alone when the other has under this share of its edges.
const CARRYING_SHARE: f64 = 0.5;
/// The mirrored bend is clearly worse when its robust RMS exceeds the fit's by
/// this factor; within it, the frame is ambiguous.
const MIRROR_CLEAR: f64 = 1.15;
/// ... and only when the two tips lie this far apart (mm): closer, both answers
/// are about the same shape.
const MIRROR_APART_MM: f64 = 3.0;
/// Edge (and tip) bias allowed for in the reported uncertainty (px): what the edge
/// model leaves of shading's pull on the outline (0.05–0.3 px on the twin's looks).
/// At 0.1 px, 2-SD intervals hold 90–100 % of the θ and Lc errors on all six
/// rendered recordings (without it: 15–63 %).
const EDGE_BIAS_PX: f64 = 0.1;
/// Below this θ the bending plane ϕ is reported as undefined.
pub const PHI_UNDEFINED_BELOW_DEG: f64 = 1.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Ok,
    NoCatheter,
    BaseNotInView,
    TipNotVisible,
    FitFailed,
    UnreadableImage,
    MissingImage,
    SizeMismatch,
    Unreachable,
    /// One view carries the fit and the bend mirrored through its image plane fits
    /// about as well: which of the two it is, the images do not say.
    Ambiguous,
}

impl Status {
    pub fn as_str(&self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::NoCatheter => "no_catheter",
            Status::BaseNotInView => "base_not_in_view",
            Status::TipNotVisible => "tip_not_visible",
            Status::FitFailed => "fit_failed",
            Status::UnreadableImage => "unreadable_image",
            Status::MissingImage => "missing_image",
            Status::SizeMismatch => "size_mismatch",
            Status::Unreachable => "unreachable",
            Status::Ambiguous => "ambiguous",
        }
    }
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct Timings {
    pub segment_us: f64,
    pub stereo_us: f64,
    pub fit_us: f64,
    pub model_us: f64,
    pub total_us: f64,
}

/// The estimate of one stereo frame. Numbers are `None` unless `status` is `ok`.
#[derive(Debug, Clone, Serialize)]
pub struct Estimate {
    pub status: Status,
    pub theta_deg: Option<f64>,
    /// `None` when θ is too small for a bending plane to exist.
    pub phi_deg: Option<f64>,
    pub length_mm: Option<f64>,
    pub tensions_n: Option<Vec<f64>>,
    pub slack: Option<Vec<bool>>,
    /// Standard deviation of each tension from the fit's covariance.
    pub tension_sd_n: Option<Vec<f64>>,
    /// Tensions assuming the no-slack controller (θ, ϕ only; far less length-sensitive).
    pub no_slack_tensions_n: Option<Vec<f64>>,
    pub theta_sd_deg: Option<f64>,
    pub phi_sd_deg: Option<f64>,
    pub length_sd_mm: Option<f64>,
    /// Robust RMS image residual of the refined arc (px).
    pub rms_px: Option<f64>,
    /// RMS distance of the triangulated points from the initial arc (mm).
    pub rms_3d_mm: Option<f64>,
    pub points_used: usize,
    pub triangulated: usize,
    /// Whether each view's end entered the final fit: with one alone the length is
    /// fixed along that view's rays only (see `length_sd_mm`).
    pub tip_seen: [bool; 2],
    /// Image centrelines (px), for overlays.
    #[serde(skip)]
    pub centrelines: [Vec<Vector2<f64>>; 2],
    pub timings: Timings,
}

impl Estimate {
    pub fn failed(status: Status) -> Self {
        Estimate {
            status,
            theta_deg: None,
            phi_deg: None,
            length_mm: None,
            tensions_n: None,
            slack: None,
            tension_sd_n: None,
            no_slack_tensions_n: None,
            theta_sd_deg: None,
            phi_sd_deg: None,
            length_sd_mm: None,
            rms_px: None,
            rms_3d_mm: None,
            points_used: 0,
            triangulated: 0,
            tip_seen: [false, false],
            centrelines: [Vec::new(), Vec::new()],
            timings: Timings::default(),
        }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PipelineOptions {
    pub polarity: Polarity,
}

/// The pipeline for one rig and robot; everything per-rig is computed once.
pub struct Pipeline {
    rig: Rig,
    model: LoadModel,
    options: PipelineOptions,
    starts: [(Vector2<f64>, Vector2<f64>, f64); 2],
}

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("{0}")]
    Rig(String),
}

/// One reading of an end candidate: where, as which rim, the length change it
/// implies (mm) and the candidate's rank in its view's search.
#[derive(Debug, Clone, Copy)]
struct EndReading {
    px: Vector2<f64>,
    near: bool,
    dl_mm: f64,
    rank: usize,
    /// Found past the trace's one-edge stations: counts only where the other view
    /// agrees (clutter continuing a tube also ends somewhere).
    beyond: bool,
}

/// A refined fit: configuration, robust RMS (px), covariance of (θ, ϕ, Lc) from the
/// residuals' scatter, residuals, and the covariance an edge bias of
/// [`EDGE_BIAS_PX`] would add.
type Refined = (Configuration, f64, Matrix3<f64>, usize, Matrix3<f64>);

/// One view's measurements for the fit: weighted tube edges and the tip edge.
#[derive(Debug, Clone)]
pub struct ViewMeasure {
    /// (edge px, side of the axis, √weight).
    edges: Vec<(Vector2<f64>, f64, f64)>,
    tip: Option<Vector2<f64>>,
    /// The tip measured is the near rim of an end face seen from its front (the
    /// body–face boundary), not the far rim where the outline ends.
    tip_near: bool,
    /// √ of the tip's weight relative to [`TIP_WEIGHT`]: (end gradient / G)² as for
    /// the edges — a dim end barely above the background is found where noise puts
    /// it, and in views that see the tip end-on such a misreading becomes depth.
    tip_sw: f64,
    /// G: the view's 90th-percentile edge gradient (grey/px).
    g90: f64,
}

/// Edge weights are (gradient / G)², G the 90th-percentile gradient of the view: an
/// edge's localisation error grows as its gradient falls, and the dim limb of a
/// side-lit tube is also the one that a shading ramp biases. Floor keeps it counted.
const EDGE_WEIGHT_FLOOR: f64 = 0.02;

impl Pipeline {
    pub fn new(
        rig: Rig,
        model: LoadModel,
        options: PipelineOptions,
    ) -> Result<Self, PipelineError> {
        let mut starts = [(Vector2::zeros(), Vector2::zeros(), 0.0); 2];
        for (side, start) in starts.iter_mut().enumerate() {
            let pose = rig.cam_from_base(side).map_err(PipelineError::Rig)?;
            let cam = rig.camera(side);
            let a = pose.apply(&Vector3::new(0.0, 0.0, START_BELOW_BASE_MM));
            let b = pose.apply(&Vector3::new(0.0, 0.0, START_BELOW_BASE_MM + 2.0));
            let (Some(pa), Some(pb)) = (cam.project(&a), cam.project(&b)) else {
                return Err(PipelineError::Rig(format!(
                    "the catheter base is behind camera {side}"
                )));
            };
            let width = 2.0 * model.robot().outer_radius_mm * cam.fx() / a.z;
            *start = (pa, (pb - pa).normalize(), width);
        }
        Ok(Pipeline {
            rig,
            model,
            options,
            starts,
        })
    }

    pub fn rig(&self) -> &Rig {
        &self.rig
    }
    pub fn model(&self) -> &LoadModel {
        &self.model
    }

    /// Runs on two grey images (row-major bytes).
    pub fn process(&self, left: (&[u8], usize, usize), right: (&[u8], usize, usize)) -> Estimate {
        self.run(left, right, None)
    }

    /// [`Self::process`], and for an `ok` frame what its final fit used: the tube
    /// edges and the ends chosen among the candidates (not the traced ones, which
    /// clutter touching the tip can carry too far) — for the base registration.
    pub fn process_measured(
        &self,
        left: (&[u8], usize, usize),
        right: (&[u8], usize, usize),
    ) -> (Estimate, Option<Vec<ViewMeasure>>) {
        let mut kept = Vec::new();
        let e = self.run(left, right, Some(&mut kept));
        let m = (e.status == Status::Ok).then_some(kept);
        (e, m)
    }

    fn run(
        &self,
        left: (&[u8], usize, usize),
        right: (&[u8], usize, usize),
        kept: Option<&mut Vec<ViewMeasure>>,
    ) -> Estimate {
        let t0 = Instant::now();
        let views = [left, right];
        if left.1 != right.1
            || left.2 != right.2
            || left.1 != self.rig.image_width as usize
            || left.2 != self.rig.image_height as usize
        {
            return Estimate::failed(Status::SizeMismatch);
        }
        let lines = match self.trace_pair(left, right) {
            Ok(l) => l,
            Err(TraceFailure::NoCatheter) => {
                return timed(Estimate::failed(Status::NoCatheter), t0)
            }
            Err(TraceFailure::BaseNotInView) => {
                return timed(Estimate::failed(Status::BaseNotInView), t0)
            }
        };
        let t_seg = t0.elapsed();
        let tip_seen = [lines[0].tip.is_some(), lines[1].tip.is_some()];
        let centrelines = [lines[0].points.clone(), lines[1].points.clone()];
        if !tip_seen[0] && !tip_seen[1] {
            let mut e = Estimate::failed(Status::TipNotVisible);
            e.centrelines = centrelines;
            return timed(e, t0);
        }
        let mut measures = Self::measure(&lines);
        // Stereo: correspondences along the curves, triangulated, into the base frame.
        let base_from_left = match self.rig.cam_from_base(0) {
            Ok(p) => p.inverse(),
            Err(_) => return Estimate::failed(Status::FitFailed),
        };
        let nl = normalise(&self.rig, 0, &lines[0].points);
        let nr = normalise(&self.rig, 1, &lines[1].points);
        let pairs = match_epipolar(&self.rig, &nl, &nr);
        let pts: Vec<Vector3<f64>> = triangulate(&self.rig, &pairs)
            .unwrap_or_default()
            .iter()
            .map(|p| base_from_left.apply(p))
            .collect();
        let t_stereo = t0.elapsed();
        let init = fit_arc(&pts, None);
        let q0 = self.best_start(init.map(|f| f.configuration), &measures);
        let mut refined = self.refine(q0, &measures);
        // Second look at the ends, along the fitted axis: the measured centre near the
        // tip can sit off the axis (a dark limb), and off-axis lines meet a face-on end
        // face early. Looked at again when the length moved: the search reaches only
        // so far beyond the predicted end.
        let mut looks: Vec<(Option<Refined>, Vec<ViewMeasure>)> = Vec::new();
        for _ in 0..END_LOOKS {
            let Some((q, ..)) = &refined else { break };
            let q = *q;
            if !self.choose_ends(&views, &lines, &q, &mut measures) {
                break;
            }
            let next = self.refine(q, &measures).or(refined);
            let moved = next
                .as_ref()
                .is_some_and(|(n, ..)| (n.length_mm - q.length_mm).abs() > END_LOOK_AGAIN_MM);
            refined = next;
            looks.push((refined, measures.clone()));
            if !moved {
                break;
            }
        }
        // The looks can alternate between both views' ends and one view's alone (the
        // length then ill-determined along that view's rays): keep a look with both
        // views' ends if there is one (two rays fix the tip; a one-view fit through a
        // wrong end can still report a small variance), then the best-determined.
        if looks.len() > 1 {
            let var = |r: &Option<Refined>| r.as_ref().map_or(f64::MAX, |x| x.2[(2, 2)]);
            let tips = |m: &[ViewMeasure]| m.iter().filter(|v| v.tip.is_some()).count();
            if let Some(best) = looks.into_iter().min_by(|a, b| {
                tips(&b.1)
                    .cmp(&tips(&a.1))
                    .then(var(&a.0).total_cmp(&var(&b.0)))
            }) {
                refined = best.0;
                measures = best.1;
            }
        }
        // A tip that touches clutter (a bright bar continuing the tube) is found too far
        // out in that view: with both tips seen, drop one that disagrees with the fit
        // by far more than the other, and fit again.
        if let Some((q, ..)) = &refined {
            let r: Vec<Option<f64>> = (0..2)
                .map(|side| {
                    measures[side]
                        .tip
                        .and_then(|t| self.tip_residual_px(q, side, &t, measures[side].tip_near))
                })
                .collect();
            if let (Some(a), Some(b)) = (r[0], r[1]) {
                let (worst, other) = if a.abs() > b.abs() { (0, b) } else { (1, a) };
                let bad = a.abs().max(b.abs());
                if bad > TIP_OUTLIER_PX && bad > TIP_OUTLIER_RATIO * other.abs() {
                    measures[worst].tip = None;
                    measures[worst].tip_near = false;
                    measures[worst].tip_sw = 1.0;
                    let q = *q;
                    refined = self.refine(q, &measures).or(refined);
                }
            }
        }
        // One view carrying the fit (the other's edges few, or its end lost) leaves
        // depth along that view's rays to the other's remnant: the bend mirrored
        // through that view's image plane can fit nearly as well. Fit it; if it does
        // better it is the answer, if about as well the frame is ambiguous.
        let mut ambiguous = false;
        if let Some((q, rms, ..)) = &refined {
            if let Some(side) = self.carrying_view(&measures) {
                let mirrored = self.mirrored(q, side);
                // The refit is the mirror if its tip lies on the other side of that
                // view's image plane (it may instead fall back to `q`, or to another
                // length on the same side: not this ambiguity).
                let depth = |c: &Configuration| self.depth_from_base_mm(c, side);
                let distinct = |m: &Refined| {
                    let (a, b) = (depth(q), depth(&m.0));
                    a * b < 0.0 && (a - b).abs() > MIRROR_APART_MM
                };
                let refit = mirrored.and_then(|m| self.refine(m, &measures));
                if let Some(m) = refit.filter(distinct) {
                    if m.1 < *rms {
                        ambiguous = m.1 > *rms / MIRROR_CLEAR;
                        refined = Some(m);
                    } else {
                        ambiguous = m.1 < *rms * MIRROR_CLEAR;
                    }
                }
            }
        }
        let t_fit = t0.elapsed();
        let Some((q, rms_px, scatter, used, sys)) = refined else {
            let mut e = Estimate::failed(Status::FitFailed);
            e.centrelines = centrelines;
            return timed(e, t0);
        };
        if rms_px > MAX_FIT_RMS_PX || !self.plausible(&q) {
            let mut e = Estimate::failed(Status::FitFailed);
            e.rms_px = Some(rms_px);
            e.centrelines = centrelines;
            return timed(e, t0);
        }
        if ambiguous {
            let mut e = Estimate::failed(Status::Ambiguous);
            e.rms_px = Some(rms_px);
            e.centrelines = centrelines;
            return timed(e, t0);
        }
        if let Some(k) = kept {
            k.clone_from(&measures);
        }
        let cov = scatter + sys;
        let mut e = Estimate::failed(Status::Ok);
        e.centrelines = centrelines;
        e.tip_seen = [measures[0].tip.is_some(), measures[1].tip.is_some()];
        e.points_used = used;
        e.triangulated = pts.len();
        e.rms_px = Some(rms_px);
        e.rms_3d_mm = init.map(|f| f.rms_mm);
        let tensions = match self.model.tensions(&q) {
            Ok(t) => t,
            Err(_) => {
                let mut u = Estimate::failed(Status::Unreachable);
                u.centrelines = e.centrelines;
                return timed(u, t0);
            }
        };
        let j = self.model.jacobian(&q);
        let sd: Vec<f64> = (0..tensions.len())
            .map(|i| {
                let g = Vector3::new(
                    j.dtension_dtheta_n_per_rad[i],
                    j.dtension_dphi_n_per_rad[i],
                    j.dtension_dlength_n_per_mm[i],
                );
                (g.transpose() * cov * g)[(0, 0)].max(0.0).sqrt()
            })
            .collect();
        e.theta_deg = Some(q.theta_deg());
        e.phi_deg = (q.theta_deg() >= PHI_UNDEFINED_BELOW_DEG).then(|| q.phi_deg());
        e.length_mm = Some(q.length_mm);
        e.theta_sd_deg = Some(cov[(0, 0)].max(0.0).sqrt().to_degrees());
        e.phi_sd_deg = e.phi_deg.map(|_| cov[(1, 1)].max(0.0).sqrt().to_degrees());
        e.length_sd_mm = Some(cov[(2, 2)].max(0.0).sqrt());
        e.slack = Some(tensions.iter().map(|t| *t < 0.0).collect());
        e.tensions_n = Some(tensions);
        e.tension_sd_n = Some(sd);
        e.no_slack_tensions_n = self
            .model
            .no_slack(q.theta_rad, q.phi_rad, SlackRule::WorstCase)
            .ok()
            .map(|n| n.tensions_n);
        e.timings = Timings {
            segment_us: t_seg.as_secs_f64() * 1e6,
            stereo_us: (t_stereo - t_seg).as_secs_f64() * 1e6,
            fit_us: (t_fit - t_stereo).as_secs_f64() * 1e6,
            model_us: 0.0,
            total_us: 0.0,
        };
        let t_model = t0.elapsed();
        e.timings.model_us = (t_model - t_fit).as_secs_f64() * 1e6;
        e.timings.total_us = t_model.as_secs_f64() * 1e6;
        e
    }

    /// Image residuals of configuration `x = (θ cos ϕ, θ sin ϕ, Lc)` (the curvature
    /// vector form, smooth at straight), with their weights' square roots applied.
    fn residuals(&self, x: &Vector3<f64>, measures: &[ViewMeasure], out: &mut Vec<f64>) -> bool {
        let (Ok(a), Ok(b)) = (self.rig.cam_from_base(0), self.rig.cam_from_base(1)) else {
            return false;
        };
        self.residuals_with(&[a, b], x, measures, out)
    }

    /// Image residuals (edges, tips; px, weighted) of configuration `q` seen through
    /// the given camera poses (camera from base) — the base frame registration moves
    /// the base and calls this.
    pub fn residuals_for_base(
        &self,
        left_from_base: &Pose,
        q: &Configuration,
        measures: &[ViewMeasure],
        out: &mut Vec<f64>,
    ) -> bool {
        let poses = [
            *left_from_base,
            self.rig.right_from_left.then_after(left_from_base),
        ];
        let x = Vector3::new(
            q.theta_rad * q.phi_rad.cos(),
            q.theta_rad * q.phi_rad.sin(),
            q.length_mm,
        );
        self.residuals_with(&poses, &x, measures, out)
    }

    /// A grey image (row-major bytes, width, height) as the tracer reads it.
    fn grey_view<'a>(&self, (data, w, h): (&'a [u8], usize, usize)) -> GreyView<'a> {
        GreyView {
            data,
            w,
            h,
            polarity: self.options.polarity,
        }
    }

    /// Traces the centreline in both views from the projected base.
    fn trace_pair(
        &self,
        left: (&[u8], usize, usize),
        right: (&[u8], usize, usize),
    ) -> Result<Vec<Centreline>, TraceFailure> {
        let mut lines = Vec::with_capacity(2);
        for (side, view) in [left, right].into_iter().enumerate() {
            let g = self.grey_view(view);
            let (start, dir, width) = self.starts[side];
            lines.push(trace(&g, start, dir, width, STEP_PX, MAX_STATIONS)?);
        }
        Ok(lines)
    }

    /// Traces both views (from the rig's base frame) and returns what the fit uses.
    pub fn measure_pair(
        &self,
        left: (&[u8], usize, usize),
        right: (&[u8], usize, usize),
    ) -> Option<Vec<ViewMeasure>> {
        let lines = self.trace_pair(left, right).ok()?;
        Some(Self::measure(&lines))
    }

    fn residuals_with(
        &self,
        poses: &[Pose; 2],
        x: &Vector3<f64>,
        measures: &[ViewMeasure],
        out: &mut Vec<f64>,
    ) -> bool {
        out.clear();
        let q = from_params(x);
        if !(q.length_mm > 1.0) {
            return false;
        }
        let frames: Vec<_> = (0..=MODEL_SAMPLES)
            .map(|i| arc_frame(&q, q.length_mm * i as f64 / MODEL_SAMPLES as f64))
            .collect();
        let r_mm = self.model.robot().outer_radius_mm;
        for (side, m) in measures.iter().enumerate() {
            let pose = poses[side];
            let cam = self.rig.camera(side);
            let centre_base = pose.inverse().t_mm;
            let mut poly = Vec::with_capacity(frames.len());
            // Silhouette lines: axis ± r across the viewing ray, projected.
            let mut sil: [Vec<Vector2<f64>>; 2] = [
                Vec::with_capacity(frames.len()),
                Vec::with_capacity(frames.len()),
            ];
            for f in &frames {
                let p = &f.point_mm;
                let Some(px) = cam.project(&pose.apply(p)) else {
                    return false;
                };
                poly.push(px);
                let t = f.tangent;
                let u = t.cross(&(p - centre_base));
                let un = u.norm();
                if un < 1e-12 {
                    return false;
                }
                let u = u / un;
                let (Some(ea), Some(eb)) = (
                    cam.project(&pose.apply(&(p + u * r_mm))),
                    cam.project(&pose.apply(&(p - u * r_mm))),
                ) else {
                    return false;
                };
                sil[0].push(ea);
                sil[1].push(eb);
            }
            // Which projected silhouette lies on which side of the projected axis.
            let k = poly.len() / 2;
            let along = poly[k + 1] - poly[k - 1];
            let s0 = along.x * (sil[0][k].y - poly[k].y) - along.y * (sil[0][k].x - poly[k].x);
            let (neg, pos) = if s0 < 0.0 { (0, 1) } else { (1, 0) };
            let mut hints = [0usize; 2];
            for (e, side_sign, sw) in &m.edges {
                let which = if *side_sign < 0.0 { 0 } else { 1 };
                let line = &sil[if which == 0 { neg } else { pos }];
                out.push(signed_distance_hint(line, e, &mut hints[which]) * sw);
            }
            if let Some(t) = m.tip {
                // Along the axis only: across it the edges already constrain the arc, and
                // the measured tip's lateral position is as uncertain as the axis direction.
                let Some(r) = self.tip_residual_pose(&q, side, &pose, &t, m.tip_near) else {
                    return false;
                };
                out.push(r * TIP_WEIGHT.sqrt() * m.tip_sw);
            }
        }
        true
    }

    /// The starting point of the refinement: the triangulated arc if it is plausible,
    /// and a coarse grid of bends at the no-slack length; the one with the lowest
    /// robust image cost wins. A wrong start (a bad triangulation where the curve runs
    /// along the epipolar lines) would otherwise end in a confident wrong minimum.
    fn best_start(
        &self,
        triangulated: Option<Configuration>,
        measures: &[ViewMeasure],
    ) -> Configuration {
        let l0 = self.model.robot().length_mm;
        let mut r = Vec::new();
        let cost_of = |q: &Configuration, r: &mut Vec<f64>| -> Option<f64> {
            let x = Vector3::new(
                q.theta_rad * q.phi_rad.cos(),
                q.theta_rad * q.phi_rad.sin(),
                q.length_mm,
            );
            self.residuals(&x, measures, r)
                .then(|| r.iter().map(|v| huber_cost(*v)).sum::<f64>() / r.len().max(1) as f64)
        };
        // A plausible triangulated arc that already fits the images is start enough.
        let tri = triangulated.filter(|q| self.plausible(q));
        if let Some(q) = tri {
            if cost_of(&q, &mut r).is_some_and(|c| c < huber_cost(GOOD_START_PX)) {
                return q;
            }
        }
        let mut cands: Vec<Configuration> = tri.into_iter().collect();
        for th in START_THETAS_DEG {
            for k in 0..START_PHIS {
                let phi = (k as f64 * 360.0 / START_PHIS as f64).to_radians();
                let q = self
                    .model
                    .no_slack(th.to_radians(), phi, SlackRule::WorstCase)
                    .map(|n| n.configuration)
                    .unwrap_or(Configuration {
                        theta_rad: th.to_radians(),
                        phi_rad: phi,
                        length_mm: l0,
                    });
                cands.push(q);
            }
        }
        let mut best = (f64::MAX, cands[0]);
        for q in cands {
            if let Some(c) = cost_of(&q, &mut r) {
                if c < best.0 {
                    best = (c, q);
                }
            }
        }
        best.1
    }

    /// Picks each view's end among the candidates found along the fitted axis, read
    /// either as the far rim of the end face (where the outline ends) or, where that
    /// view sees the face from the front, as its near rim (the body–face boundary).
    /// The readings vote for the length change they imply; each view then takes its
    /// reading within [`TIP_AGREE_MM`] of the winner, or loses its tip. When no length
    /// has both views behind it, the longer view's end stands. Returns whether any
    /// tip changed.
    fn choose_ends(
        &self,
        views: &[(&[u8], usize, usize); 2],
        lines: &[Centreline],
        q: &Configuration,
        measures: &mut [ViewMeasure],
    ) -> bool {
        let mut hyps: [Vec<EndReading>; 2] = [Vec::new(), Vec::new()];
        let l0 = self.model.robot().length_mm;
        // A reading that implies a length the body cannot have is no end (clutter
        // continuing the tube beyond it, typically).
        let possible = |dl: &f64| {
            let l = q.length_mm + dl;
            l >= PLAUSIBLE_LENGTH.0 * l0 && l <= PLAUSIBLE_LENGTH.1 * l0
        };
        for (side, view) in views.iter().enumerate() {
            let g = self.grey_view(*view);
            let cands = self.end_along_model(
                &g,
                side,
                q,
                lines[side].width_px,
                lines[side].background_grey,
            );
            let face_seen = self.face_rim_gap_px(q, side).is_some_and(|d| d > 1.0);
            // The end the trace found past its one-edge stations, beyond the reach of
            // a search along this fit's axis (the fit stopped where the edge pairs
            // did): a candidate for the views to agree on.
            let searched = cands.len();
            let w = lines[side].width_px;
            let beyond = lines[side]
                .tip_beyond
                .filter(|t| cands.iter().all(|c| (c - t).norm() > 0.5 * w));
            let cands: Vec<Vector2<f64>> = cands.into_iter().chain(beyond).collect();
            for (rank, c) in cands.iter().enumerate() {
                for near in [false, true] {
                    if near && !face_seen {
                        continue;
                    }
                    if let Some(dl_mm) = self
                        .implied_length_change(q, side, c, near)
                        .filter(possible)
                    {
                        hyps[side].push(EndReading {
                            px: *c,
                            near,
                            dl_mm,
                            rank,
                            beyond: rank >= searched,
                        });
                    }
                }
            }
        }
        let before: Vec<(Option<Vector2<f64>>, bool)> =
            measures.iter().map(|m| (m.tip, m.tip_near)).collect();
        // A view that shows both rims of a face seen from the front: a candidate whose
        // near-rim reading agrees with another's far-rim reading is that near rim
        // (never the far one), and the other is that far rim.
        for h in hyps.iter_mut() {
            let mut near_only: Vec<usize> = Vec::new();
            let mut far_only: Vec<usize> = Vec::new();
            for a in h.iter().filter(|a| a.near) {
                for b in h.iter().filter(|b| !b.near && b.rank != a.rank) {
                    if (a.dl_mm - b.dl_mm).abs() <= BOTH_RIMS_MM {
                        near_only.push(a.rank);
                        far_only.push(b.rank);
                    }
                }
            }
            h.retain(|c| {
                !((near_only.contains(&c.rank) && !c.near)
                    || (far_only.contains(&c.rank) && c.near))
            });
        }
        if hyps[0].is_empty() && hyps[1].is_empty() {
            return false;
        }
        // Every reading votes for the lengths near its own, far rims fully, near rims
        // a little less, later candidates a little less again: where the face is seen
        // its two rims both vote for the true length, while the near rim misread as
        // the far one gets only the misreadings of the other view.
        let weight =
            |h: &EndReading| (if h.near { NEAR_RIM_VOTE } else { 1.0 }) - 0.05 * h.rank as f64;
        // One view's support for length change `l`: its best reading, plus half the
        // best reading of another candidate (both rims seen).
        let support = |side: usize, l: f64| -> f64 {
            let vote = |h: &EndReading| {
                let width = TIP_VOTE_MM + TIP_VOTE_PER_MM * h.dl_mm.abs();
                weight(h) * (-0.5 * ((h.dl_mm - l) / width).powi(2)).exp()
            };
            let Some(first) = hyps[side].iter().max_by(|a, b| vote(a).total_cmp(&vote(b))) else {
                return 0.0;
            };
            let second = hyps[side]
                .iter()
                .filter(|h| h.rank != first.rank)
                .map(vote)
                .fold(0.0, f64::max);
            vote(first) + 0.5 * second
        };
        // Lengths voted on: every reading, and the midpoint of every pair across views.
        let mut trials: Vec<f64> = hyps.iter().flatten().map(|h| h.dl_mm).collect();
        for a in &hyps[0] {
            for b in &hyps[1] {
                trials.push(0.5 * (a.dl_mm + b.dl_mm));
            }
        }
        let mut best = (f64::MIN, 0.0);
        for l in trials {
            let sc = support(0, l) + support(1, l);
            if sc > best.0 + 1e-9 {
                best = (sc, l);
            }
        }
        let mut target = best.1;
        // Both views found ends but no length has both behind it: an end is far more
        // often lost early (a dim or clutter-masked tip) than found beyond the tube
        // (a bar of clutter continuing it is cut off by the narrow-span test), so the
        // longer view's own first reading stands and the other view's tip goes.
        if !hyps[0].is_empty()
            && !hyps[1].is_empty()
            && support(0, target).min(support(1, target)) < DISAGREE_SUPPORT
        {
            let own = |side: usize| {
                hyps[side]
                    .iter()
                    .filter(|h| !h.beyond)
                    .max_by(|a, b| weight(a).total_cmp(&weight(b)))
                    .map_or(f64::MIN, |h| h.dl_mm)
            };
            target = own(0).max(own(1));
        }
        for side in 0..2 {
            let pick = hyps[side]
                .iter()
                .filter(|h| (h.dl_mm - target).abs() <= TIP_AGREE_MM)
                .min_by(|x, y| {
                    let cx = (x.dl_mm - target).abs() + (1.0 - weight(x));
                    let cy = (y.dl_mm - target).abs() + (1.0 - weight(y));
                    cx.total_cmp(&cy)
                });
            match pick {
                Some(h) => {
                    measures[side].tip = Some(h.px);
                    measures[side].tip_near = h.near;
                    // Edges up to a far rim chosen before the traced end (the trace
                    // ran on along clutter); a near rim lies before the face's centre,
                    // up to which the body's silhouette runs: edges as traced.
                    if !h.near {
                        measures[side].edges =
                            Self::view_edges(&lines[side], measures[side].g90, Some(h.px), true);
                    }
                    measures[side].tip_sw =
                        self.tip_strength(views[side], q, side, h.px, measures[side].g90);
                }
                None => {
                    // This view's end disagrees with the chosen length: a traced tip
                    // stays only if it agrees, else the other view decides alone.
                    let agrees = hyps[side].is_empty()
                        && measures[side].tip.is_some_and(|t| {
                            self.implied_length_change(q, side, &t, false)
                                .is_some_and(|dl| (dl - target).abs() <= TIP_AGREE_MM)
                        });
                    if !agrees {
                        measures[side].tip = None;
                        measures[side].tip_near = false;
                        measures[side].tip_sw = 1.0;
                        // Without an end of its own, its edges end where the end the
                        // other view chose projects (a trace can run on along clutter
                        // continuing the tube until it leaves the image).
                        let chosen = Configuration {
                            length_mm: q.length_mm + target,
                            ..*q
                        };
                        let end = self
                            .rig
                            .cam_from_base(side)
                            .ok()
                            .and_then(|pose| self.tip_geometry(&chosen, side, &pose))
                            .map(|(t, ..)| t);
                        if end.is_some() {
                            measures[side].edges =
                                Self::view_edges(&lines[side], measures[side].g90, end, false);
                        }
                    }
                }
            }
        }
        measures
            .iter()
            .zip(&before)
            .any(|(m, b)| m.tip != b.0 || m.tip_near != b.1)
    }

    /// The view that carries the fit alone, if one does: the other has under
    /// [`CARRYING_SHARE`] of its edges, or the other's end is lost and its edges
    /// are fewer.
    fn carrying_view(&self, measures: &[ViewMeasure]) -> Option<usize> {
        let n = [measures[0].edges.len(), measures[1].edges.len()];
        let (big, small) = if n[0] >= n[1] { (0, 1) } else { (1, 0) };
        let few = (n[small] as f64) < CARRYING_SHARE * n[big] as f64;
        let lost_end = measures[big].tip.is_some() && measures[small].tip.is_none();
        (few || lost_end).then_some(big)
    }

    /// How far the tip of `q` lies off the base axis along view `side`'s optical
    /// axis (mm; + away from the camera; the axis's own component left out, so
    /// that a bend and its mirror get opposite signs).
    fn depth_from_base_mm(&self, q: &Configuration, side: usize) -> f64 {
        self.rig.cam_from_base(side).map_or(0.0, |pose| {
            let view = pose.r.transpose() * Vector3::z();
            let tip = arc_point(q, q.length_mm);
            tip.x * view.x + tip.y * view.y
        })
    }

    /// `q` with its bend mirrored through the image plane of view `side` (the
    /// plane through the base axis across that camera's view direction): the tip
    /// as far behind that plane as it was in front.
    fn mirrored(&self, q: &Configuration, side: usize) -> Option<Configuration> {
        let pose = self.rig.cam_from_base(side).ok()?;
        // The camera's optical axis in the base frame, in the base's xy-plane.
        let view = pose.r.transpose() * Vector3::z();
        if view.x.hypot(view.y) < 0.1 {
            return None;
        }
        let phi_view = view.y.atan2(view.x);
        let phi =
            (2.0 * phi_view + std::f64::consts::PI - q.phi_rad).rem_euclid(std::f64::consts::TAU);
        let m = Configuration { phi_rad: phi, ..*q };
        // A bend across the view (or hardly a bend) mirrors onto itself: no second
        // answer to fear.
        let apart = (arc_point(&m, m.length_mm) - arc_point(q, q.length_mm)).norm();
        (apart > MIRROR_APART_MM).then_some(m)
    }

    /// √ weight of an end found at `px` in view `side`: its gradient along the
    /// projected axis of `q`, over the view's edge gradient `g90`, squared and
    /// clamped as an edge's.
    fn tip_strength(
        &self,
        view: (&[u8], usize, usize),
        q: &Configuration,
        side: usize,
        px: Vector2<f64>,
        g90: f64,
    ) -> f64 {
        let g = self.grey_view(view);
        let dir = self
            .rig
            .cam_from_base(side)
            .ok()
            .and_then(|pose| self.tip_geometry(q, side, &pose))
            .map(|(_, dir, ..)| dir);
        match dir.and_then(|d| end_gradient(&g, px, d)) {
            Some(grad) => (grad / g90.max(1e-9))
                .powi(2)
                .clamp(EDGE_WEIGHT_FLOOR, 1.0)
                .sqrt(),
            None => 1.0,
        }
    }

    /// Along-axis distance (px) between the far and near rims of the end face in view
    /// `side`, when that camera sees the face from its front; `None` when it does not.
    fn face_rim_gap_px(&self, q: &Configuration, side: usize) -> Option<f64> {
        let pose = self.rig.cam_from_base(side).ok()?;
        let tipf = arc_frame(q, q.length_mm);
        let cam_centre = pose.inverse().t_mm;
        if tipf.tangent.dot(&(cam_centre - tipf.point_mm)) <= 0.0 {
            return None;
        }
        let (_, _, beyond, before) = self.tip_geometry(q, side, &pose)?;
        Some(beyond + before)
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

    /// The end of the tube searched along the projected axis of a fitted arc.
    fn end_along_model(
        &self,
        img: &GreyView,
        side: usize,
        q: &Configuration,
        width_px: f64,
        bg: f64,
    ) -> Vec<Vector2<f64>> {
        let Ok(pose) = self.rig.cam_from_base(side) else {
            return Vec::new();
        };
        let cam = self.rig.camera(side);
        let r = self.model.robot().outer_radius_mm;
        let s_from = (q.length_mm - END_SEARCH_FROM_RADII * r).max(0.5 * q.length_mm);
        let (Some(from), Some(end)) = (
            cam.project(&pose.apply(&arc_point(q, s_from))),
            cam.project(&pose.apply(&arc_point(q, q.length_mm))),
        ) else {
            return Vec::new();
        };
        let Some(along) = (end - from).try_normalize(1e-9) else {
            return Vec::new();
        };
        let reach = (end - from).norm() + END_SEARCH_REACH_WIDTHS * width_px;
        end_candidates(img, from, along, width_px, bg, 0.3 * width_px, reach)
    }

    /// The change of length (mm) that would put the predicted end of view `side` on
    /// `measured`, to first order.
    fn implied_length_change(
        &self,
        q: &Configuration,
        side: usize,
        measured: &Vector2<f64>,
        near: bool,
    ) -> Option<f64> {
        const DL: f64 = 0.5;
        let r0 = self.tip_residual_px(q, side, measured, near)?;
        let r1 = self.tip_residual_px(
            &Configuration {
                length_mm: q.length_mm + DL,
                ..*q
            },
            side,
            measured,
            near,
        )?;
        let j = (r1 - r0) / DL;
        (j.abs() > 0.05).then(|| -r0 / j)
    }

    /// The fit's inputs from both traced centrelines.
    fn measure(lines: &[Centreline]) -> Vec<ViewMeasure> {
        lines
            .iter()
            .map(|c| {
                let mut g: Vec<f64> = c
                    .edges
                    .iter()
                    .flat_map(|e| [e[0].gradient, e[1].gradient])
                    .filter(|g| *g > 0.0)
                    .collect();
                g.sort_by(f64::total_cmp);
                let g90 = g
                    .get((g.len() as f64 * 0.9) as usize)
                    .copied()
                    .unwrap_or(1.0)
                    .max(1e-9);
                ViewMeasure {
                    edges: Self::view_edges(c, g90, c.tip, false),
                    tip: c.tip,
                    tip_near: false,
                    tip_sw: 1.0,
                    g90,
                }
            })
            .collect()
    }

    /// A view's weighted edges for the fit: of the stations up to the end `tip` (the
    /// one nearest it, among the one-edge stations traced beyond the last paired one
    /// too when `beyond`: a trace can run on along clutter continuing the tube past
    /// its end, or along the tube where a limb is lost) and not within
    /// [`TIP_EXCLUSION_WIDTHS`] of it (the end's outline is not the body's
    /// silhouette), without stations of odd width.
    fn view_edges(
        c: &Centreline,
        g90: f64,
        tip: Option<Vector2<f64>>,
        beyond: bool,
    ) -> Vec<(Vector2<f64>, f64, f64)> {
        let extra = if beyond { c.beyond.len() } else { 0 };
        // The stations: the traced ones, then (with `beyond`) those kept aside.
        let stations = || {
            c.points
                .iter()
                .zip(&c.edges)
                .chain(c.beyond.iter().take(extra).map(|b| (&b.0, &b.1)))
        };
        let widths: Vec<f64> = c
            .widths_px
            .iter()
            .copied()
            .chain(c.beyond.iter().take(extra).map(|b| b.2))
            .collect();
        let w = c.widths_px.iter().rev().take(5).sum::<f64>() / c.widths_px.len().min(5) as f64;
        let last = tip
            .and_then(|t| {
                stations()
                    .enumerate()
                    .min_by(|a, b| (a.1 .0 - t).norm().total_cmp(&(b.1 .0 - t).norm()))
                    .map(|(k, _)| k)
            })
            .unwrap_or(usize::MAX);
        let odd = odd_width_stations(&widths);
        stations()
            .zip(&odd)
            .enumerate()
            .filter(|(k, ((p, _), odd))| {
                !**odd
                    && *k <= last
                    && tip.is_none_or(|t| (*p - t).norm() > TIP_EXCLUSION_WIDTHS * w)
            })
            .flat_map(|(_, ((_, e), _))| {
                e.iter()
                    .filter(|x| x.gradient > 0.0)
                    .map(|x| {
                        (
                            x.px,
                            x.side,
                            (x.gradient / g90)
                                .powi(2)
                                .clamp(EDGE_WEIGHT_FLOOR, 1.0)
                                .sqrt(),
                        )
                    })
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// Diagnostic: trace both views and report, per view, the RMS edge residual (px) and
    /// the tip residual (px) of a given configuration — for checking a rig or a known pose.
    pub fn diagnose(
        &self,
        left: (&[u8], usize, usize),
        right: (&[u8], usize, usize),
        q: &Configuration,
    ) -> Option<[(f64, Option<f64>, usize); 2]> {
        let lines = self.trace_pair(left, right).ok()?;
        let measures = Self::measure(&lines);
        let mut out = [(0.0, None, 0); 2];
        for side in 0..2 {
            let only: Vec<ViewMeasure> = (0..2)
                .map(|k| ViewMeasure {
                    edges: if k == side {
                        measures[k].edges.clone()
                    } else {
                        Vec::new()
                    },
                    tip: None,
                    tip_near: false,
                    tip_sw: 1.0,
                    g90: measures[k].g90,
                })
                .collect();
            let mut r = Vec::new();
            self.residuals(
                &Vector3::new(
                    q.theta_rad * q.phi_rad.cos(),
                    q.theta_rad * q.phi_rad.sin(),
                    q.length_mm,
                ),
                &only,
                &mut r,
            );
            let rms = (r.iter().map(|v| v * v).sum::<f64>() / r.len().max(1) as f64).sqrt();
            out[side] = (
                rms,
                measures[side]
                    .tip
                    .and_then(|t| self.tip_residual_px(q, side, &t, false)),
                r.len(),
            );
        }
        Some(out)
    }

    /// [`Self::tip_residual_pose`] through the rig's own pose of view `side`.
    fn tip_residual_px(
        &self,
        q: &Configuration,
        side: usize,
        measured: &Vector2<f64>,
        near: bool,
    ) -> Option<f64> {
        let pose = self.rig.cam_from_base(side).ok()?;
        self.tip_residual_pose(q, side, &pose, measured, near)
    }

    /// Projected tip centre, the projected axis direction there (unit) and how far
    /// (px) the end face's rim reaches beyond the centre along it and before it (the
    /// two differ under perspective: the rim's nearer half is imaged larger).
    fn tip_geometry(
        &self,
        q: &Configuration,
        side: usize,
        pose: &Pose,
    ) -> Option<(Vector2<f64>, Vector2<f64>, f64, f64)> {
        let cam = self.rig.camera(side);
        let tipf = arc_frame(q, q.length_mm);
        let tip_px = cam.project(&pose.apply(&tipf.point_mm))?;
        let before = cam.project(&pose.apply(&arc_point(
            q,
            q.length_mm * (1.0 - 1.0 / MODEL_SAMPLES as f64),
        )))?;
        let dir = (tip_px - before).try_normalize(1e-12)?;
        let r_mm = self.model.robot().outer_radius_mm;
        let (mut beyond, mut before) = (0.0f64, 0.0f64);
        for k in 0..RIM_SAMPLES {
            let a = k as f64 / RIM_SAMPLES as f64 * std::f64::consts::TAU;
            let rim = tipf.point_mm + (tipf.normal * a.cos() + tipf.binormal * a.sin()) * r_mm;
            if let Some(px) = cam.project(&pose.apply(&rim)) {
                let d = (px - tip_px).dot(&dir);
                beyond = beyond.max(d);
                before = before.max(-d);
            }
        }
        Some((tip_px, dir, beyond, before))
    }

    /// Measured minus predicted end along the projected tip direction (px): the far
    /// rim (where the outline ends, whether the face is seen face-on, edge-on or from
    /// behind) or, for `near`, the near rim of a face seen from the front.
    fn tip_residual_pose(
        &self,
        q: &Configuration,
        side: usize,
        pose: &Pose,
        measured: &Vector2<f64>,
        near: bool,
    ) -> Option<f64> {
        let (tip_px, dir, beyond, before) = self.tip_geometry(q, side, pose)?;
        let predicted = if near {
            tip_px - dir * before
        } else {
            tip_px + dir * beyond
        };
        Some((measured - predicted).dot(&dir))
    }

    /// Robust Gauss–Newton (IRLS with Huber weights) over the curvature vector and
    /// length. Returns the configuration, robust RMS (px), covariance of (θ, ϕ, Lc)
    /// and the number of residuals.
    fn refine(&self, q0: Configuration, measures: &[ViewMeasure]) -> Option<Refined> {
        let mut x = Vector3::new(
            q0.theta_rad * q0.phi_rad.cos(),
            q0.theta_rad * q0.phi_rad.sin(),
            q0.length_mm,
        );
        let mut r = Vec::new();
        let mut rp = Vec::new();
        let steps = [1e-6, 1e-6, 1e-4];
        let mut jtj = Matrix3::zeros();
        let mut rms = f64::MAX;
        let mut jac: Vec<Vector3<f64>> = Vec::new();
        for it in 0..GN_ITERATIONS {
            if !self.residuals(&x, measures, &mut r) || r.len() < 6 {
                return None;
            }
            let w: Vec<f64> = r.iter().map(|v| robust_weight(*v)).collect();
            // The Jacobian (forward differences, three more evaluations) is fresh for
            // the first steps and every third after: near the solution the residuals
            // are close to linear and a held Jacobian converges as well, for a
            // quarter of the cost per step.
            if it < FRESH_JACOBIAN_STEPS || it % 3 == 0 || jac.len() != r.len() {
                jac = vec![Vector3::zeros(); r.len()];
                for k in 0..3 {
                    let mut xp = x;
                    xp[k] += steps[k];
                    if !self.residuals(&xp, measures, &mut rp) || rp.len() != r.len() {
                        return None;
                    }
                    for i in 0..r.len() {
                        jac[i][k] = (rp[i] - r[i]) / steps[k];
                    }
                }
            }
            jtj = Matrix3::zeros();
            let mut jtr = Vector3::zeros();
            for i in 0..r.len() {
                jtj += jac[i] * jac[i].transpose() * w[i];
                jtr += jac[i] * (r[i] * w[i]);
            }
            let damped = jtj + Matrix3::from_diagonal(&jtj.diagonal().map(|d| d * 1e-6 + 1e-12));
            let delta = damped.try_inverse()? * jtr;
            x -= delta;
            rms = (r.iter().zip(&w).map(|(v, w)| v * v * w).sum::<f64>() / r.len() as f64).sqrt();
            if delta[0].abs() < GN_STOP.0
                && delta[1].abs() < GN_STOP.0
                && delta[2].abs() < GN_STOP.1
            {
                break;
            }
        }
        if !self.residuals(&x, measures, &mut r) {
            return None;
        }
        let n = r.len();
        let w: Vec<f64> = r.iter().map(|v| robust_weight(*v)).collect();
        let s2 = r.iter().zip(&w).map(|(v, w)| v * v * w).sum::<f64>() / (n as f64 - 3.0).max(1.0);
        rms = rms.min((s2 * (n as f64 - 3.0).max(1.0) / n as f64).sqrt());
        let inv = jtj.try_inverse()?;
        let cov_x = inv * s2;
        // Systematic: the scatter of thousands of edges averages away, a bias common
        // to one view's edges (what shading leaves of the outline: inwards, or to one
        // side) or to its tip does not. Each such pattern of size EDGE_BIAS_PX moves
        // the solution by (JᵀWJ)⁻¹ JᵀW Δr; their spreads add.
        if jac.len() != n {
            return None;
        }
        let mut sys = Matrix3::zeros();
        let mut at = 0;
        for m in measures {
            let (mut inwards, mut sideways) = (Vector3::zeros(), Vector3::zeros());
            for (k, (_, side_sign, sw)) in m.edges.iter().enumerate() {
                let i = at + k;
                let towards_axis = if *side_sign < 0.0 { 1.0 } else { -1.0 };
                inwards += jac[i] * (w[i] * towards_axis * sw * EDGE_BIAS_PX);
                sideways += jac[i] * (w[i] * sw * EDGE_BIAS_PX);
            }
            at += m.edges.len();
            // A shading bias moves an end by b σ²/a: the dimmer the end, the further
            // (in px, 1/tip_sw times an edge's), though it counts for less.
            let tip = m.tip.map(|_| {
                at += 1;
                jac[at - 1] * (w[at - 1] * TIP_WEIGHT.sqrt() * EDGE_BIAS_PX)
            });
            for g in [Some(inwards), Some(sideways), tip].into_iter().flatten() {
                let dx = inv * g;
                sys += dx * dx.transpose();
            }
        }
        let q = from_params(&x);
        // (θ, ϕ, Lc) from (kx, ky, Lc): θ = |k|, ϕ = atan2(ky, kx).
        let th = q.theta_rad.max(1e-9);
        let t = Matrix3::new(
            x[0] / th,
            x[1] / th,
            0.0,
            -x[1] / (th * th),
            x[0] / (th * th),
            0.0,
            0.0,
            0.0,
            1.0,
        );
        Some((
            q,
            rms,
            t * cov_x * t.transpose(),
            n,
            t * sys * t.transpose(),
        ))
    }
}

/// Stations whose width departs from the running median of their neighbours' (a
/// tube's width changes slowly): clutter touching the tube, or a limb lost against a
/// background as bright as itself, put one of their edges elsewhere.
fn odd_width_stations(widths: &[f64]) -> Vec<bool> {
    let n = widths.len();
    let mut window: Vec<f64> = Vec::with_capacity(2 * ODD_WIDTH_WINDOW + 1);
    (0..n)
        .map(|i| {
            window.clear();
            window.extend_from_slice(
                &widths[i.saturating_sub(ODD_WIDTH_WINDOW)..(i + ODD_WIDTH_WINDOW + 1).min(n)],
            );
            window.sort_by(f64::total_cmp);
            let med = window[window.len() / 2];
            (widths[i] - med).abs() > ODD_WIDTH_PX.max(ODD_WIDTH_FRACTION * med)
        })
        .collect()
}

/// Huber cost of one residual.
fn huber_cost(r: f64) -> f64 {
    if r.abs() <= HUBER_PX {
        0.5 * r * r
    } else {
        HUBER_PX * (r.abs() - 0.5 * HUBER_PX)
    }
}

/// IRLS weight of the Huber loss.
fn robust_weight(r: f64) -> f64 {
    if r.abs() <= HUBER_PX {
        1.0
    } else {
        HUBER_PX / r.abs()
    }
}

fn from_params(x: &Vector3<f64>) -> Configuration {
    let theta = x[0].hypot(x[1]);
    let phi = if theta > 0.0 {
        x[1].atan2(x[0]).rem_euclid(std::f64::consts::TAU)
    } else {
        0.0
    };
    Configuration {
        theta_rad: theta,
        phi_rad: phi,
        length_mm: x[2],
    }
}

/// Signed distance from `p` to a polyline (positive on its left), searching near
/// `hint` (the segment of the previous, neighbouring point) and updating it; points
/// come ordered along the curve, so the search stays local — and widens while the
/// nearest segment is at its edge (after a gap in the points, a fixed window would
/// measure them against a segment behind them).
fn signed_distance_hint(poly: &[Vector2<f64>], p: &Vector2<f64>, hint: &mut usize) -> f64 {
    const BACK: usize = 1;
    const AHEAD: usize = 3;
    let n = poly.len().saturating_sub(1);
    let seg = |j: usize| -> Option<(f64, f64)> {
        let (a, b) = (poly[j], poly[j + 1]);
        let d = b - a;
        let l2 = d.norm_squared();
        if l2 < 1e-18 {
            return None;
        }
        let t = ((p - a).dot(&d) / l2).clamp(0.0, 1.0);
        let v = p - (a + d * t);
        let dist = v.norm();
        let sign = if d.x * v.y - d.y * v.x >= 0.0 {
            1.0
        } else {
            -1.0
        };
        Some((dist, sign * dist))
    };
    let (mut lo, mut hi) = if *hint == 0 {
        (0, n)
    } else {
        (hint.saturating_sub(BACK), (*hint + AHEAD).min(n))
    };
    let mut best = (f64::MAX, 0.0, *hint);
    let consider = |j: usize, best: &mut (f64, f64, usize)| {
        if let Some((dist, signed)) = seg(j) {
            if dist < best.0 {
                *best = (dist, signed, j);
            }
        }
    };
    for j in lo..hi {
        consider(j, &mut best);
    }
    // The nearest segment at the window's edge: the point may lie beyond it (after
    // a gap in the edges); widen the window that way while it gets nearer.
    while best.2 + 1 == hi && hi < n {
        let before = best.0;
        consider(hi, &mut best);
        hi += 1;
        if best.0 >= before {
            break;
        }
    }
    while best.2 == lo && lo > 0 {
        let before = best.0;
        lo -= 1;
        consider(lo, &mut best);
        if best.0 >= before {
            break;
        }
    }
    *hint = best.2.max(1);
    best.1
}

fn timed(mut e: Estimate, t0: Instant) -> Estimate {
    e.timings.total_us = t0.elapsed().as_secs_f64() * 1e6;
    e
}
