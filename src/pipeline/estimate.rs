//! What one stereo frame yields: a status, and for a measured frame the shape, its
//! uncertainty and the tensions it implies.

use super::check::ImageCheck;
use super::covariance::tension_sd_n;
use super::refine::Refinement;
use crate::model::{Configuration, LoadModel, SlackRule};
use nalgebra::Vector2;
use serde::Serialize;
use std::time::Duration;

/// Below this θ the bending plane ϕ is reported as undefined.
pub const PHI_UNDEFINED_BELOW_DEG: f64 = 1.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Ok,
    NoCatheter,
    BaseNotInView,
    /// Neither view shows the tube's end, or the one that does shows it faint (the
    /// tube just before it barely above the ground): where the tube stops, and so
    /// its length, the images do not say. A frame measured and then flagged so keeps
    /// its shape in `rejected`.
    TipNotVisible,
    FitFailed,
    UnreadableImage,
    MissingImage,
    SizeMismatch,
    Unreachable,
    /// One view carries the fit and the bend mirrored through its image plane fits
    /// about as well: which of the two it is, the images do not say.
    Ambiguous,
    /// The catheter was found, but over half a tube width from where the rig's base
    /// frame projects: the fit's fixed base is wrong, so are its numbers (register
    /// the base).
    BaseOff,
    /// The fit disagrees with the images (edges missing along the fitted body, or
    /// more tube past its end) or, in a recording or live source, with the previous
    /// frames (a move faster than the catheter can make, still there when measured
    /// again from the previous shape). The shape stays in `rejected`.
    Inconsistent,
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
            Status::BaseOff => "base_off",
            Status::Inconsistent => "inconsistent",
        }
    }
}

/// Per-stage latencies of one frame (µs).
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
    /// Whether each view's end was read as the near rim of a face seen from its
    /// front (the body–face boundary) rather than the far rim where the outline ends.
    pub tip_near: [bool; 2],
    /// Whether each view's end was faint: the tube just before it barely above the
    /// ground past it, so the end may lie as far on as the rim's reach, which its
    /// SD allows for.
    pub tip_faint: [bool; 2],
    /// Edges of each view's end-face rim in the final fit: where a bend turns the
    /// end towards the cameras, its outline places the end across the axis too.
    pub rim_edges: [usize; 2],
    /// Distance (px) from the base's projection to the catheter traced in each view:
    /// well under a tube width with a registered base; `None` where nothing was
    /// traced.
    pub base_offset_px: Option<[f64; 2]>,
    /// For a frame measured and then flagged (see [`Status::BaseOff`]): the shape
    /// the fit gave, for diagnosis only (JSONL); the frame's numbers stay empty.
    pub rejected: Option<RejectedShape>,
    /// The fitted shape checked against both images (see [`Status::Inconsistent`]).
    pub image_check: Option<ImageCheck>,
    /// Per view, how far (px) the edges lie inside the fitted silhouette on average
    /// (negative: outside): light pulling on the outline, or a tube whose radius is
    /// not robot.yaml's. Kept on flagged frames, for diagnosis.
    pub edges_inward_px: [Option<f64>; 2],
    /// Image centrelines (px), for overlays.
    #[serde(skip)]
    pub centrelines: [Vec<Vector2<f64>>; 2],
    pub timings: Timings,
}

/// The numbers of a frame that was measured and then flagged.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RejectedShape {
    pub theta_deg: Option<f64>,
    pub phi_deg: Option<f64>,
    pub length_mm: Option<f64>,
    pub rms_px: Option<f64>,
}

/// What a measured frame's estimate is built from besides the fit itself.
pub(crate) struct MeasuredFrame {
    pub refinement: Refinement,
    pub tip_seen: [bool; 2],
    pub tip_near: [bool; 2],
    pub tip_faint: [bool; 2],
    pub rim_edges: [usize; 2],
    pub triangulated: usize,
    pub rms_3d_mm: Option<f64>,
    pub centrelines: [Vec<Vector2<f64>>; 2],
}

/// Elapsed times at the ends of the segment, stereo and fit stages.
pub(crate) struct StageMarks {
    pub segment: Duration,
    pub stereo: Duration,
    pub fit: Duration,
}

impl Estimate {
    /// The fitted shape, where θ, ϕ and Lc are all reported.
    pub fn configuration(&self) -> Option<Configuration> {
        match (self.theta_deg, self.phi_deg, self.length_mm) {
            (Some(th), Some(ph), Some(l)) => Some(Configuration::from_degrees(th, ph, l)),
            _ => None,
        }
    }

    /// A frame without a shape: every number `None`, the reason in `status`.
    pub fn without_shape(status: Status) -> Self {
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
            tip_near: [false, false],
            tip_faint: [false, false],
            rim_edges: [0, 0],
            base_offset_px: None,
            rejected: None,
            image_check: None,
            edges_inward_px: [None; 2],
            centrelines: [Vec::new(), Vec::new()],
            timings: Timings::default(),
        }
    }

    /// A measured frame given `status` instead of `ok`: its numbers move to
    /// `rejected` (for diagnosis), the row keeps its centrelines and timings.
    pub(crate) fn flagged(self, status: Status) -> Estimate {
        Estimate {
            rejected: Some(RejectedShape {
                theta_deg: self.theta_deg,
                phi_deg: self.phi_deg,
                length_mm: self.length_mm,
                rms_px: self.rms_px,
            }),
            base_offset_px: self.base_offset_px,
            image_check: self.image_check,
            edges_inward_px: self.edges_inward_px,
            tip_seen: self.tip_seen,
            tip_near: self.tip_near,
            tip_faint: self.tip_faint,
            centrelines: self.centrelines,
            timings: self.timings,
            ..Estimate::without_shape(status)
        }
    }

    /// [`Self::without_shape`] that keeps the traced centrelines for overlays.
    pub(crate) fn traced(status: Status, centrelines: [Vec<Vector2<f64>>; 2]) -> Self {
        Estimate {
            centrelines,
            ..Self::without_shape(status)
        }
    }

    /// The estimate of a measured frame: shape, SDs and the tensions the load model
    /// gives for it (with their SDs through its Jacobian), or `unreachable` when the
    /// model has no tensions for that shape.
    pub(crate) fn measured(model: &LoadModel, frame: MeasuredFrame) -> Estimate {
        let fit = &frame.refinement;
        let q = fit.configuration;
        let Ok(tensions) = model.tensions(&q) else {
            return Estimate::traced(Status::Unreachable, frame.centrelines);
        };
        let cov = fit.covariance();
        let sd = tension_sd_n(model, &q, &cov, tensions.len());
        let phi_deg = (q.theta_deg() >= PHI_UNDEFINED_BELOW_DEG).then(|| q.phi_deg());
        Estimate {
            status: Status::Ok,
            theta_deg: Some(q.theta_deg()),
            phi_deg,
            length_mm: Some(q.length_mm),
            slack: Some(tensions.iter().map(|t| *t < 0.0).collect()),
            tensions_n: Some(tensions),
            tension_sd_n: Some(sd),
            no_slack_tensions_n: model
                .no_slack(q.theta_rad, q.phi_rad, SlackRule::WorstCase)
                .ok()
                .map(|n| n.tensions_n),
            theta_sd_deg: Some(cov[(0, 0)].max(0.0).sqrt().to_degrees()),
            phi_sd_deg: phi_deg.map(|_| cov[(1, 1)].max(0.0).sqrt().to_degrees()),
            length_sd_mm: Some(cov[(2, 2)].max(0.0).sqrt()),
            rms_px: Some(fit.rms_px),
            rms_3d_mm: frame.rms_3d_mm,
            points_used: fit.residuals,
            triangulated: frame.triangulated,
            tip_seen: frame.tip_seen,
            tip_near: frame.tip_near,
            tip_faint: frame.tip_faint,
            rim_edges: frame.rim_edges,
            base_offset_px: None,
            rejected: None,
            image_check: None,
            edges_inward_px: fit.edges_inward_px,
            centrelines: frame.centrelines,
            timings: Timings::default(),
        }
    }

    /// Stamps the stage latencies; `total` is the time until now.
    pub(crate) fn with_timings(mut self, marks: &StageMarks, total: Duration) -> Estimate {
        let us = |d: Duration| d.as_secs_f64() * 1e6;
        self.timings = Timings {
            segment_us: us(marks.segment),
            stereo_us: us(marks.stereo - marks.segment),
            fit_us: us(marks.fit - marks.stereo),
            model_us: us(total - marks.fit),
            total_us: us(total),
        };
        self
    }

    /// Stamps only the total latency (a frame that stopped early).
    pub(crate) fn with_total(mut self, total: Duration) -> Estimate {
        self.timings.total_us = total.as_secs_f64() * 1e6;
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Configuration, Robot};
    use nalgebra::Matrix3;

    fn refinement(q: Configuration, sd: [f64; 3]) -> Refinement {
        Refinement {
            configuration: q,
            rms_px: 0.2,
            scatter: Matrix3::from_diagonal(&sd.map(|s| s * s / 2.0).into()),
            residuals: 500,
            systematic: Matrix3::from_diagonal(&sd.map(|s| s * s / 2.0).into()),
            edges_inward_px: [None; 2],
            outline: crate::pipeline::refine::Outline::AsTraced,
        }
    }

    #[test]
    fn a_measured_frame_carries_the_models_tensions_and_its_sds() {
        let model = LoadModel::new(Robot::paper(4));
        let q = Configuration::from_degrees(40.0, 30.0, 158.0);
        let frame = MeasuredFrame {
            refinement: refinement(q, [0.01, 0.02, 0.3]),
            tip_seen: [true, false],
            tip_near: [false, false],
            tip_faint: [false, false],
            rim_edges: [0, 0],
            triangulated: 80,
            rms_3d_mm: Some(0.1),
            centrelines: [Vec::new(), Vec::new()],
        };
        let e = Estimate::measured(&model, frame);
        assert_eq!(e.status, Status::Ok);
        assert_eq!(
            e.tensions_n.as_deref(),
            Some(&model.tensions(&q).unwrap()[..])
        );
        // SDs are the covariance's diagonal (scatter + systematic) in degrees / mm.
        assert!((e.theta_sd_deg.unwrap() - 0.01f64.to_degrees()).abs() < 1e-12);
        assert!((e.phi_sd_deg.unwrap() - 0.02f64.to_degrees()).abs() < 1e-12);
        assert!((e.length_sd_mm.unwrap() - 0.3).abs() < 1e-12);
        assert_eq!(e.points_used, 500);
    }

    #[test]
    fn phi_is_undefined_for_a_nearly_straight_catheter() {
        let model = LoadModel::new(Robot::paper(4));
        let q = Configuration::from_degrees(0.5, 30.0, 160.0);
        let frame = MeasuredFrame {
            refinement: refinement(q, [0.01, 0.02, 0.3]),
            tip_seen: [true, true],
            tip_near: [false, false],
            tip_faint: [false, false],
            rim_edges: [9, 0],
            triangulated: 80,
            rms_3d_mm: None,
            centrelines: [Vec::new(), Vec::new()],
        };
        let e = Estimate::measured(&model, frame);
        assert_eq!(e.phi_deg, None);
        assert_eq!(e.phi_sd_deg, None);
    }
}
