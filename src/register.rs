//! Registration of the catheter's base frame in a calibrated rig, from recordings a
//! user can make: the catheter at rest (straight) and bent towards tendon 1 by
//! pulling it alone. Both are fitted at once with the pipeline's image model: the
//! base pose (6 DoF), the rest length and the bent shape (θ, Lc with ϕ = 0 by the
//! definition of x) minimise the silhouette-edge and tip residuals of every frame in
//! both views. The rest recording fixes the axis; the bent one fixes the rotation
//! about it and, through where the bend starts, the base point along it. Needs a
//! rough starting frame (a few mm, a few degrees) to find the tube.

use crate::model::{Configuration, LoadModel, Robot};
use crate::pipeline::{Pipeline, PipelineOptions, Status, ViewMeasure};
use crate::source::recording::{read_pair, Recording};
use crate::vision::rig::{Pose, Rig};
use nalgebra::{DMatrix, DVector, Rotation3, Vector3};
use serde::Serialize;

const ITERATIONS: usize = 25;
const HUBER_PX: f64 = 0.3;

#[derive(Debug, thiserror::Error)]
pub enum RegisterError {
    #[error("{0}")]
    Input(String),
    #[error("recording: {0}")]
    Recording(#[from] crate::source::recording::RecordingError),
}

#[derive(Debug, Clone, Serialize)]
pub struct Registration {
    #[serde(skip)]
    pub left_from_base: Pose,
    pub base_point_mm: [f64; 3],
    /// Columns of base_R: x (towards tendon 1), y, z (rest axis towards the tip).
    pub axes: [[f64; 3]; 3],
    pub rest_frames: usize,
    pub bent_frames: usize,
    /// RMS image residual (px) of the rest and bent recordings at the solution.
    pub rest_rms_px: f64,
    pub bent_rms_px: f64,
    /// Shapes found: rest length, and the bent recording's θ and Lc.
    pub rest_length_mm: f64,
    pub bent_theta_deg: f64,
    pub bent_length_mm: f64,
    /// 1σ of the base point (mm) and of the axes' directions (deg), from the fit.
    pub base_point_sd_mm: f64,
    pub axes_sd_deg: f64,
    /// The bent recording fitted alone with the registered frame: its ϕ (deg), which
    /// should be 0 — how well the two recordings agree.
    pub bent_phi_alone_deg: f64,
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

/// Registers the base frame; the rig's current base frame is the starting guess.
pub fn register_base(
    rig: &Rig,
    robot: &Robot,
    rest: &Recording,
    bent: &Recording,
    max_frames: usize,
) -> Result<Registration, RegisterError> {
    let guess = rig
        .left_from_base
        .ok_or_else(|| RegisterError::Input("the rig has no base frame to start from: give a rough one (--guess-base-mm, --guess-axis)".into()))?;
    let pipe = Pipeline::new(
        rig.clone(),
        LoadModel::new(robot.clone()),
        PipelineOptions::default(),
    )
    .map_err(|e| RegisterError::Input(e.to_string()))?;
    let measure = |rec: &Recording,
                   what: &str|
     -> Result<(Vec<Vec<ViewMeasure>>, Vec<Configuration>), RegisterError> {
        let mut ms = Vec::new();
        let mut qs = Vec::new();
        for f in rec.frames.iter().take(max_frames) {
            let Ok((l, r)) = read_pair(f) else { continue };
            let (lv, rv) = ((&l.0[..], l.1, l.2), (&r.0[..], r.1, r.2));
            if let Some(m) = pipe.measure_pair(lv, rv) {
                let e = pipe.process(lv, rv);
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
            return Err(RegisterError::Input(format!("the {what} recording has no frame where the catheter is found near the guessed base")));
        }
        Ok((ms, qs))
    };
    let (rest_m, rest_q) = measure(rest, "rest")?;
    let (bent_m, bent_q) = measure(bent, "bent")?;
    let median = |mut v: Vec<f64>, default: f64| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(default)
    };
    // Start: the guess, turned about z so that the bend lies at ϕ = 0.
    let phi0 = median(
        bent_q
            .iter()
            .map(|q| {
                (q.phi_rad + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI
            })
            .collect(),
        0.0,
    );
    let theta0 = median(bent_q.iter().map(|q| q.theta_rad).collect(), 0.5);
    if theta0 < 5f64.to_radians() {
        return Err(RegisterError::Input(format!(
            "the bent recording is bent by only {:.1}°: pull tendon 1 further (≥ 20° is best)",
            theta0.to_degrees()
        )));
    }
    let mut v = DVector::from_vec(vec![
        0.0,
        0.0,
        phi0,
        0.0,
        0.0,
        0.0,
        theta0,
        median(
            bent_q.iter().map(|q| q.length_mm).collect(),
            robot.length_mm,
        ),
        median(
            rest_q.iter().map(|q| q.length_mm).collect(),
            robot.length_mm,
        ),
    ]);
    let residuals = |v: &DVector<f64>, split: bool| -> Option<(Vec<f64>, usize)> {
        let base = apply(&guess, v);
        let mut all = Vec::new();
        let mut buf = Vec::new();
        let q_rest = Configuration {
            theta_rad: 0.0,
            phi_rad: 0.0,
            length_mm: v[8],
        };
        let q_bent = Configuration {
            theta_rad: v[6].abs(),
            phi_rad: 0.0,
            length_mm: v[7],
        };
        for m in &rest_m {
            if !pipe.residuals_for_base(&base, &q_rest, m, &mut buf) {
                return None;
            }
            all.extend_from_slice(&buf);
        }
        let n_rest = all.len();
        for m in &bent_m {
            if !pipe.residuals_for_base(&base, &q_bent, m, &mut buf) {
                return None;
            }
            all.extend_from_slice(&buf);
        }
        let _ = split;
        Some((all, n_rest))
    };
    let steps = [1e-5, 1e-5, 1e-5, 1e-3, 1e-3, 1e-3, 1e-5, 1e-3, 1e-3];
    let mut jtj = DMatrix::<f64>::zeros(9, 9);
    for _ in 0..ITERATIONS {
        let (r, _) = residuals(&v, false).ok_or_else(|| {
            RegisterError::Input(
                "the model left the images during registration: is the starting frame close?"
                    .into(),
            )
        })?;
        let w: Vec<f64> = r.iter().map(|x| weight(*x)).collect();
        let mut jac = DMatrix::<f64>::zeros(r.len(), 9);
        for k in 0..9 {
            let mut vp = v.clone();
            vp[k] += steps[k];
            let (rp, _) = residuals(&vp, false)
                .ok_or_else(|| RegisterError::Input("model left the images".into()))?;
            if rp.len() != r.len() {
                return Err(RegisterError::Input("residual count changed".into()));
            }
            for i in 0..r.len() {
                jac[(i, k)] = (rp[i] - r[i]) / steps[k];
            }
        }
        let wd = DVector::from_vec(w.clone());
        let mut jw = jac.clone();
        for i in 0..r.len() {
            jw.row_mut(i).scale_mut(wd[i]);
        }
        jtj = jac.transpose() * &jw;
        let jtr = jw.transpose() * DVector::from_vec(r.clone());
        let damped = &jtj + DMatrix::from_diagonal(&jtj.diagonal().map(|d| d * 1e-4 + 1e-9));
        let delta = damped
            .lu()
            .solve(&jtr)
            .ok_or_else(|| RegisterError::Input("registration is singular".into()))?;
        v -= &delta;
        if delta.iter().take(3).all(|d| d.abs() < 1e-7)
            && delta.iter().skip(3).all(|d| d.abs() < 1e-5)
        {
            break;
        }
    }
    let (r, n_rest) =
        residuals(&v, true).ok_or_else(|| RegisterError::Input("model left the images".into()))?;
    let rms = |s: &[f64]| (s.iter().map(|x| x * x).sum::<f64>() / s.len().max(1) as f64).sqrt();
    let s2 = r.iter().map(|x| x * x * weight(*x)).sum::<f64>() / (r.len() as f64 - 9.0).max(1.0);
    let cov = jtj
        .clone()
        .try_inverse()
        .map(|c| c * s2)
        .unwrap_or_else(|| DMatrix::zeros(9, 9));
    let base = apply(&guess, &v);
    let t = base.t_mm;
    let c = |i: usize| base.r.column(i).into_owned();
    let (x, y, z) = (c(0), c(1), c(2));
    // Agreement: the bent recording alone, through the registered frame, should bend at ϕ = 0.
    let mut rig2 = rig.clone();
    rig2.left_from_base = Some(base);
    let phi_alone = Pipeline::new(
        rig2,
        LoadModel::new(robot.clone()),
        PipelineOptions::default(),
    )
    .ok()
    .map(|p| {
        let mut phis = Vec::new();
        for f in bent.frames.iter().take(max_frames) {
            if let Ok((l, r)) = read_pair(f) {
                let e = p.process((&l.0, l.1, l.2), (&r.0, r.1, r.2));
                if let Some(ph) = e.phi_deg {
                    phis.push((ph + 180.0).rem_euclid(360.0) - 180.0);
                }
            }
        }
        median(phis, f64::NAN)
    })
    .unwrap_or(f64::NAN);
    Ok(Registration {
        left_from_base: base,
        base_point_mm: [t.x, t.y, t.z],
        axes: [[x.x, x.y, x.z], [y.x, y.y, y.z], [z.x, z.y, z.z]],
        rest_frames: rest_m.len(),
        bent_frames: bent_m.len(),
        rest_rms_px: rms(&r[..n_rest]),
        bent_rms_px: rms(&r[n_rest..]),
        rest_length_mm: v[8],
        bent_theta_deg: v[6].abs().to_degrees(),
        bent_length_mm: v[7],
        base_point_sd_mm: (cov[(3, 3)] + cov[(4, 4)] + cov[(5, 5)]).max(0.0).sqrt(),
        axes_sd_deg: (cov[(0, 0)] + cov[(1, 1)] + cov[(2, 2)])
            .max(0.0)
            .sqrt()
            .to_degrees(),
        bent_phi_alone_deg: phi_alone,
    })
}
