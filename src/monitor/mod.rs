//! Watching the measurements over time: alarms on the tensions against the robot's
//! limits, and a smoother of the shape for displays and alarms. Both run on the
//! ordered stream of estimates (the server's worker, or `process` after its
//! parallel pass), never inside the per-frame pipeline.

pub mod alarms;
pub mod smooth;

pub use alarms::{ActiveAlarm, AlarmEvent, AlarmInterval, AlarmKind, AlarmMonitor, Transition};
pub use smooth::{ShapeSmoother, Smoothed, SmoothingOptions};

use crate::model::{Limits, LoadModel};
use crate::pipeline::Estimate;
use serde::Serialize;

/// What watching one more frame adds to its estimate.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Observed {
    /// The alarms raised after this frame.
    pub alarms: Vec<ActiveAlarm>,
    /// Raised or cleared by this frame.
    pub events: Vec<AlarmEvent>,
    /// With smoothing on, on measured frames.
    pub smoothed: Option<Smoothed>,
}

/// Alarms and (optionally) smoothing over one ordered stream of estimates. With
/// smoothing on, the alarms watch the smoothed tensions.
pub struct Monitor {
    alarms: AlarmMonitor,
    smoother: Option<ShapeSmoother>,
}

impl Monitor {
    pub fn new(model: &LoadModel, limits: Limits, smoothing: Option<SmoothingOptions>) -> Monitor {
        Monitor {
            alarms: AlarmMonitor::new(limits),
            smoother: smoothing.map(|o| ShapeSmoother::new(model.clone(), o)),
        }
    }

    /// Takes the next frame (in time order).
    pub fn observe(&mut self, time_s: f64, e: &Estimate) -> Observed {
        let smoothed = self.smoother.as_mut().and_then(|s| s.update(time_s, e));
        let tensions = match (&self.smoother, &smoothed) {
            (Some(_), Some(s)) => s.tensions_n.as_deref(),
            (Some(_), None) => None,
            (None, _) => e.tensions_n.as_deref(),
        };
        let events = self.alarms.update(time_s, tensions);
        Observed {
            alarms: self.alarms.active(),
            events,
            smoothed,
        }
    }

    pub fn alarms(&self) -> &AlarmMonitor {
        &self.alarms
    }
}
