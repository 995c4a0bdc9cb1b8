//! One registration pass: each recording measured through the current guess, then
//! every frame's residuals minimised at once by the shared solver.

use super::params::{BendParams, Held, Params};
use super::report::{agreement, Registration};
use super::{BentFrames, RegisterError, RestLength};
use crate::fit::lsq::{self, Damping, JacobianRefresh, LsqError, LsqOptions, StepControl};
use crate::model::{Configuration, LoadModel, Robot};
use crate::pipeline::{
    bias_patterns, rim_bias_patterns, EdgeBias, Pipeline, PipelineOptions, ViewMeasure, Width,
};
use crate::vision::image::StereoFrame;
use crate::vision::rig::{Pose, Rig};
use nalgebra::{DMatrix, DVector, Dyn};
use std::f64::consts::{PI, TAU};

const ITERATIONS: usize = 25;
/// The starting θ of a bent recording none of whose frames the pipeline measured
/// through the guessed base (°).
const UNMEASURED_BEND_START_DEG: f64 = 30.0;

pub(super) fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

pub(super) fn median(mut v: Vec<f64>, default: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(default)
}

/// One recording's measurements: what each `ok` frame's fit used — or, where the
/// pipeline measured no frame through the guess, every frame's traced edges and
/// ends — and the pipeline's own shapes of the measured frames.
pub(super) struct Measured {
    pub views: Vec<Vec<ViewMeasure>>,
    shapes: Vec<Configuration>,
}

/// A recording holds one shape, so a frame the pipeline could not fit adds nothing
/// its fitted frames lack, and its traced ends may be what failed the fit (a tip
/// against a bright patch of background read at the patch's far side): it is used
/// only when no frame was fitted.
fn measure(
    pipe: &Pipeline,
    robot: &Robot,
    frames: &[StereoFrame],
    what: &str,
) -> Result<Measured, RegisterError> {
    let mut views = Vec::new();
    let mut shapes = Vec::new();
    let mut unfitted = Vec::new();
    for f in frames {
        let (lv, rv) = (f.left.view(), f.right.view());
        match pipe.process_measured(lv, rv) {
            (e, Some(m)) => {
                shapes.push(Configuration::from_degrees(
                    e.theta_deg.unwrap_or(0.0),
                    e.phi_deg.unwrap_or(0.0),
                    e.length_mm.unwrap_or(robot.length_mm),
                ));
                views.push(m);
            }
            (_, None) => unfitted.push(f),
        }
    }
    if views.is_empty() {
        views = unfitted
            .iter()
            .filter_map(|f| pipe.measure_pair(f.left.view(), f.right.view()))
            .map(|mut frame| {
                frame.iter_mut().for_each(ViewMeasure::drop_tip);
                frame
            })
            .collect();
    }
    if views.is_empty() {
        return Err(RegisterError::Input(format!(
            "the {what} recording has no frame where the catheter is found near the guessed base"
        )));
    }
    Ok(Measured { views, shapes })
}

/// A bent recording as the fit sees it.
pub(super) struct Bend {
    /// Its place among the bent recordings given.
    pub index: usize,
    pub tendon: usize,
    /// The pulled tendon's direction: the bend's ϕ.
    pub phi_rad: f64,
    pub measured: Measured,
    /// The median θ the pipeline measured through the guess.
    theta0_rad: f64,
}

impl Bend {
    pub fn frames(&self) -> usize {
        self.measured.views.len()
    }
}

impl Measured {
    /// No frame read the end in either view. The edges then fix a bend's curvature
    /// and nothing its length: the arc would slide along itself (seen: Lc
    /// 400–2600 mm for a 156 mm bend) and drag the base with it. Such a bend's
    /// length is held at the rest length instead, the longest the backbone is (the
    /// tendons only compress it, MODEL-NOTES: L0 − Lc = ΣT / (E A) ≥ 0), so the
    /// model covers every traced edge.
    fn length_unread(&self) -> bool {
        !self.views.iter().flatten().any(|m| m.tip.is_some())
    }
}

/// The bent recordings as the fit sees them, and those left out: a bend in which
/// the tube is not found at all (it can leave the images, or cross clutter the
/// trace cannot follow) is left out when another bend remains, and said.
fn bends(
    pipe: &Pipeline,
    robot: &Robot,
    bent: &[BentFrames],
) -> Result<(Vec<Bend>, Vec<String>), RegisterError> {
    let mut out = Vec::new();
    let mut left_out = Vec::new();
    for (index, b) in bent.iter().enumerate() {
        let tendon = b.tendon;
        if tendon < 1 || tendon > robot.tendons {
            return Err(RegisterError::Input(format!(
                "the bent tendon must be 1..{}, got {tendon}",
                robot.tendons
            )));
        }
        // Pulling tendon k alone bends the catheter towards it: ϕ = β_k.
        let phi_rad = robot.tendon_angle_rad(tendon - 1);
        let measured = match measure(pipe, robot, b.frames, &format!("bent (tendon {tendon})")) {
            Ok(m) => m,
            Err(e) if bent.len() > 1 => {
                left_out.push(e.to_string());
                continue;
            }
            Err(e) => return Err(e),
        };
        // Where no frame could be measured through the rough guess (a bend the guess
        // puts off the images' edges), the joint fit starts from a typical bend and
        // the traced edges pull it to the real one.
        let theta0_rad = if measured.shapes.is_empty() {
            UNMEASURED_BEND_START_DEG.to_radians()
        } else {
            median(measured.shapes.iter().map(|q| q.theta_rad).collect(), 0.0)
        };
        if theta0_rad < 5f64.to_radians() {
            return Err(RegisterError::Input(format!("the bent recording for tendon {tendon} is bent by only {:.1}°: pull it further (≥ 20° is best)", theta0_rad.to_degrees())));
        }
        out.push(Bend {
            index,
            tendon,
            phi_rad,
            measured,
            theta0_rad,
        });
    }
    if out.is_empty() && !bent.is_empty() {
        return Err(RegisterError::Input(left_out.join("; ")));
    }
    Ok((out, left_out))
}

/// The start: the guess, turned about z so that the first bend lies at its tendon;
/// the rest length held at L0 or started at the measured median; each bend at its
/// measured median θ and Lc.
fn start(robot: &Robot, rest: &Measured, bends: &[Bend], rest_length: RestLength) -> Params {
    let turn0 = bends.first().map_or(0.0, |first| {
        median(
            first
                .measured
                .shapes
                .iter()
                .map(|q| wrap(q.phi_rad - first.phi_rad))
                .collect(),
            0.0,
        )
    });
    let rest_length_mm = match rest_length {
        RestLength::Known => robot.length_mm,
        RestLength::Fitted => median(
            rest.shapes.iter().map(|q| q.length_mm).collect(),
            robot.length_mm,
        ),
    };
    Params {
        rotation: nalgebra::Vector3::new(0.0, 0.0, turn0),
        translation_mm: nalgebra::Vector3::zeros(),
        rest_length_mm,
        bends: bends
            .iter()
            .map(|b| BendParams {
                theta_rad: b.theta0_rad,
                length_mm: if b.measured.length_unread() {
                    rest_length_mm
                } else {
                    median(
                        b.measured.shapes.iter().map(|q| q.length_mm).collect(),
                        robot.length_mm,
                    )
                },
            })
            .collect(),
    }
}

/// Every frame's residuals through the parameters `v`, rest first, then each bend;
/// `ends` receives where each recording's block ends.
fn residuals(
    pipe: &Pipeline,
    guess: &Pose,
    rest: &Measured,
    bends: &[Bend],
    v: &DVector<f64>,
    width: Width,
    all: &mut Vec<f64>,
    ends: &mut Vec<usize>,
) -> bool {
    let p = Params::unpack(v);
    let base = p.base(guess);
    all.clear();
    ends.clear();
    let mut buf = Vec::new();
    let q_rest = Configuration {
        theta_rad: 0.0,
        phi_rad: 0.0,
        length_mm: p.rest_length_mm,
    };
    for m in &rest.views {
        if !pipe.residuals_for_base(&base, &q_rest, m, width, &mut buf) {
            return false;
        }
        all.extend_from_slice(&buf);
    }
    ends.push(all.len());
    for (b, bp) in bends.iter().zip(&p.bends) {
        let q = Configuration {
            theta_rad: bp.theta_rad.abs(),
            phi_rad: b.phi_rad,
            length_mm: bp.length_mm,
        };
        for m in &b.measured.views {
            if !pipe.residuals_for_base(&base, &q, m, width, &mut buf) {
                return false;
            }
            all.extend_from_slice(&buf);
        }
        ends.push(all.len());
    }
    true
}

/// The covariance a bias common to one recording's edges in one view (inwards, or
/// to one side) or to its ends would add, as the pipeline allows for one frame's
/// (`EDGE_BIAS_PX`, `TIP_BIAS_PX`, `RIM_BIAS_PX`): a recording holds one shape under one light, so
/// its frames share the bias, and more frames do not average it away. Zero when the
/// residuals are not laid out as the measurements say.
fn recording_bias(
    inv: &DMatrix<f64>,
    report: &lsq::LsqReport<Dyn>,
    rest: &Measured,
    bends: &[Bend],
    ends: &[usize],
) -> DMatrix<f64> {
    let np = inv.nrows();
    let mut sys = DMatrix::zeros(np, np);
    let recordings = std::iter::once(rest).chain(bends.iter().map(|b| &b.measured));
    let mut at = 0;
    for (recording, end) in recordings.zip(ends) {
        // Per view: the edges' and end's three kinds, then the rim's three.
        let mut g = [[(); 6]; 2].map(|v| v.map(|_| DVector::zeros(np)));
        for frame in &recording.views {
            let mut add = |view: usize, kind: usize, p: &[(usize, f64)]| {
                for (i, c) in p {
                    let (Some(j), Some(w)) = (report.jacobian.get(*i), report.weights.get(*i))
                    else {
                        return false;
                    };
                    g[view][kind] += j * (w * c);
                }
                true
            };
            for (view, m) in frame.iter().enumerate().take(2) {
                let (patterns, next) = bias_patterns(m, 0.0, at, EdgeBias::Common);
                at = next;
                for (kind, p) in patterns.all().into_iter().enumerate() {
                    if !add(view, kind, p) {
                        return DMatrix::zeros(np, np);
                    }
                }
            }
            // The rims' edges follow both views' edges and ends.
            for (view, m) in frame.iter().enumerate().take(2) {
                let (patterns, next) = rim_bias_patterns(m, at);
                at = next;
                for (kind, p) in patterns.iter().enumerate() {
                    if !add(view, 3 + kind, p) {
                        return DMatrix::zeros(np, np);
                    }
                }
            }
        }
        if at != *end {
            return DMatrix::zeros(np, np);
        }
        for gk in g.iter().flatten() {
            let dx = inv * gk;
            sys += &dx * dx.transpose();
        }
    }
    sys
}

/// One pass's registration, and whether every recording had frames the pipeline
/// fitted through the starting frame (else some rest on traced edges alone).
pub(super) struct Pass {
    pub registration: Registration,
    pub all_fitted: bool,
    /// Frames of all recordings the pipeline fitted through the starting frame.
    pub fitted_frames: usize,
}

impl Pass {
    /// How well the pass's starting frame fits the recordings: whether an end
    /// placed the base along the axis, then how many frames were fitted.
    pub fn rank(&self) -> (bool, usize) {
        (
            self.registration.point_along_axis_measured,
            self.fitted_frames,
        )
    }
}

pub(super) fn register_once(
    rig: &Rig,
    robot: &Robot,
    rest: &[StereoFrame],
    bent: &[BentFrames],
    rest_length: RestLength,
    pipeline_options: PipelineOptions,
) -> Result<Pass, RegisterError> {
    let guess = rig
        .left_from_base
        .ok_or_else(|| RegisterError::Input("the rig has no base frame to start from: give a rough one (--guess-base-mm, --guess-axis)".into()))?;
    let pipe = Pipeline::new(rig.clone(), LoadModel::new(robot.clone()), pipeline_options)
        .map_err(|e| RegisterError::Input(e.to_string()))?;
    let rest_m = measure(&pipe, robot, rest, "rest")?;
    let (bends, left_out) = bends(&pipe, robot, bent)?;
    let x0 = start(robot, &rest_m, &bends, rest_length).pack();
    let (steps, stop) = (Params::steps(bends.len()), Params::stop(bends.len()));
    let bend_lengths: Vec<bool> = bends.iter().map(|b| b.measured.length_unread()).collect();
    let held = Params::held(&Held {
        rest_length: rest_length == RestLength::Known,
        // Without a bent recording nothing in the images turns the base about its
        // axis: that rotation stays as guessed.
        turn: bends.is_empty(),
        // Where no recording read an end (every frame unfitted through a rough
        // guess), nothing places the base along the axis: it stays as guessed for
        // this pass, and the next, through a frame closer across the axis, reads
        // the ends.
        along_axis: rest_m.length_unread() && bend_lengths.iter().all(|u| *u),
        bend_lengths,
    });
    let options = LsqOptions {
        max_iterations: ITERATIONS,
        steps: &steps,
        stop: &stop,
        held: &held,
        damping: Damping {
            relative: 1e-4,
            absolute: 1e-9,
        },
        refresh: JacobianRefresh::Always,
        step_control: StepControl::Descend,
        min_residuals: 1,
    };
    let mut ends = Vec::new();
    let failed = |e| match e {
        LsqError::ModelFailed => RegisterError::Input(
            "the model left the images during registration: is the starting frame close?".into(),
        ),
        other => RegisterError::Solver(other),
    };
    let traced = lsq::solve(x0, &options, |v, out| {
        residuals(
            &pipe,
            &guess,
            &rest_m,
            &bends,
            v,
            Width::Held,
            out,
            &mut ends,
        )
    })
    .map_err(failed)?;
    // With the width free in the frames' fits, once more from there with it free
    // as the frames will be measured: started from a guess millimetres off, a free
    // width lets the base slide along a camera's line of sight.
    let report = if pipe.fits_free_width() {
        lsq::solve(traced.x, &options, |v, out| {
            residuals(
                &pipe,
                &guess,
                &rest_m,
                &bends,
                v,
                Width::Free,
                out,
                &mut ends,
            )
        })
        .map_err(failed)?
    } else {
        traced
    };
    // The solver's last evaluation was at its answer: `ends` belong to it.
    let params = Params::unpack(&report.x);
    let np = report.x.len();
    let s2 = report.scatter_variance(np);
    let mut normal = report.normal.clone();
    for k in (0..np).filter(|k| held[*k]) {
        normal[(k, k)] = 1.0;
    }
    let inv = normal
        .try_inverse()
        .unwrap_or_else(|| nalgebra::DMatrix::zeros(np, np));
    let mut cov = &inv * s2 + recording_bias(&inv, &report, &rest_m, &bends, &ends);
    // A held parameter is not estimated: no variance of its own.
    for k in (0..np).filter(|k| held[*k]) {
        cov[(k, k)] = 0.0;
    }
    let base = params.base(&guess);
    let agree = agreement(rig, robot, &base, &bends, bent, pipeline_options);
    let mut registration =
        Registration::new(base, &params, &report, &ends, &cov, &rest_m, &bends, &agree);
    registration.rotation_about_axis_measured = !bends.is_empty();
    registration.left_out = left_out;
    registration.point_along_axis_measured = !held[Params::ALONG_AXIS];
    Ok(Pass {
        registration,
        all_fitted: !rest_m.shapes.is_empty()
            && bends.iter().all(|b| !b.measured.shapes.is_empty()),
        fitted_frames: rest_m.shapes.len()
            + bends.iter().map(|b| b.measured.shapes.len()).sum::<usize>(),
    })
}
