//! Registration of the catheter's base frame in a calibrated rig, from recordings a
//! user can make: the catheter at rest (straight) and bent towards a tendon by pulling
//! it alone — one or more such recordings. All are fitted at once with the pipeline's
//! image model: the base pose (6 DoF), the rest length and each bent shape (θ, Lc,
//! with ϕ that of the pulled tendon) minimise the silhouette-edge and tip residuals
//! of every frame in both views. The rest recording fixes the axis and, its length
//! held at the robot's `L0` (the base frame is where that unloaded length begins),
//! the base point along it: the tip seen at rest is `L0` from the base, and
//! whatever bias the tip reading has at rest is taken up by the base, not left to
//! every later length. A bend seen sideways (across the cameras' view) fixes the base
//! point along the axis well and the rotation about it poorly (that needs depth); a
//! bend towards or away from the cameras does the opposite — so two recordings,
//! tendon 1 and a tendon a quarter turn away, give the best frame. Needs a rough
//! starting frame (a few mm, a few degrees) to find the tube. With the rest
//! recording alone it measures the base point and the rest axis and keeps the
//! rotation about the axis as guessed. It takes decoded stereo frames from its
//! caller and reads no files.

mod params;
mod report;
mod solve;

pub use report::{BentReport, Registration};

use crate::model::Robot;
use crate::pipeline::PipelineOptions;
use crate::vision::image::StereoFrame;
use crate::vision::Rig;

#[derive(Debug, thiserror::Error)]
pub enum RegisterError {
    #[error("{0}")]
    Input(String),
    #[error("registration: {0}")]
    Solver(#[from] crate::fit::lsq::LsqError),
}

/// The catheter's centreline length at rest during registration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RestLength {
    /// The robot file's `length_mm`: the base lies `L0` behind the tip seen at rest.
    Known,
    /// A free parameter of the fit (the base point along the axis then rests on the
    /// bends' curvature alone).
    Fitted,
}

/// The frames of one recording bent by pulling one tendon (1-based) alone.
pub struct BentFrames<'a> {
    pub frames: &'a [StereoFrame],
    pub tendon: usize,
}

/// Registers the base frame; the rig's current base frame is the starting guess.
///
/// In passes: the ends of each frame are chosen by a fit through the guessed base,
/// and a guess millimetres off can make the wrong candidate look right (a clutter
/// bar continuing a tip); the second pass chooses them again through the first
/// result, and further passes follow while some recording has no frame fitted or
/// a pass still moves the frame ([`MAX_PASSES`]).
///
/// `rest_length`: [`RestLength::Known`] (the robot's `L0`, the default of the CLI)
/// or [`RestLength::Fitted`] when the mount's edge is not where `L0` begins.
/// `options`: as the frames will be processed (the polarity the tube is traced by).
pub fn register_base(
    rig: &Rig,
    robot: &Robot,
    rest: &[StereoFrame],
    bent: &[BentFrames],
    rest_length: RestLength,
    options: PipelineOptions,
) -> Result<Registration, RegisterError> {
    // The guess is only where to start: its own uncertainty, if it was registered
    // before, is not the recordings' to carry.
    let mut guess = rig.clone();
    guess.base_covariance = None;
    let rig = &guess;
    let mut pass = solve::register_once(rig, robot, rest, bent, rest_length, options)?;
    let mut best: Option<solve::Pass> = None;
    for _ in 1..MAX_PASSES {
        let mut refined = rig.clone();
        refined.left_from_base = Some(pass.registration.left_from_base);
        let next = solve::register_once(&refined, robot, rest, bent, rest_length, options)?;
        let last = std::mem::replace(&mut pass, next);
        let settled = Motion::between(
            &last.registration.left_from_base,
            &pass.registration.left_from_base,
        )
        .is_some_and(|m| {
            m.shift_mm < pass.registration.base_point_sd_mm
                && m.turn_deg < pass.registration.axes_sd_deg
        });
        if pass.all_fitted && pass.registration.converged && settled {
            best = None;
            break;
        }
        if best.as_ref().is_none_or(|b| b.rank() <= last.rank()) {
            best = Some(last);
        }
    }
    // Unsettled (a recording keeps losing its tube through every frame tried): the
    // pass that fitted the most frames, which started from the frame that fits the
    // recordings best, rather than wherever the passes stopped.
    if let Some(b) = best.filter(|b| b.rank() > pass.rank()) {
        pass = b;
    }
    let reg = pass.registration;
    if !reg.point_along_axis_measured {
        return Err(RegisterError::Input(
            "no recording's end was read through any pass (the pipeline fitted none of their frames): nothing places the base point along the axis; check the tube is found (`tendonscope process REST` through the rough frame) or start from a closer guess (--guess-base-mm, --guess-axis)".into(),
        ));
    }
    let Some(bad) = misfit(&reg) else {
        return Ok(reg);
    };
    // A frame that does not fit: with bends to spare, the worst-fitting bend (one
    // whose tube the trace lost to clutter drags the others) is left out, and the
    // rest registered again.
    let worst = reg
        .bent
        .iter()
        .max_by(|a, b| a.median_px.total_cmp(&b.median_px));
    if let Some(w) = worst.filter(|_| bent.len() > 1) {
        let others: Vec<BentFrames> = bent
            .iter()
            .enumerate()
            .filter(|(k, _)| *k != w.recording)
            .map(|(_, b)| BentFrames {
                frames: b.frames,
                tendon: b.tendon,
            })
            .collect();
        if let Ok(mut again) = register_base(rig, robot, rest, &others, rest_length, options) {
            for b in again.bent.iter_mut() {
                b.recording += usize::from(b.recording >= w.recording);
            }
            again.left_out.push(format!(
                "the bent (tendon {}) recording: the frame through every recording did not fit the {} recording ({})",
                w.tendon, bad.what, bad.why
            ));
            return Ok(again);
        }
    }
    Err(RegisterError::Input(bad.to_string()))
}

/// Why the registered frame does not fit its recordings, if it does not. A frame
/// that does not fit is no frame: say so rather than write it. On 80 of the twin's
/// looks (eval seeds 603–606, cluttered ones included) the fitted recordings had
/// median misses up to 0.29 px, ends' median misses up to 0.95 px and at most 6 %
/// of edge residuals beyond 4 px; RMS reached 3.7 px from a few clutter edges
/// hundreds of px away, so RMS is reported but not judged. A wrong minimum 43 mm
/// along the axis fits its edges and misses its ends by tens of px.
fn misfit(reg: &Registration) -> Option<Misfit> {
    let recordings = std::iter::once((
        "rest".to_string(),
        reg.rest_median_px,
        reg.rest_tip_median_px,
        reg.rest_edge_outlier_share,
    ))
    .chain(reg.bent.iter().map(|b| {
        (
            format!("bent (tendon {})", b.tendon),
            b.median_px,
            b.tip_median_px,
            b.edge_outlier_share,
        )
    }));
    for (what, median_px, tip_median_px, outliers) in recordings {
        let why = if median_px.is_nan() || median_px > MAX_MEDIAN_PX {
            format!("its residuals' median is {median_px:.2} px, at most {MAX_MEDIAN_PX} expected")
        } else if tip_median_px > MAX_TIP_MEDIAN_PX {
            format!("its ends are missed by {tip_median_px:.1} px (median), at most {MAX_TIP_MEDIAN_PX} expected")
        } else if outliers > MAX_OUTLIER_SHARE {
            format!(
                "{:.0} % of its edges are more than {} px off, at most {:.0} % expected",
                outliers * 100.0,
                report::OUTLIER_PX,
                MAX_OUTLIER_SHARE * 100.0
            )
        } else {
            continue;
        };
        return Some(Misfit { what, why });
    }
    None
}

/// A recording the registered frame does not fit, and how.
struct Misfit {
    what: String,
    why: String,
}

impl std::fmt::Display for Misfit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "the registered frame does not fit the {} recording: {}; start from a closer guess (--guess-base-mm, --guess-axis)",
            self.what, self.why
        )
    }
}

/// The fit check's limits, a few times the largest seen on good frames.
const MAX_MEDIAN_PX: f64 = 1.0;
const MAX_TIP_MEDIAN_PX: f64 = 4.0;
const MAX_OUTLIER_SHARE: f64 = 0.25;

/// How far one frame lies from another: its origin and its rotation.
struct Motion {
    shift_mm: f64,
    turn_deg: f64,
}

impl Motion {
    /// `None` where either frame is not finite.
    fn between(a: &crate::vision::rig::Pose, b: &crate::vision::rig::Pose) -> Option<Motion> {
        let shift_mm = (a.translation.vector - b.translation.vector).norm();
        let turn_deg = (a.rotation.inverse() * b.rotation).angle().to_degrees();
        (shift_mm.is_finite() && turn_deg.is_finite()).then_some(Motion { shift_mm, turn_deg })
    }
}

/// Passes at most: each measures the recordings through the last one's frame. Two
/// when the second fits every recording's frames, converges and lands within its
/// own 1σ (base point and axes) of where it started; more while some are not
/// fitted (a rough guess can lose the tube where it crosses bright clutter, and
/// such frames give only their traced edges), or a pass still moves the frame by
/// more than it is sure of: ends chosen through a frame a few degrees off can hold
/// the solve in a minimum that registering again from its result leaves (tuning
/// seed 10052 look 16: 16.6° about the axis and 1.3 mm off after two passes, 1.8°
/// and 0.5 mm from there).
const MAX_PASSES: usize = 6;
