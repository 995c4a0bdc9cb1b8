//! The alarm and smoothing flags `process` and `serve` share.

use anyhow::Result;
use tendonscope::model::{Limits, LoadModel, TendonLimits};
use tendonscope::monitor::{AlarmInterval, Monitor, SmoothingOptions};

#[derive(clap::Args, Debug, Clone)]
pub struct MonitorArgs {
    /// Alarm when a tendon pulls harder than this (N), on every tendon; overrides
    /// the robot file's `limits:`.
    #[arg(long)]
    pub max_tension_n: Option<f64>,
    /// Alarm when a tendon's tension falls below this slack margin (N).
    #[arg(long, allow_negative_numbers = true)]
    pub min_tension_n: Option<f64>,
    /// Alarm when a tension changes faster than this (N/s, over 0.1 s).
    #[arg(long)]
    pub max_rate_n_per_s: Option<f64>,
    /// Smooth θ, ϕ, Lc (a Kalman filter weighted by each frame's covariance) for
    /// displays and alarms; the raw numbers stay as they are, besides the smoothed.
    #[arg(long)]
    pub smooth: bool,
    /// The smoother's process noise: SD of the bend's acceleration (deg/s²). Larger
    /// follows faster motion and smooths less.
    #[arg(long, default_value_t = SmoothingOptions::default().bend_accel_deg_s2)]
    pub smooth_bend_accel_deg_s2: f64,
    /// SD of the length's acceleration (mm/s²).
    #[arg(long, default_value_t = SmoothingOptions::default().length_accel_mm_s2)]
    pub smooth_length_accel_mm_s2: f64,
}

impl MonitorArgs {
    /// The robot's limits with the command line's on top, and the smoother if asked.
    pub fn monitor(&self, model: &LoadModel) -> Result<Monitor> {
        let (limits, smoothing) = self.watching(model)?;
        Ok(Monitor::new(model, limits, smoothing))
    }

    /// What [`Self::monitor`] watches with: the limits and the smoothing.
    pub fn watching(&self, model: &LoadModel) -> Result<(Limits, Option<SmoothingOptions>)> {
        let limits = model
            .robot()
            .limits
            .clone()
            .overridden(TendonLimits {
                max_tension_n: self.max_tension_n,
                min_tension_n: self.min_tension_n,
                max_rate_n_per_s: self.max_rate_n_per_s,
            })
            .map_err(|e| anyhow::anyhow!("{}: {}", e.field, e.reason))?;
        for (name, v) in [
            ("--smooth-bend-accel-deg-s2", self.smooth_bend_accel_deg_s2),
            (
                "--smooth-length-accel-mm-s2",
                self.smooth_length_accel_mm_s2,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                anyhow::bail!("{name} must be a positive number, got {v}");
            }
        }
        let smoothing = self.smooth.then(|| SmoothingOptions {
            bend_accel_deg_s2: self.smooth_bend_accel_deg_s2,
            length_accel_mm_s2: self.smooth_length_accel_mm_s2,
            ..SmoothingOptions::default()
        });
        Ok((limits, smoothing))
    }
}

/// One line per alarm, raise to clear.
pub fn print_intervals(intervals: &[AlarmInterval]) {
    if intervals.is_empty() {
        return;
    }
    println!("alarms: {}", intervals.len());
    for a in intervals {
        let until = a
            .until_s
            .map(|u| format!("{u:.3} s ({:.3} s)", u - a.since_s))
            .unwrap_or_else(|| "the end (still raised)".into());
        let unit = match a.kind {
            tendonscope::monitor::AlarmKind::Rate => "N/s",
            _ => "N",
        };
        println!(
            "  tendon {} {:<12} {:.3} s – {until}, worst {:.2} {unit}",
            a.tendon,
            a.kind.as_str(),
            a.since_s,
            a.worst
        );
    }
}
