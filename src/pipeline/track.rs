//! Frames in time: a shape that moved farther in one frame interval than the
//! catheter can is measured again from the previous shape, and flagged
//! `inconsistent` if it still disagrees; a frame the images contradict is measured
//! again from the previous shape too; with tracking on, every frame starts its fit
//! from the previous one's shape.

use super::{Estimate, Pipeline, Status};
use crate::model::Configuration;
use crate::vision::image::GreyImage;

/// How fast the catheter can change shape: bending (the curvature vector θ·(cos ϕ,
/// sin ϕ), degrees per second) and length (mm per second). The defaults are
/// several times what a tendon drive does (the paper's robot sweeps 90° in about
/// half a second; its length follows the bend by ≈ 0.1 mm per degree).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionLimits {
    pub bend_deg_per_s: f64,
    pub length_mm_per_s: f64,
}

impl Default for MotionLimits {
    fn default() -> Self {
        MotionLimits {
            bend_deg_per_s: 720.0,
            length_mm_per_s: 150.0,
        }
    }
}

/// A move is allowed this many combined SDs beyond the rate limit …
const SD_ALLOWANCE: f64 = 3.0;
/// … and at least this much (deg, mm) however short the interval: the images
/// resolve no less.
const MIN_BEND_DEG: f64 = 0.5;
const MIN_LENGTH_MM: f64 = 0.5;
/// The previous shape is a reference for this long (s); after a longer gap the
/// next measured frame starts afresh.
const MAX_REFERENCE_AGE_S: f64 = 0.5;
/// A re-measured frame from the previous shape is taken when its image RMS is
/// within this factor of the first fit's: the images do not tell the two apart,
/// the catheter's continuity does.
const REMEASURE_RMS_FACTOR: f64 = 1.25;
/// Flagged frames in a row that agree with each other: the catheter did move
/// (after a dropout, a knock); the last of them becomes the reference.
const AGREEING_RUN: usize = 3;

/// The shape of a frame in the terms of the check.
#[derive(Debug, Clone, Copy)]
struct Seen {
    time_s: f64,
    q: Configuration,
    /// Curvature vector (deg) and length (mm).
    bend: [f64; 2],
    length_mm: f64,
    bend_sd_deg: f64,
    length_sd_mm: f64,
}

impl Seen {
    fn of(time_s: f64, e: &Estimate) -> Option<Seen> {
        let (theta, length) = (e.theta_deg?, e.length_mm?);
        let phi = e.phi_deg.unwrap_or(0.0).to_radians();
        let theta_sd = e.theta_sd_deg.unwrap_or(0.0);
        let phi_sd = e.phi_sd_deg.unwrap_or(0.0).to_radians();
        Some(Seen {
            time_s,
            q: Configuration {
                theta_rad: theta.to_radians(),
                phi_rad: phi,
                length_mm: length,
            },
            bend: [theta * phi.cos(), theta * phi.sin()],
            length_mm: length,
            bend_sd_deg: theta_sd.hypot(theta * phi_sd),
            length_sd_mm: e.length_sd_mm.unwrap_or(0.0),
        })
    }

    /// `later` is reachable from `self` within `limits`.
    fn reaches(&self, later: &Seen, limits: &MotionLimits) -> bool {
        let dt = (later.time_s - self.time_s).abs();
        let db = (later.bend[0] - self.bend[0]).hypot(later.bend[1] - self.bend[1]);
        let dl = (later.length_mm - self.length_mm).abs();
        let allow_b = (limits.bend_deg_per_s * dt).max(MIN_BEND_DEG)
            + SD_ALLOWANCE * self.bend_sd_deg.hypot(later.bend_sd_deg);
        let allow_l = (limits.length_mm_per_s * dt).max(MIN_LENGTH_MM)
            + SD_ALLOWANCE * self.length_sd_mm.hypot(later.length_sd_mm);
        db <= allow_b && dl <= allow_l
    }
}

/// What the check did with a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeVerdict {
    /// Not measured, or nothing to compare with, or within the limits.
    Kept,
    /// Jumped; measured again from the previous shape, which agreed.
    Remeasured,
    /// Jumped, and measured again it still disagrees: `inconsistent`.
    Flagged,
    /// Jumped, but the frames before it agree with it: the catheter moved.
    Moved,
}

/// The check of measured frames against the frames before them (see the module
/// note). Frames must come in time order.
#[derive(Debug, Clone)]
pub struct TimeCheck {
    /// `None`: every measured frame is kept (the previous shape is still kept for
    /// tracking).
    limits: Option<MotionLimits>,
    reference: Option<Seen>,
    /// Flagged frames since the reference, in a row, each agreeing with the last.
    run: Vec<Seen>,
}

impl TimeCheck {
    pub fn new(limits: MotionLimits) -> Self {
        TimeCheck {
            limits: Some(limits),
            reference: None,
            run: Vec::new(),
        }
    }

    /// Keeps the previous shape for tracking, checks nothing.
    pub fn off() -> Self {
        TimeCheck {
            limits: None,
            reference: None,
            run: Vec::new(),
        }
    }

    /// The previous shape to start from (tracking), if it is recent.
    pub fn prior(&self, time_s: f64) -> Option<Configuration> {
        self.reference
            .filter(|r| (time_s - r.time_s).abs() <= MAX_REFERENCE_AGE_S)
            .map(|r| r.q)
    }

    /// Judges `e`, measured at `time_s`; `remeasure` measures the frame again from
    /// a given shape. Returns the frame as it stands after the check.
    pub fn observe(
        &mut self,
        time_s: f64,
        e: Estimate,
        remeasure: impl FnOnce(&Configuration) -> Option<Estimate>,
    ) -> (Estimate, TimeVerdict) {
        let reference = self
            .reference
            .filter(|r| (time_s - r.time_s).abs() <= MAX_REFERENCE_AGE_S);
        // A fit the images contradict (a wrong end, clutter): measured again from
        // the previous shape, it is taken if the images and the motion agree.
        if let (Status::Inconsistent, Some(r), Some(limits)) = (e.status, reference, self.limits) {
            if let Some(again) = remeasure(&r.q) {
                if let Some(s) = Seen::of(time_s, &again)
                    .filter(|s| again.status == Status::Ok && r.reaches(s, &limits))
                {
                    self.accept(s);
                    return (again, TimeVerdict::Remeasured);
                }
            }
            return (e, TimeVerdict::Kept);
        }
        if e.status != Status::Ok {
            return (e, TimeVerdict::Kept);
        }
        let Some(seen) = Seen::of(time_s, &e) else {
            return (e, TimeVerdict::Kept);
        };
        let (Some(reference), Some(limits)) = (reference, self.limits) else {
            self.accept(seen);
            return (e, TimeVerdict::Kept);
        };
        if reference.reaches(&seen, &limits) {
            self.accept(seen);
            return (e, TimeVerdict::Kept);
        }
        let first_rms = e.rms_px.unwrap_or(f64::MAX);
        if let Some(again) = remeasure(&reference.q) {
            let agrees = Seen::of(time_s, &again)
                .filter(|s| again.status == Status::Ok && reference.reaches(s, &limits));
            let fits = again
                .rms_px
                .is_some_and(|r| r <= REMEASURE_RMS_FACTOR * first_rms);
            if let (Some(s), true) = (agrees, fits) {
                self.accept(s);
                return (again, TimeVerdict::Remeasured);
            }
        }
        // Still a jump. The run of flagged frames: does this one continue it?
        if self.run.last().is_some_and(|l| !l.reaches(&seen, &limits)) {
            self.run.clear();
        }
        self.run.push(seen);
        if self.run.len() >= AGREEING_RUN {
            self.accept(seen);
            return (e, TimeVerdict::Moved);
        }
        (e.flagged(Status::Inconsistent), TimeVerdict::Flagged)
    }

    fn accept(&mut self, seen: Seen) {
        self.reference = Some(seen);
        self.run.clear();
    }
}

/// A pipeline and the frames before: measures each frame (from the previous shape
/// with tracking on) and checks it against time.
pub struct Tracker<'p> {
    pipeline: &'p Pipeline,
    check: TimeCheck,
    tracking: bool,
}

impl<'p> Tracker<'p> {
    /// With `limits`, frames are checked against time; with `tracking`, each starts
    /// from the previous shape.
    pub fn new(pipeline: &'p Pipeline, limits: Option<MotionLimits>, tracking: bool) -> Self {
        Tracker {
            pipeline,
            check: limits.map_or_else(TimeCheck::off, TimeCheck::new),
            tracking,
        }
    }

    /// One frame at `time_s`, after the frames before it.
    pub fn process(&mut self, time_s: f64, left: GreyImage, right: GreyImage) -> Estimate {
        let p = self.pipeline;
        let prior = self.check.prior(time_s).filter(|_| self.tracking);
        let e = match prior {
            Some(q) => {
                let e = p.process_from(left, right, &q);
                // A tracked fit that failed or fits poorly: the full search.
                if e.status == Status::Ok {
                    e
                } else {
                    p.process(left, right)
                }
            }
            None => p.process(left, right),
        };
        self.check
            .observe(time_s, e, |q| Some(p.process_from(left, right, q)))
            .0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ok(theta: f64, phi: f64, length: f64, sd: f64, rms: f64) -> Estimate {
        Estimate {
            status: Status::Ok,
            theta_deg: Some(theta),
            phi_deg: Some(phi),
            length_mm: Some(length),
            theta_sd_deg: Some(sd),
            phi_sd_deg: Some(0.0),
            length_sd_mm: Some(sd),
            rms_px: Some(rms),
            ..Estimate::without_shape(Status::Ok)
        }
    }

    #[test]
    fn a_one_frame_jump_is_measured_again_and_flagged_if_it_stays() {
        let mut c = TimeCheck::new(MotionLimits::default());
        let dt = 0.005;
        // 720 °/s × 5 ms = 3.6°, plus 3 × √2 × 0.1 = 0.42°: 30° → 33° is allowed.
        for (k, th) in [30.0, 33.0].iter().enumerate() {
            let (e, v) = c.observe(k as f64 * dt, ok(*th, 0.0, 150.0, 0.1, 0.3), |_| None);
            assert_eq!((e.status, v), (Status::Ok, TimeVerdict::Kept));
        }
        // 33° → 39°: beyond 4.0°; measured again it still says 39°.
        let jump = ok(39.0, 0.0, 150.0, 0.1, 0.3);
        let (e, v) = c.observe(2.0 * dt, jump.clone(), |_| Some(jump.clone()));
        assert_eq!((e.status, v), (Status::Inconsistent, TimeVerdict::Flagged));
        assert_eq!(e.rejected.and_then(|r| r.theta_deg), Some(39.0));
        // 42° at 10 ms from the reference (allowed 7.2° + 0.42°), but measured from
        // the previous shape it fits as well at 33.5°.
        let jump = ok(42.0, 0.0, 150.0, 0.1, 0.3);
        let (e, v) = c.observe(3.0 * dt, jump, |q| {
            assert!((q.theta_rad.to_degrees() - 33.0).abs() < 1e-9);
            Some(ok(33.5, 0.0, 150.0, 0.1, 0.32))
        });
        assert_eq!((e.status, v), (Status::Ok, TimeVerdict::Remeasured));
        assert_eq!(e.theta_deg, Some(33.5));
    }

    #[test]
    fn a_run_of_frames_that_agree_with_each_other_is_a_real_move() {
        let mut c = TimeCheck::new(MotionLimits::default());
        c.observe(0.0, ok(10.0, 0.0, 150.0, 0.1, 0.3), |_| None);
        let verdicts: Vec<TimeVerdict> = (1..=3)
            .map(|k| {
                c.observe(k as f64 * 0.005, ok(40.0, 0.0, 150.0, 0.1, 0.3), |_| None)
                    .1
            })
            .collect();
        assert_eq!(
            verdicts,
            [
                TimeVerdict::Flagged,
                TimeVerdict::Flagged,
                TimeVerdict::Moved
            ]
        );
        // A length jump of 5 mm in 5 ms (1000 mm/s) is flagged too.
        let (_, v) = c.observe(0.020, ok(40.0, 0.0, 155.0, 0.1, 0.3), |_| None);
        assert_eq!(v, TimeVerdict::Flagged);
    }

    #[test]
    fn a_frame_the_images_contradict_is_measured_again_from_the_previous_shape() {
        let mut c = TimeCheck::new(MotionLimits::default());
        c.observe(0.0, ok(50.0, 0.0, 150.0, 0.1, 0.3), |_| None);
        let flagged = ok(57.0, 0.0, 162.0, 0.1, 0.3).flagged(Status::Inconsistent);
        // Measured again from 50°: 50.5°, within the limits: taken.
        let (e, v) = c.observe(0.005, flagged.clone(), |q| {
            assert!((q.theta_rad.to_degrees() - 50.0).abs() < 1e-9);
            Some(ok(50.5, 0.0, 150.1, 0.1, 0.3))
        });
        assert_eq!((e.status, v), (Status::Ok, TimeVerdict::Remeasured));
        // Measured again it is still contradicted (or jumps): it stays flagged.
        let (e, v) = c.observe(0.010, flagged.clone(), |_| Some(flagged.clone()));
        assert_eq!((e.status, v), (Status::Inconsistent, TimeVerdict::Kept));
    }

    #[test]
    fn after_a_long_gap_the_next_frame_starts_afresh() {
        let mut c = TimeCheck::new(MotionLimits::default());
        c.observe(0.0, ok(10.0, 0.0, 150.0, 0.1, 0.3), |_| None);
        let (e, v) = c.observe(0.6, ok(60.0, 0.0, 150.0, 0.1, 0.3), |_| None);
        assert_eq!((e.status, v), (Status::Ok, TimeVerdict::Kept));
        assert_eq!(
            c.prior(0.605).map(|q| q.theta_rad.to_degrees().round()),
            Some(60.0)
        );
        assert_eq!(c.prior(1.2), None);
    }
}
