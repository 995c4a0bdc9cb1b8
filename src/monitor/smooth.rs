//! A causal smoother of the shape for displays and alarms: a constant-velocity
//! Kalman filter on (θ cos ϕ, θ sin ϕ, Lc) — coordinates without ϕ's wrap and its
//! singularity at θ = 0 — whose measurement noise is each frame's own reported
//! covariance. A frame whose innovation is far outside that covariance is left out
//! (a gross error would otherwise drag the display), and a run of them restarts
//! the filter (the shape really moved). Raw rows stay raw.

use crate::model::{Configuration, LoadModel};
use crate::pipeline::PHI_UNDEFINED_BELOW_DEG;
use crate::pipeline::{Estimate, Status};
use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3, Vector6};
use serde::Serialize;

/// How fast the shape may change: the white-noise acceleration of the
/// constant-velocity model (its process noise). Larger follows faster, smooths less.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmoothingOptions {
    /// SD of the acceleration of θ cos ϕ and θ sin ϕ (deg/s²).
    pub bend_accel_deg_s2: f64,
    /// SD of the acceleration of Lc (mm/s²).
    pub length_accel_mm_s2: f64,
    /// A gap longer than this (no measured frame) restarts the filter.
    pub max_gap_s: f64,
}

impl Default for SmoothingOptions {
    /// Chosen on twin sweeps of seeds below 10 000 (docs/NOTES.md): about what a
    /// hand-driven catheter does, and a full 90° sweep in 1 s stays followed.
    fn default() -> Self {
        SmoothingOptions {
            bend_accel_deg_s2: 1000.0,
            length_accel_mm_s2: 100.0,
            max_gap_s: 0.5,
        }
    }
}

/// χ² of 3 degrees of freedom at 0.999: an innovation beyond this is left out.
const GATE_CHI2: f64 = 16.27;
/// This many frames left out in a row, or a left-out run this long, restart the
/// filter at the newest (at 200 Hz: 25 ms; a sparse recording restarts at once).
const RESTART_AFTER: usize = 5;
const RESTART_AFTER_S: f64 = 0.05;

/// The smoothed shape of one frame and the tensions the load model gives for it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Smoothed {
    pub theta_deg: f64,
    pub phi_deg: Option<f64>,
    pub length_mm: f64,
    pub theta_sd_deg: f64,
    pub length_sd_mm: f64,
    /// `None` where the model has no tensions for the smoothed shape.
    pub tensions_n: Option<Vec<f64>>,
    /// Whether this frame's own measurement was left out as inconsistent.
    pub gated: bool,
}

/// The filter's state between frames.
pub struct ShapeSmoother {
    model: LoadModel,
    options: SmoothingOptions,
    state: Option<FilterState>,
    gated_in_a_row: usize,
    /// The time of the last measurement the filter took.
    accepted_s: f64,
}

struct FilterState {
    time_s: f64,
    /// (u, v, L, u̇, v̇, L̇) with u, v in rad and L in mm.
    x: Vector6<f64>,
    p: Matrix6<f64>,
}

/// One frame's measurement in filter coordinates.
struct Observation {
    z: Vector3<f64>,
    r: Matrix3<f64>,
}

impl ShapeSmoother {
    pub fn new(model: LoadModel, options: SmoothingOptions) -> ShapeSmoother {
        ShapeSmoother {
            model,
            options,
            state: None,
            gated_in_a_row: 0,
            accepted_s: f64::NEG_INFINITY,
        }
    }

    /// Takes the frame at `time_s`; a measured frame returns the smoothed shape at
    /// its time, any other frame `None` (and leaves the filter as it was).
    pub fn update(&mut self, time_s: f64, e: &Estimate) -> Option<Smoothed> {
        let obs = observation(e)?;
        if !time_s.is_finite() {
            return None;
        }
        let restart = match &self.state {
            None => true,
            Some(s) => time_s <= s.time_s || time_s - s.time_s > self.options.max_gap_s,
        };
        if restart {
            self.restart(time_s, &obs);
            return Some(self.output(false));
        }
        let gated = self.predict_and_correct(time_s, &obs);
        if gated {
            self.gated_in_a_row += 1;
            let since_accepted = time_s - self.accepted_s;
            if self.gated_in_a_row >= RESTART_AFTER || since_accepted > RESTART_AFTER_S {
                self.restart(time_s, &obs);
                return Some(self.output(false));
            }
        } else {
            self.gated_in_a_row = 0;
            self.accepted_s = time_s;
        }
        Some(self.output(gated))
    }

    fn restart(&mut self, time_s: f64, obs: &Observation) {
        let mut x = Vector6::zeros();
        x.fixed_rows_mut::<3>(0).copy_from(&obs.z);
        let mut p = Matrix6::zeros();
        p.fixed_view_mut::<3, 3>(0, 0).copy_from(&obs.r);
        // Unknown velocity: a quarter-turn per second of bend, 50 mm/s of length.
        let bend_rate = std::f64::consts::FRAC_PI_2;
        for k in 3..5 {
            p[(k, k)] = bend_rate * bend_rate;
        }
        p[(5, 5)] = 50.0 * 50.0;
        self.state = Some(FilterState { time_s, x, p });
        self.gated_in_a_row = 0;
        self.accepted_s = time_s;
    }

    /// One predict + correct step; returns whether the measurement was left out.
    fn predict_and_correct(&mut self, time_s: f64, obs: &Observation) -> bool {
        let (qa, ql) = (
            self.options.bend_accel_deg_s2.to_radians().powi(2),
            self.options.length_accel_mm_s2.powi(2),
        );
        let Some(s) = self.state.as_mut() else {
            return false;
        };
        let dt = time_s - s.time_s;
        let mut f = Matrix6::identity();
        let mut q = Matrix6::zeros();
        for k in 0..3 {
            f[(k, k + 3)] = dt;
            let a = if k < 2 { qa } else { ql };
            q[(k, k)] = a * dt.powi(3) / 3.0;
            q[(k, k + 3)] = a * dt.powi(2) / 2.0;
            q[(k + 3, k)] = a * dt.powi(2) / 2.0;
            q[(k + 3, k + 3)] = a * dt;
        }
        let x = f * s.x;
        let p = f * s.p * f.transpose() + q;
        let h = SMatrix::<f64, 3, 6>::identity();
        let innovation = obs.z - h * x;
        let s_cov = h * p * h.transpose() + obs.r;
        let Some(s_inv) = s_cov.try_inverse() else {
            return true;
        };
        s.time_s = time_s;
        if (innovation.transpose() * s_inv * innovation)[(0, 0)] > GATE_CHI2 {
            // Keep the prediction: the display coasts over an inconsistent frame.
            s.x = x;
            s.p = p;
            return true;
        }
        let k = p * h.transpose() * s_inv;
        s.x = x + k * innovation;
        // Joseph form: stays symmetric and positive whatever the rounding.
        let i_kh = Matrix6::identity() - k * h;
        s.p = i_kh * p * i_kh.transpose() + k * obs.r * k.transpose();
        false
    }

    fn output(&self, gated: bool) -> Smoothed {
        let Some(s) = &self.state else {
            return Smoothed {
                theta_deg: f64::NAN,
                phi_deg: None,
                length_mm: f64::NAN,
                theta_sd_deg: f64::NAN,
                length_sd_mm: f64::NAN,
                tensions_n: None,
                gated,
            };
        };
        let (u, v, l) = (s.x[0], s.x[1], s.x[2]);
        let theta = u.hypot(v);
        let phi = v.atan2(u);
        let q = Configuration {
            theta_rad: theta,
            phi_rad: phi,
            length_mm: l,
        };
        // θ's variance along the radial direction of (u, v).
        let (c, sn) = if theta > 0.0 {
            (u / theta, v / theta)
        } else {
            (1.0, 0.0)
        };
        let var_theta = c * c * s.p[(0, 0)] + 2.0 * c * sn * s.p[(0, 1)] + sn * sn * s.p[(1, 1)];
        let phi_deg = (q.theta_deg() >= PHI_UNDEFINED_BELOW_DEG).then(|| q.phi_deg());
        Smoothed {
            theta_deg: q.theta_deg(),
            phi_deg,
            length_mm: l,
            theta_sd_deg: var_theta.max(0.0).sqrt().to_degrees(),
            length_sd_mm: s.p[(2, 2)].max(0.0).sqrt(),
            tensions_n: self.model.tensions(&q).ok(),
            gated,
        }
    }
}

/// A measured frame in filter coordinates, with its covariance mapped through the
/// polar Jacobian (ϕ undefined: θ's SD in every direction).
fn observation(e: &Estimate) -> Option<Observation> {
    if e.status != Status::Ok {
        return None;
    }
    let theta = e.theta_deg?.to_radians();
    let length = e.length_mm?;
    let sd_theta = e.theta_sd_deg?.to_radians().max(1e-6);
    let sd_length = e.length_sd_mm?.max(1e-6);
    let phi = e.phi_deg.unwrap_or(0.0).to_radians();
    let (sn, c) = phi.sin_cos();
    let z = Vector3::new(theta * c, theta * sn, length);
    let mut r = Matrix3::zeros();
    match e.phi_sd_deg {
        Some(sd_phi) if e.phi_deg.is_some() => {
            let sd_phi = sd_phi.to_radians().max(1e-6);
            let j = nalgebra::Matrix2::new(c, -theta * sn, sn, theta * c);
            let d = nalgebra::Matrix2::new(sd_theta * sd_theta, 0.0, 0.0, sd_phi * sd_phi);
            r.fixed_view_mut::<2, 2>(0, 0)
                .copy_from(&(j * d * j.transpose()));
        }
        _ => {
            r[(0, 0)] = sd_theta * sd_theta;
            r[(1, 1)] = sd_theta * sd_theta;
        }
    }
    r[(2, 2)] = sd_length * sd_length;
    Some(Observation { z, r })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Robot;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn measured(theta_deg: f64, phi_deg: f64, length_mm: f64, sd: [f64; 3]) -> Estimate {
        Estimate {
            status: Status::Ok,
            theta_deg: Some(theta_deg),
            phi_deg: Some(phi_deg),
            length_mm: Some(length_mm),
            theta_sd_deg: Some(sd[0]),
            phi_sd_deg: Some(sd[1]),
            length_sd_mm: Some(sd[2]),
            ..Estimate::without_shape(Status::Ok)
        }
    }

    /// A steady bend measured with its stated noise: the smoothed error is well below
    /// the raw one, and the smoothed SD says so.
    #[test]
    fn noise_at_its_reported_sd_is_reduced_and_the_sd_follows() {
        let model = LoadModel::new(Robot::paper(4));
        // A slowly driven catheter: the filter may average over ~0.1 s.
        let options = SmoothingOptions {
            bend_accel_deg_s2: 100.0,
            length_accel_mm_s2: 20.0,
            max_gap_s: 0.5,
        };
        let mut f = ShapeSmoother::new(model, options);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (nt, nl) = (
            Normal::new(0.0, 0.3).unwrap(),
            Normal::new(0.0, 0.4).unwrap(),
        );
        let (mut raw, mut smooth, mut sd) = (0.0, 0.0, 0.0);
        for k in 0..400 {
            let e = measured(
                30.0 + nt.sample(&mut rng),
                60.0,
                158.0 + nl.sample(&mut rng),
                [0.3, 0.6, 0.4],
            );
            let s = f.update(k as f64 / 200.0, &e).unwrap();
            if k >= 200 {
                raw += (e.length_mm.unwrap() - 158.0).powi(2) / 200.0;
                smooth += (s.length_mm - 158.0).powi(2) / 200.0;
                sd += s.length_sd_mm / 200.0;
            }
        }
        let (raw, smooth) = (raw.sqrt(), smooth.sqrt());
        assert!(
            smooth < raw / 2.5,
            "raw {raw:.3} mm, smoothed {smooth:.3} mm"
        );
        // The filter's SD and its actual scatter agree within a factor of two.
        assert!(
            sd > smooth / 2.0 && sd < smooth * 2.0,
            "sd {sd:.3}, error {smooth:.3}"
        );
    }

    #[test]
    fn a_gross_frame_is_left_out_and_a_real_jump_restarts() {
        let model = LoadModel::new(Robot::paper(4));
        let mut f = ShapeSmoother::new(model, SmoothingOptions::default());
        let sd = [0.1, 0.3, 0.1];
        for k in 0..100 {
            f.update(k as f64 / 200.0, &measured(20.0, 90.0, 157.0, sd));
        }
        let s = f.update(0.5, &measured(20.0, 90.0, 167.0, sd)).unwrap();
        assert!(s.gated && (s.length_mm - 157.0).abs() < 0.05, "{s:?}");
        let mut last = s;
        for k in 1..=RESTART_AFTER {
            last = f
                .update(0.5 + k as f64 / 200.0, &measured(20.0, 90.0, 167.0, sd))
                .unwrap();
        }
        assert!(
            !last.gated && (last.length_mm - 167.0).abs() < 0.2,
            "{last:?}"
        );
        assert!(f
            .update(0.6, &Estimate::without_shape(Status::FitFailed))
            .is_none());
        // Across ϕ = 0/360 and through θ = 0 there is no jump.
        let a = f.update(2.0, &measured(10.0, 359.0, 157.0, sd)).unwrap();
        let b = f.update(2.005, &measured(10.0, 1.0, 157.0, sd)).unwrap();
        assert!(a.phi_deg.unwrap() > 358.0 && !b.gated, "{a:?} {b:?}");
    }
}
