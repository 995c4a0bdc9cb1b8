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
/// Twice: the ends of each frame are chosen by a fit through the guessed base, and
/// a guess millimetres off can make the wrong candidate look right (a clutter bar
/// continuing a tip); the second pass chooses them again through the first result.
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
    let first = solve::register_once(rig, robot, rest, bent, rest_length, options)?;
    let mut refined = rig.clone();
    refined.left_from_base = Some(first.left_from_base);
    let reg = solve::register_once(&refined, robot, rest, bent, rest_length, options)?;
    // A frame that does not fit its recordings is no frame: say so rather than
    // write it. On the twin's looks registered frames fit to an RMS of 0.04–2.1 px
    // (clutter's outliers included; the median miss is 0.02–0.15 px) and a wrong
    // minimum 43 mm along the axis to 8.7 px: its edges fit, its tips do not.
    let worst = reg
        .bent
        .iter()
        .map(|b| (format!("bent (tendon {})", b.tendon), b.rms_px))
        .chain([("rest".to_string(), reg.rest_rms_px)])
        .max_by(|a, b| a.1.total_cmp(&b.1));
    if let Some((what, rms)) = worst.filter(|w| !(w.1 <= MAX_RMS_PX)) {
        return Err(RegisterError::Input(format!(
            "the registered frame does not fit the {what} recording (RMS {rms:.2} px, at most {MAX_RMS_PX} expected): start from a closer guess (--guess-base-mm, --guess-axis)"
        )));
    }
    Ok(reg)
}

/// A registered frame fits every recording to this RMS residual (px).
const MAX_RMS_PX: f64 = 4.0;
