//! Service counters and latency histograms, exposed in Prometheus' text format by
//! `prometheus-client`.

use crate::monitor::{AlarmEvent, AlarmKind, Transition};
use prometheus_client::encoding::text::encode;
use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{exponential_buckets, Histogram};
use prometheus_client::registry::Registry;

/// Pipeline stages, in the order of [`crate::pipeline::Timings`].
pub const STAGES: [&str; 5] = ["segment", "stereo", "fit", "model", "total"];

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct ReasonLabel {
    reason: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct AlarmLabel {
    /// 1-based.
    tendon: String,
    kind: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct StageLabel {
    stage: &'static str,
}

fn alarm_label(tendon: usize, kind: AlarmKind) -> AlarmLabel {
    AlarmLabel {
        tendon: tendon.to_string(),
        kind: kind.as_str(),
    }
}

/// 10 µs to ~80 ms in factors of two: a stage takes tens of µs, a frame 1–3 ms.
fn latency_histogram() -> Histogram {
    Histogram::new(exponential_buckets(10e-6, 2.0, 14))
}

/// Everything `/metrics` reports; cheap to update from the pipeline thread and the
/// WebSocket tasks (atomics inside).
pub struct Metrics {
    registry: Registry,
    frames_processed: Counter,
    failures: Family<ReasonLabel, Counter>,
    stage_seconds: Family<StageLabel, Histogram, fn() -> Histogram>,
    alarms_active: Family<AlarmLabel, Gauge>,
    alarms_total: Family<AlarmLabel, Counter>,
    pub clients: Gauge,
    pub dropped_messages: Counter,
    pub stalled_disconnects: Counter,
    pub messages_sent: Counter,
}

impl Default for Metrics {
    fn default() -> Self {
        let frames_processed = Counter::default();
        let failures = Family::<ReasonLabel, Counter>::default();
        let stage_seconds: Family<StageLabel, Histogram, fn() -> Histogram> =
            Family::new_with_constructor(latency_histogram);
        let alarms_active = Family::<AlarmLabel, Gauge>::default();
        let alarms_total = Family::<AlarmLabel, Counter>::default();
        let clients = Gauge::default();
        let dropped_messages = Counter::default();
        let stalled_disconnects = Counter::default();
        let messages_sent = Counter::default();
        let mut registry = Registry::default();
        // Counters get their `_total` suffix from the encoder.
        registry.register(
            "tendonscope_frames_processed",
            "Stereo frames processed",
            frames_processed.clone(),
        );
        registry.register(
            "tendonscope_frame_failures",
            "Frames without an estimate, by reason",
            failures.clone(),
        );
        registry.register(
            "tendonscope_stage_latency_seconds",
            "Pipeline latency per stage",
            stage_seconds.clone(),
        );
        registry.register(
            "tendonscope_alarms_active",
            "Alarms raised now (1) or not (0), by tendon (1-based) and kind",
            alarms_active.clone(),
        );
        registry.register(
            "tendonscope_alarms",
            "Alarms raised since the start, by tendon (1-based) and kind",
            alarms_total.clone(),
        );
        registry.register(
            "tendonscope_ws_clients",
            "Connected WebSocket clients",
            clients.clone(),
        );
        registry.register(
            "tendonscope_ws_dropped_messages",
            "Messages skipped for slow WebSocket clients",
            dropped_messages.clone(),
        );
        registry.register(
            "tendonscope_ws_stalled_disconnects",
            "WebSocket clients disconnected for not reading",
            stalled_disconnects.clone(),
        );
        registry.register(
            "tendonscope_ws_messages_sent",
            "Messages sent to WebSocket clients",
            messages_sent.clone(),
        );
        Metrics {
            registry,
            frames_processed,
            failures,
            stage_seconds,
            alarms_active,
            alarms_total,
            clients,
            dropped_messages,
            stalled_disconnects,
            messages_sent,
        }
    }
}

impl Metrics {
    pub fn frame_processed(&self) {
        self.frames_processed.inc();
    }

    pub fn failure(&self, reason: &'static str) {
        self.failures.get_or_create(&ReasonLabel { reason }).inc();
    }

    /// Records one frame's stage latencies (µs, in [`STAGES`] order).
    pub fn stages(&self, us: [f64; 5]) {
        for (stage, v) in STAGES.iter().zip(us) {
            self.stage_seconds
                .get_or_create(&StageLabel { stage })
                .observe(v * 1e-6);
        }
    }

    /// The Prometheus text exposition.
    /// Every limit the robot has, at 0, so that the gauges exist before any alarm.
    pub fn alarm_limits(&self, limits: &crate::model::Limits) {
        for (i, t) in limits.per_tendon.iter().enumerate() {
            let kinds = [
                (t.max_tension_n.is_some(), AlarmKind::MaxTension),
                (t.min_tension_n.is_some(), AlarmKind::MinTension),
                (t.max_rate_n_per_s.is_some(), AlarmKind::Rate),
            ];
            for (_, kind) in kinds.iter().filter(|(set, _)| *set) {
                let label = alarm_label(i + 1, *kind);
                self.alarms_active.get_or_create(&label).set(0);
                let _ = self.alarms_total.get_or_create(&label);
            }
        }
    }

    /// A raise or clear of one alarm.
    pub fn alarm(&self, e: &AlarmEvent) {
        let label = alarm_label(e.tendon, e.kind);
        match e.event {
            Transition::Raised => {
                self.alarms_active.get_or_create(&label).set(1);
                self.alarms_total.get_or_create(&label).inc();
            }
            Transition::Cleared => {
                self.alarms_active.get_or_create(&label).set(0);
            }
        }
    }

    pub fn render(&self) -> String {
        let mut out = String::new();
        // Writing into a String cannot fail.
        let _ = encode(&mut out, &self.registry);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alarm_gauges_follow_raises_and_clears() {
        use crate::monitor::{AlarmEvent, AlarmKind, Transition};
        let m = Metrics::default();
        let mut limits = crate::model::Limits::none(2);
        limits.per_tendon[1].max_tension_n = Some(12.0);
        m.alarm_limits(&limits);
        let event = |event| AlarmEvent {
            event,
            tendon: 2,
            kind: AlarmKind::MaxTension,
            time_s: 1.0,
            since_s: 1.0,
            limit: 12.0,
            value: 12.5,
        };
        let gauge = |text: &str| {
            text.contains("tendonscope_alarms_active{tendon=\"2\",kind=\"max_tension\"} 1")
        };
        assert!(!gauge(&m.render()) && !m.render().contains("tendon=\"1\""));
        m.alarm(&event(Transition::Raised));
        assert!(gauge(&m.render()));
        m.alarm(&event(Transition::Cleared));
        m.alarm(&event(Transition::Raised));
        let text = m.render();
        assert!(gauge(&text), "{text}");
        assert!(
            text.contains("tendonscope_alarms_total{tendon=\"2\",kind=\"max_tension\"} 2"),
            "{text}"
        );
        m.alarm(&event(Transition::Cleared));
        assert!(!gauge(&m.render()));
    }

    #[test]
    fn counts_failures_and_buckets_latencies() {
        let m = Metrics::default();
        m.frame_processed();
        m.frame_processed();
        m.failure("no_catheter");
        m.stages([30.0, 5.0, 900.0, 2.0, 1500.0]);
        m.clients.inc();
        let text = m.render();
        assert!(
            text.contains("tendonscope_frames_processed_total 2"),
            "{text}"
        );
        assert!(
            text.contains("tendonscope_frame_failures_total{reason=\"no_catheter\"} 1"),
            "{text}"
        );
        // 900 µs lies in the bucket ending at 10 µs · 2⁷ = 1.28 ms, not in the one before.
        assert!(
            text.contains(
                "tendonscope_stage_latency_seconds_bucket{le=\"0.00128\",stage=\"fit\"} 1"
            ) || text.contains(
                "tendonscope_stage_latency_seconds_bucket{stage=\"fit\",le=\"0.00128\"} 1"
            ),
            "{text}"
        );
        assert!(text.contains("tendonscope_ws_clients 1"), "{text}");
    }
}
