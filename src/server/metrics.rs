//! Service counters, rendered as Prometheus text.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::Mutex;

#[derive(Default)]
pub struct Metrics {
    pub frames_processed: AtomicU64,
    pub failures: Mutex<BTreeMap<&'static str, u64>>,
    pub clients: AtomicI64,
    pub dropped_messages: AtomicU64,
    pub stalled_disconnects: AtomicU64,
    pub messages_sent: AtomicU64,
    /// Sums (µs) and count of per-stage latencies.
    pub stage_us: Mutex<[f64; 5]>,
    pub stage_count: AtomicU64,
    /// Latency from capture to the estimate being published (µs), sum.
    pub publish_us: Mutex<f64>,
}

pub const STAGES: [&str; 5] = ["segment", "stereo", "fit", "model", "total"];

impl Metrics {
    pub fn failure(&self, reason: &'static str) {
        if let Ok(mut m) = self.failures.lock() {
            *m.entry(reason).or_default() += 1;
        }
    }

    pub fn stages(&self, us: [f64; 5]) {
        if let Ok(mut s) = self.stage_us.lock() {
            for (a, b) in s.iter_mut().zip(us) {
                *a += b;
            }
        }
        self.stage_count.fetch_add(1, Ordering::Relaxed);
    }

    pub fn render(&self) -> String {
        let mut out = String::new();
        let mut line = |name: &str, help: &str, kind: &str, body: String| {
            out.push_str(&format!(
                "# HELP {name} {help}\n# TYPE {name} {kind}\n{body}"
            ));
        };
        line(
            "tendonscope_frames_processed_total",
            "Stereo frames processed.",
            "counter",
            format!(
                "tendonscope_frames_processed_total {}\n",
                self.frames_processed.load(Ordering::Relaxed)
            ),
        );
        let fails = self.failures.lock().map(|m| m.clone()).unwrap_or_default();
        let mut body = String::new();
        for (k, v) in &fails {
            body.push_str(&format!(
                "tendonscope_frame_failures_total{{reason=\"{k}\"}} {v}\n"
            ));
        }
        line(
            "tendonscope_frame_failures_total",
            "Frames without an estimate, by reason.",
            "counter",
            body,
        );
        let n = self.stage_count.load(Ordering::Relaxed).max(1) as f64;
        let s = self.stage_us.lock().map(|s| *s).unwrap_or_default();
        let mut body = String::new();
        for (name, v) in STAGES.iter().zip(s) {
            body.push_str(&format!(
                "tendonscope_stage_latency_seconds_mean{{stage=\"{name}\"}} {:.9}\n",
                v / n * 1e-6
            ));
        }
        line(
            "tendonscope_stage_latency_seconds_mean",
            "Mean pipeline latency per stage.",
            "gauge",
            body,
        );
        line(
            "tendonscope_ws_clients",
            "Connected WebSocket clients.",
            "gauge",
            format!(
                "tendonscope_ws_clients {}\n",
                self.clients.load(Ordering::Relaxed)
            ),
        );
        line(
            "tendonscope_ws_dropped_messages_total",
            "Messages skipped for slow WebSocket clients.",
            "counter",
            format!(
                "tendonscope_ws_dropped_messages_total {}\n",
                self.dropped_messages.load(Ordering::Relaxed)
            ),
        );
        line(
            "tendonscope_ws_stalled_disconnects_total",
            "WebSocket clients disconnected for not reading.",
            "counter",
            format!(
                "tendonscope_ws_stalled_disconnects_total {}\n",
                self.stalled_disconnects.load(Ordering::Relaxed)
            ),
        );
        line(
            "tendonscope_ws_messages_sent_total",
            "Messages sent to WebSocket clients.",
            "counter",
            format!(
                "tendonscope_ws_messages_sent_total {}\n",
                self.messages_sent.load(Ordering::Relaxed)
            ),
        );
        out
    }
}
