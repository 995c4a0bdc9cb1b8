//! Alarms on the tensions: a limit raises an alarm once it has been crossed for the
//! minimum duration, and clears it once the tension is back past the hysteresis for
//! as long, so that a noisy tension near its limit raises one alarm, not a chatter.
//! Frames without tensions change nothing (a missed frame is not a recovery).

use crate::model::limits::RATE_CLEAR_FRACTION;
use crate::model::{Limits, TendonLimits};
use serde::Serialize;
use std::collections::VecDeque;

/// What an alarm is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum AlarmKind {
    MaxTension,
    MinTension,
    Rate,
}

impl AlarmKind {
    pub const ALL: [AlarmKind; 3] = [
        AlarmKind::MaxTension,
        AlarmKind::MinTension,
        AlarmKind::Rate,
    ];

    pub fn as_str(&self) -> &'static str {
        match self {
            AlarmKind::MaxTension => "max_tension",
            AlarmKind::MinTension => "min_tension",
            AlarmKind::Rate => "rate",
        }
    }
}

/// An alarm that is raised now.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ActiveAlarm {
    /// 1-based, as users count tendons.
    pub tendon: usize,
    pub kind: AlarmKind,
    /// When the limit was first crossed (the recording's clock).
    pub since_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Transition {
    Raised,
    Cleared,
}

/// A raise or a clear, sent on its own besides the `alarms` of every message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AlarmEvent {
    pub event: Transition,
    pub tendon: usize,
    pub kind: AlarmKind,
    /// When the condition that decided it began: the crossing for a raise, the
    /// return for a clear.
    pub time_s: f64,
    /// The alarm's onset (equal to `time_s` for a raise).
    pub since_s: f64,
    /// The limit and the value (N, or N/s for a rate) that decided it.
    pub limit: f64,
    pub value: f64,
}

/// An alarm from raise to clear, for offline summaries.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AlarmInterval {
    pub tendon: usize,
    pub kind: AlarmKind,
    pub since_s: f64,
    /// `None` while still raised at the end of the recording.
    pub until_s: Option<f64>,
    /// The farthest value past the limit while raised.
    pub worst: f64,
}

/// One tendon's alarm of one kind.
#[derive(Debug, Clone, Copy, Default)]
struct Latch {
    raised_since: Option<f64>,
    /// Since when the condition for the next transition has held without a break.
    pending_since: Option<f64>,
}

impl Latch {
    /// Advances with one reading: `beyond` = past the limit, `back` = past the
    /// hysteresis on the safe side. Returns the transition it makes, if any.
    fn step(&mut self, t: f64, beyond: bool, back: bool, hold_s: f64) -> Option<(Transition, f64)> {
        let wanted = if self.raised_since.is_some() {
            back
        } else {
            beyond
        };
        if !wanted {
            self.pending_since = None;
            return None;
        }
        let start = *self.pending_since.get_or_insert(t);
        if t - start + 1e-9 < hold_s {
            return None;
        }
        self.pending_since = None;
        if self.raised_since.is_some() {
            self.raised_since = None;
            Some((Transition::Cleared, start))
        } else {
            self.raised_since = Some(start);
            Some((Transition::Raised, start))
        }
    }
}

/// Tension readings kept for the rate: the slope over this window (a frame-to-frame
/// difference at 200 Hz would be mostly noise).
pub const RATE_WINDOW_S: f64 = 0.1;

/// Watches one stream of tensions against limits.
pub struct AlarmMonitor {
    limits: Limits,
    latches: Vec<[Latch; 3]>,
    history: VecDeque<(f64, Vec<f64>)>,
    intervals: Vec<AlarmInterval>,
}

impl AlarmMonitor {
    pub fn new(limits: Limits) -> AlarmMonitor {
        let n = limits.per_tendon.len();
        AlarmMonitor {
            limits,
            latches: vec![[Latch::default(); 3]; n],
            history: VecDeque::new(),
            intervals: Vec::new(),
        }
    }

    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Takes the tensions of the frame at `time_s` (`None`: a frame without them)
    /// and returns the alarms it raised or cleared.
    pub fn update(&mut self, time_s: f64, tensions_n: Option<&[f64]>) -> Vec<AlarmEvent> {
        let Some(tensions) = tensions_n else {
            return Vec::new();
        };
        if tensions.len() != self.latches.len() || !time_s.is_finite() {
            return Vec::new();
        }
        if self.history.back().is_some_and(|(t, _)| time_s <= *t) {
            // Time went back (a looping replay): start the rate window afresh.
            self.history.clear();
        }
        self.history.push_back((time_s, tensions.to_vec()));
        while self
            .history
            .front()
            .is_some_and(|(t, _)| time_s - t > RATE_WINDOW_S + 1e-9)
        {
            self.history.pop_front();
        }
        let mut events = Vec::new();
        for i in 0..tensions.len() {
            let lim = self.limits.per_tendon[i];
            for kind in AlarmKind::ALL {
                if let Some(reading) = self.reading(i, kind, &lim, tensions[i]) {
                    if let Some(e) = self.step(i, kind, time_s, reading) {
                        events.push(e);
                    }
                }
            }
        }
        events
    }

    /// The value a limit is checked against, and whether it is beyond / back.
    fn reading(&self, i: usize, kind: AlarmKind, lim: &TendonLimits, t_n: f64) -> Option<Reading> {
        let h = self.limits.hysteresis_n;
        match kind {
            AlarmKind::MaxTension => lim.max_tension_n.map(|m| Reading {
                limit: m,
                value: t_n,
                beyond: t_n > m,
                back: t_n < m - h,
            }),
            AlarmKind::MinTension => lim.min_tension_n.map(|m| Reading {
                limit: m,
                value: t_n,
                beyond: t_n < m,
                back: t_n > m + h,
            }),
            AlarmKind::Rate => {
                let m = lim.max_rate_n_per_s?;
                let rate = self.rate_n_per_s(i)?;
                Some(Reading {
                    limit: m,
                    value: rate,
                    beyond: rate.abs() > m,
                    back: rate.abs() < m * RATE_CLEAR_FRACTION,
                })
            }
        }
    }

    /// Least-squares slope of tendon `i` over the window; `None` until the window
    /// spans half its length.
    fn rate_n_per_s(&self, i: usize) -> Option<f64> {
        let (t0, _) = self.history.front()?;
        let (t1, _) = self.history.back()?;
        if t1 - t0 < RATE_WINDOW_S / 2.0 {
            return None;
        }
        let k = self.history.len() as f64;
        let mean_t = self.history.iter().map(|(t, _)| t).sum::<f64>() / k;
        let mean_v = self.history.iter().map(|(_, v)| v[i]).sum::<f64>() / k;
        let (mut stt, mut stv) = (0.0, 0.0);
        for (t, v) in &self.history {
            stt += (t - mean_t).powi(2);
            stv += (t - mean_t) * (v[i] - mean_v);
        }
        (stt > 0.0).then(|| stv / stt)
    }

    fn step(&mut self, i: usize, kind: AlarmKind, time_s: f64, r: Reading) -> Option<AlarmEvent> {
        let hold = self.limits.min_duration_s;
        let latch = &mut self.latches[i][kind as usize];
        let raised_before = latch.raised_since.is_some();
        let transition = latch.step(time_s, r.beyond, r.back, hold);
        let tendon = i + 1;
        let value = match kind {
            AlarmKind::Rate => r.value.abs(),
            _ => r.value,
        };
        let open = self
            .intervals
            .iter_mut()
            .rev()
            .find(|v| v.tendon == tendon && v.kind == kind && v.until_s.is_none());
        let Some((event, at)) = transition else {
            if let (true, Some(open)) = (raised_before, open) {
                open.worst = match kind {
                    AlarmKind::MinTension => open.worst.min(value),
                    _ => open.worst.max(value),
                };
            }
            return None;
        };
        let since_s = match (event, open) {
            (Transition::Raised, _) => {
                self.intervals.push(AlarmInterval {
                    tendon,
                    kind,
                    since_s: at,
                    until_s: None,
                    worst: value,
                });
                at
            }
            (Transition::Cleared, Some(open)) => {
                open.until_s = Some(at);
                open.since_s
            }
            (Transition::Cleared, None) => at,
        };
        Some(AlarmEvent {
            event,
            tendon,
            kind,
            time_s: at,
            since_s,
            limit: r.limit,
            value: r.value,
        })
    }

    /// The alarms raised now, by tendon then kind.
    pub fn active(&self) -> Vec<ActiveAlarm> {
        let mut out = Vec::new();
        for (i, latches) in self.latches.iter().enumerate() {
            for kind in AlarmKind::ALL {
                if let Some(since_s) = latches[kind as usize].raised_since {
                    out.push(ActiveAlarm {
                        tendon: i + 1,
                        kind,
                        since_s,
                    });
                }
            }
        }
        out
    }

    /// Every alarm so far, raise to clear (open ones last-known).
    pub fn intervals(&self) -> &[AlarmInterval] {
        &self.intervals
    }
}

/// One limit's check on one frame.
#[derive(Debug, Clone, Copy)]
struct Reading {
    limit: f64,
    value: f64,
    beyond: bool,
    back: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits(max: Option<f64>, min: Option<f64>, rate: Option<f64>) -> Limits {
        Limits {
            per_tendon: vec![
                TendonLimits {
                    max_tension_n: max,
                    min_tension_n: min,
                    max_rate_n_per_s: rate,
                };
                2
            ],
            hysteresis_n: 0.3,
            min_duration_s: 0.05,
        }
    }

    /// Feeds tendon 1 the samples (tendon 2 stays at 5 N) at 200 Hz.
    fn run(m: &mut AlarmMonitor, samples: impl Iterator<Item = f64>) -> Vec<AlarmEvent> {
        let mut events = Vec::new();
        for (k, v) in samples.enumerate() {
            events.extend(m.update(k as f64 / 200.0, Some(&[v, 5.0])));
        }
        events
    }

    #[test]
    fn a_noisy_crossing_raises_once_and_clears_once() {
        let mut m = AlarmMonitor::new(limits(Some(12.0), None, None));
        // 0.5 s up through 12 N and 0.5 s back down, with ±0.25 N of alternating noise
        // that crosses the limit on every other frame near it.
        let ramp = (0..400).map(|k| {
            let t = k as f64 / 200.0;
            let base = if t < 1.0 {
                10.0 + 4.0 * t
            } else {
                18.0 - 4.0 * t
            };
            base + if k % 2 == 0 { 0.25 } else { -0.25 }
        });
        let events = run(&mut m, ramp);
        assert_eq!(events.len(), 2, "{events:?}");
        assert_eq!(events[0].event, Transition::Raised);
        assert_eq!(events[1].event, Transition::Cleared);
        assert!(events
            .iter()
            .all(|e| e.tendon == 1 && e.kind == AlarmKind::MaxTension));
        // The ramp is 10 + 4t up to 14 N at t = 1 s, then 18 − 4t. With ±0.25 N it stays
        // above 12 N from base 12.25 N (t = 0.5625 s), and below 11.7 N from base
        // 11.45 N (t = 1.6375 s); each within a frame (5 ms), as the noise's sign falls.
        assert!(
            (0.5575..0.5676).contains(&events[0].time_s),
            "{}",
            events[0].time_s
        );
        assert!(
            (1.6325..1.6426).contains(&events[1].time_s),
            "{}",
            events[1].time_s
        );
        assert_eq!(events[1].since_s, events[0].time_s);
        let iv = m.intervals();
        assert_eq!(iv.len(), 1);
        assert!((iv[0].worst - 14.25).abs() < 0.05, "{:?}", iv[0]);
        assert!(m.active().is_empty());
    }

    #[test]
    fn a_blip_shorter_than_the_minimum_duration_raises_nothing() {
        let mut m = AlarmMonitor::new(limits(Some(12.0), Some(0.5), None));
        let blip = (0..100).map(|k| if (40..48).contains(&k) { 13.0 } else { 6.0 });
        assert!(run(&mut m, blip).is_empty());
        let mut m = AlarmMonitor::new(limits(Some(12.0), Some(0.5), None));
        let slack = (0..100).map(|k| if k >= 30 { 0.1 } else { 6.0 });
        let events = run(&mut m, slack);
        assert_eq!(events.len(), 1);
        assert_eq!(events[0].kind, AlarmKind::MinTension);
        assert!((events[0].time_s - 0.15).abs() < 1e-9);
        assert_eq!(
            m.active(),
            vec![ActiveAlarm {
                tendon: 1,
                kind: AlarmKind::MinTension,
                since_s: 0.15
            }]
        );
    }

    #[test]
    fn the_rate_is_the_slope_over_its_window_and_gaps_change_nothing() {
        let mut m = AlarmMonitor::new(limits(None, None, Some(30.0)));
        // 20 N/s, then 40 N/s from t = 0.5 s, then flat from t = 1 s.
        let mut v = 0.0;
        let mut events = Vec::new();
        for k in 0..300 {
            let t = k as f64 / 200.0;
            v += if t < 0.5 {
                0.1
            } else if t < 1.0 {
                0.2
            } else {
                0.0
            };
            // Every tenth frame has no tensions.
            let reading = [v, 5.0];
            events.extend(m.update(t, (k % 10 != 3).then_some(&reading[..])));
        }
        assert_eq!(events.len(), 2, "{events:?}");
        assert!(events.iter().all(|e| e.kind == AlarmKind::Rate));
        // The window's slope passes 30 N/s ~0.05 s after the step, and drops under 24 N/s
        // ~0.06 s after the flat start.
        assert!(
            (0.52..0.62).contains(&events[0].time_s),
            "{}",
            events[0].time_s
        );
        assert!(
            (1.03..1.12).contains(&events[1].time_s),
            "{}",
            events[1].time_s
        );
        assert!((events[0].value - 40.0).abs() < 8.0, "{}", events[0].value);
    }
}
