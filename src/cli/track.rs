//! The time-check and tracking flags `process`, `serve` and `bench` share.

use anyhow::Result;
use tendonscope::pipeline::{MotionLimits, TimeCheck};

#[derive(clap::Args, Debug, Clone)]
pub struct TrackArgs {
    /// Check frames against the frames before them: a shape that moved farther in
    /// one frame interval than the catheter can is measured again from the previous
    /// shape, and flagged `inconsistent` if it still disagrees. For recordings of
    /// continuous motion (not a grid of poses stamped 5 ms apart).
    #[arg(long)]
    pub time_check: bool,
    /// The fastest the catheter bends (deg/s of the curvature vector θ·(cos ϕ, sin ϕ)).
    #[arg(long, default_value_t = MotionLimits::default().bend_deg_per_s)]
    pub max_bend_rate_deg_s: f64,
    /// The fastest its length changes (mm/s).
    #[arg(long, default_value_t = MotionLimits::default().length_mm_per_s)]
    pub max_length_rate_mm_s: f64,
}

impl TrackArgs {
    /// The check, when asked for.
    pub fn time_check(&self) -> Result<Option<TimeCheck>> {
        for (name, v) in [
            ("--max-bend-rate-deg-s", self.max_bend_rate_deg_s),
            ("--max-length-rate-mm-s", self.max_length_rate_mm_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                anyhow::bail!("{name} must be a positive number, got {v}");
            }
        }
        Ok(self.time_check.then(|| TimeCheck::new(self.limits())))
    }

    pub fn limits(&self) -> MotionLimits {
        MotionLimits {
            bend_deg_per_s: self.max_bend_rate_deg_s,
            length_mm_per_s: self.max_length_rate_mm_s,
        }
    }
}
