//! Registration of the catheter's base frame in a calibrated rig, from recordings a
//! user can make: the catheter at rest (straight) and bent towards a tendon by pulling
//! it alone — one or more such recordings. All are fitted at once with the pipeline's
//! image model: the base pose (6 DoF), the rest length and each bent shape (θ, Lc,
//! with ϕ that of the pulled tendon) minimise the silhouette-edge and tip residuals
//! of every frame in both views. The rest recording fixes the axis and, its length
//! held at the robot's `L0` (the base frame is where that unloaded length begins),
//! the base point along it: the tip seen at rest is `L0` from the base, and
//! whatever bias the tip reading has at rest is taken up by the base, not left to
//! every later length. (Free, the rest length traded with the base point along the
//! axis against the bends' weak curvature cue: 0.3 mm off in every later length.) A bend seen
//! sideways (across the cameras' view) fixes the base point along the axis well and
//! the rotation about it poorly (that needs depth); a bend towards or away from the
//! cameras does the opposite — so two recordings, tendon 1 and a tendon a quarter
//! turn away, give the best frame. Needs a rough starting frame (a few mm, a few
//! degrees) to find the tube.

use crate::model::{Configuration, LoadModel, Robot};
use crate::pipeline::{Pipeline, PipelineOptions, Status, ViewMeasure};
use crate::source::recording::{read_pair, Recording};
use crate::vision::rig::{Pose, Rig};
use nalgebra::{DMatrix, DVector, Rotation3, Vector3};
use serde::Serialize;
use std::f64::consts::{PI, TAU};

const ITERATIONS: usize = 25;
const HUBER_PX: f64 = 0.3;
/// Parameters before the per-bend ones: rotation vector, translation, rest length.
const COMMON: usize = 7;
/// Index of the rest length among the parameters.
const REST_LENGTH: usize = 6;

#[derive(Debug, thiserror::Error)]
pub enum RegisterError {
    #[error("{0}")]
    Input(String),
    #[error("recording: {0}")]
    Recording(#[from] crate::source::recording::RecordingError),
}

/// One bent recording's result.
#[derive(Debug, Clone, Serialize)]
pub struct BentReport {
    pub tendon: usize,
    pub frames: usize,
    pub rms_px: f64,
    pub theta_deg: f64,
    pub length_mm: f64,
    /// This recording fitted alone through the registered frame: its ϕ minus the
    /// pulled tendon's (deg), 0 when the recordings agree.
    pub phi_alone_deg: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Registration {
    #[serde(skip)]
    pub left_from_base: Pose,
    pub base_point_mm: [f64; 3],
    /// Columns of base_R: x (towards tendon 1), y, z (rest axis towards the tip).
    pub axes: [[f64; 3]; 3],
    pub rest_frames: usize,
    pub rest_rms_px: f64,
    pub rest_length_mm: f64,
    pub bent: Vec<BentReport>,
    /// 1σ of the base point (mm) and of the axes' directions (deg), from the fit.
    pub base_point_sd_mm: f64,
    pub axes_sd_deg: f64,
}

fn apply(guess: &Pose, v: &DVector<f64>) -> Pose {
    let rot = Rotation3::new(Vector3::new(v[0], v[1], v[2]));
    Pose {
        r: guess.r * rot.matrix(),
        t_mm: guess.t_mm + guess.r * Vector3::new(v[3], v[4], v[5]),
    }
}

fn weight(r: f64) -> f64 {
    if r.abs() <= HUBER_PX {
        1.0
    } else {
        HUBER_PX / r.abs()
    }
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

fn median(mut v: Vec<f64>, default: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(default)
}

/// Traced measurements and the pipeline's own estimates of a recording's frames.
fn measure(
    pipe: &Pipeline,
    robot: &Robot,
    rec: &Recording,
    max_frames: usize,
    what: &str,
) -> Result<(Vec<Vec<ViewMeasure>>, Vec<Configuration>), RegisterError> {
    let mut ms = Vec::new();
    let mut qs = Vec::new();
    for f in rec.frames.iter().take(max_frames) {
        let Ok((l, r)) = read_pair(f) else { continue };
        let (lv, rv) = ((&l.0[..], l.1, l.2), (&r.0[..], r.1, r.2));
        // An `ok` frame brings the ends its fit chose; another its traced ones.
        let (e, fitted) = pipe.process_measured(lv, rv);
        if let Some(m) = fitted.or_else(|| pipe.measure_pair(lv, rv)) {
            if e.status == Status::Ok {
                qs.push(Configuration::from_degrees(
                    e.theta_deg.unwrap_or(0.0),
                    e.phi_deg.unwrap_or(0.0),
                    e.length_mm.unwrap_or(robot.length_mm),
                ));
            }
            ms.push(m);
        }
    }
    if ms.is_empty() {
        return Err(RegisterError::Input(format!(
            "the {what} recording has no frame where the catheter is found near the guessed base"
        )));
    }
    Ok((ms, qs))
}

/// Registers the base frame; the rig's current base frame is the starting guess.
/// `bent` pairs each bent recording with the tendon (1-based) pulled in it.
///
/// Twice: the ends of each frame are chosen by a fit through the guessed base, and
/// a guess millimetres off can make the wrong candidate look right (a clutter bar
/// continuing a tip); the second pass chooses them again through the first result.
///
/// `rest_length`: [`RestLength::Known`] (the robot's `L0`, the default of the CLI)
/// or [`RestLength::Fitted`] when the mount's edge is not where `L0` begins.
pub fn register_base(
    rig: &Rig,
    robot: &Robot,
    rest: &Recording,
    bent: &[(&Recording, usize)],
    max_frames: usize,
    rest_length: RestLength,
) -> Result<Registration, RegisterError> {
    let first = register_once(rig, robot, rest, bent, max_frames, rest_length)?;
    let mut refined = rig.clone();
    refined.left_from_base = Some(first.left_from_base);
    register_once(&refined, robot, rest, bent, max_frames, rest_length)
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

fn register_once(
    rig: &Rig,
    robot: &Robot,
    rest: &Recording,
    bent: &[(&Recording, usize)],
    max_frames: usize,
    rest_length: RestLength,
) -> Result<Registration, RegisterError> {
    let guess = rig
        .left_from_base
        .ok_or_else(|| RegisterError::Input("the rig has no base frame to start from: give a rough one (--guess-base-mm, --guess-axis)".into()))?;
    if bent.is_empty() {
        return Err(RegisterError::Input(
            "at least one bent recording is needed".into(),
        ));
    }
    let pipe = Pipeline::new(
        rig.clone(),
        LoadModel::new(robot.clone()),
        PipelineOptions::default(),
    )
    .map_err(|e| RegisterError::Input(e.to_string()))?;
    let (rest_m, rest_q) = measure(&pipe, robot, rest, max_frames, "rest")?;
    let mut bends = Vec::new();
    for (rec, tendon) in bent {
        if *tendon < 1 || *tendon > robot.tendons {
            return Err(RegisterError::Input(format!(
                "the bent tendon must be 1..{}, got {tendon}",
                robot.tendons
            )));
        }
        // Pulling tendon k alone bends the catheter towards it: ϕ = β_k.
        let phi = robot.tendon_angle_rad(tendon - 1);
        let (m, q) = measure(
            &pipe,
            robot,
            rec,
            max_frames,
            &format!("bent (tendon {tendon})"),
        )?;
        let theta0 = median(q.iter().map(|q| q.theta_rad).collect(), 0.0);
        if theta0 < 5f64.to_radians() {
            return Err(RegisterError::Input(format!("the bent recording for tendon {tendon} is bent by only {:.1}°: pull it further (≥ 20° is best)", theta0.to_degrees())));
        }
        bends.push((*tendon, phi, m, q, theta0));
    }
    // Start: the guess, turned about z so that the first bend lies at its tendon.
    let (_, phi_first, _, q_first, _) = &bends[0];
    let turn0 = median(
        q_first
            .iter()
            .map(|q| wrap(q.phi_rad - phi_first))
            .collect(),
        0.0,
    );
    let mut init = vec![
        0.0,
        0.0,
        turn0,
        0.0,
        0.0,
        0.0,
        match rest_length {
            RestLength::Known => robot.length_mm,
            RestLength::Fitted => median(
                rest_q.iter().map(|q| q.length_mm).collect(),
                robot.length_mm,
            ),
        },
    ];
    // A held parameter keeps a zero Jacobian column and a zero step.
    let held = |k: usize| k == REST_LENGTH && rest_length == RestLength::Known;
    for (_, _, _, q, theta0) in &bends {
        init.push(*theta0);
        init.push(median(
            q.iter().map(|q| q.length_mm).collect(),
            robot.length_mm,
        ));
    }
    let np = init.len();
    let mut v = DVector::from_vec(init);
    // Residuals of every frame; also where each recording's block ends.
    let residuals = |v: &DVector<f64>| -> Option<(Vec<f64>, Vec<usize>)> {
        let base = apply(&guess, v);
        let mut all = Vec::new();
        let mut ends = Vec::new();
        let mut buf = Vec::new();
        let q_rest = Configuration {
            theta_rad: 0.0,
            phi_rad: 0.0,
            length_mm: v[REST_LENGTH],
        };
        for m in &rest_m {
            if !pipe.residuals_for_base(&base, &q_rest, m, &mut buf) {
                return None;
            }
            all.extend_from_slice(&buf);
        }
        ends.push(all.len());
        for (k, (_, phi, ms, _, _)) in bends.iter().enumerate() {
            let q = Configuration {
                theta_rad: v[COMMON + 2 * k].abs(),
                phi_rad: *phi,
                length_mm: v[COMMON + 2 * k + 1],
            };
            for m in ms {
                if !pipe.residuals_for_base(&base, &q, m, &mut buf) {
                    return None;
                }
                all.extend_from_slice(&buf);
            }
            ends.push(all.len());
        }
        Some((all, ends))
    };
    let step = |k: usize| {
        if k < 3 {
            1e-5
        } else if k < COMMON {
            1e-3
        } else if (k - COMMON) % 2 == 0 {
            1e-5
        } else {
            1e-3
        }
    };
    let left_images = || {
        RegisterError::Input(
            "the model left the images during registration: is the starting frame close?".into(),
        )
    };
    let mut jtj = DMatrix::<f64>::zeros(np, np);
    for _ in 0..ITERATIONS {
        let (r, _) = residuals(&v).ok_or_else(left_images)?;
        let mut jac = DMatrix::<f64>::zeros(r.len(), np);
        for k in (0..np).filter(|k| !held(*k)) {
            let mut vp = v.clone();
            vp[k] += step(k);
            let (rp, _) = residuals(&vp).ok_or_else(left_images)?;
            if rp.len() != r.len() {
                return Err(RegisterError::Input(
                    "residual count changed during registration".into(),
                ));
            }
            for i in 0..r.len() {
                jac[(i, k)] = (rp[i] - r[i]) / step(k);
            }
        }
        let mut jw = jac.clone();
        for (i, ri) in r.iter().enumerate() {
            jw.row_mut(i).scale_mut(weight(*ri));
        }
        jtj = jac.transpose() * &jw;
        let jtr = jw.transpose() * DVector::from_vec(r.clone());
        let damped = &jtj + DMatrix::from_diagonal(&jtj.diagonal().map(|d| d * 1e-4 + 1e-9));
        let mut delta = damped
            .lu()
            .solve(&jtr)
            .ok_or_else(|| RegisterError::Input("registration is singular".into()))?;
        for k in (0..np).filter(|k| held(*k)) {
            delta[k] = 0.0;
        }
        v -= &delta;
        if delta.iter().take(3).all(|d| d.abs() < 1e-7)
            && delta.iter().skip(3).all(|d| d.abs() < 1e-5)
        {
            break;
        }
    }
    let (r, ends) = residuals(&v).ok_or_else(left_images)?;
    let rms = |s: &[f64]| (s.iter().map(|x| x * x).sum::<f64>() / s.len().max(1) as f64).sqrt();
    let s2 =
        r.iter().map(|x| x * x * weight(*x)).sum::<f64>() / (r.len() as f64 - np as f64).max(1.0);
    for k in (0..np).filter(|k| held(*k)) {
        jtj[(k, k)] = 1.0;
    }
    let cov = jtj
        .clone()
        .try_inverse()
        .map(|c| c * s2)
        .unwrap_or_else(|| DMatrix::zeros(np, np));
    let base = apply(&guess, &v);
    // Agreement: each bent recording alone, through the registered frame.
    let mut rig2 = rig.clone();
    rig2.left_from_base = Some(base);
    let alone = Pipeline::new(
        rig2,
        LoadModel::new(robot.clone()),
        PipelineOptions::default(),
    )
    .ok();
    let mut reports = Vec::new();
    for (k, ((tendon, phi, ms, _, _), (rec, _))) in bends.iter().zip(bent).enumerate() {
        let phi_alone = alone
            .as_ref()
            .map(|p| {
                let phis = rec
                    .frames
                    .iter()
                    .take(max_frames)
                    .filter_map(|f| read_pair(f).ok())
                    .filter_map(|(l, r)| p.process((&l.0, l.1, l.2), (&r.0, r.1, r.2)).phi_deg)
                    .map(|ph| wrap(ph.to_radians() - phi).to_degrees())
                    .collect();
                median(phis, f64::NAN)
            })
            .unwrap_or(f64::NAN);
        reports.push(BentReport {
            tendon: *tendon,
            frames: ms.len(),
            rms_px: rms(&r[ends[k]..ends[k + 1]]),
            theta_deg: v[COMMON + 2 * k].abs().to_degrees(),
            length_mm: v[COMMON + 2 * k + 1],
            phi_alone_deg: phi_alone,
        });
    }
    let t = base.t_mm;
    let c = |i: usize| base.r.column(i).into_owned();
    let (x, y, z) = (c(0), c(1), c(2));
    Ok(Registration {
        left_from_base: base,
        base_point_mm: [t.x, t.y, t.z],
        axes: [[x.x, x.y, x.z], [y.x, y.y, y.z], [z.x, z.y, z.z]],
        rest_frames: rest_m.len(),
        rest_rms_px: rms(&r[..ends[0]]),
        rest_length_mm: v[REST_LENGTH],
        bent: reports,
        base_point_sd_mm: (cov[(3, 3)] + cov[(4, 4)] + cov[(5, 5)]).max(0.0).sqrt(),
        axes_sd_deg: (cov[(0, 0)] + cov[(1, 1)] + cov[(2, 2)])
            .max(0.0)
            .sqrt()
            .to_degrees(),
    })
}
