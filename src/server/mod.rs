//! The live service: a pipeline thread off the async runtime publishes every
//! estimate once, encoded once, to every WebSocket client through a bounded
//! broadcast channel; a slow client skips messages (counted) and never holds back the
//! others. Routes are built by [`app`] so tests can call them without a port.

mod access;
pub mod foxglove;
mod metrics;
mod routes;

pub use access::Access;

pub use metrics::Metrics;

use crate::model::{Limits, LoadModel};
use crate::monitor::{ActiveAlarm, AlarmEvent, Monitor, Observed, Smoothed, SmoothingOptions};
use crate::pipeline::{Estimate, MotionLimits, Pipeline, Status, Tracker};
use crate::source::live::Source;
use crate::vision::image::StereoFrame;
use axum::extract::ws::Utf8Bytes;
use serde::Serialize;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use tokio::sync::{broadcast, watch};

/// Messages buffered per WebSocket client before it starts skipping: 1.25 s at 200 Hz.
pub const STREAM_BUFFER: usize = 250;
/// Request body limits: a pair of uncompressed 2-megapixel images fits.
pub const FRAMES_BODY_LIMIT: usize = 16 * 1024 * 1024;
pub const JSON_BODY_LIMIT: usize = 64 * 1024;

/// The latest processed frame, for `/api/v1/estimate/latest` and the overlay image.
pub struct Latest {
    pub message: Utf8Bytes,
    pub estimate: Estimate,
    /// The frame's images (shared with the source), for the overlay.
    pub images: Option<Arc<StereoFrame>>,
}

/// One message to every WebSocket client, encoded once.
#[derive(Clone)]
pub struct Outgoing {
    pub text: Utf8Bytes,
    /// Alarm raises and clears reach every client, whatever rate it asked for.
    pub always: bool,
}

/// How the service runs besides its source: who may use it, what it watches.
#[derive(Debug, Clone, Default)]
pub struct ServiceOptions {
    pub access: Access,
    /// Tension limits for the alarms (default: the robot file's).
    pub limits: Option<Limits>,
    /// Smooth the shape for the display and the alarms.
    pub smoothing: Option<SmoothingOptions>,
    /// Also serve the Foxglove WebSocket protocol on this address.
    pub foxglove: Option<SocketAddr>,
    /// Check each frame against the frames before it (`None`: no check).
    pub motion: Option<MotionLimits>,
    /// Start each frame's fit from the previous frame's shape.
    pub tracking: bool,
}

impl From<Access> for ServiceOptions {
    fn from(access: Access) -> Self {
        ServiceOptions {
            access,
            ..Default::default()
        }
    }
}

pub struct AppState {
    pub pipeline: Arc<Pipeline>,
    pub model: LoadModel,
    /// The limits the alarms watch (the robot's, or the command line's).
    pub limits: Limits,
    pub smoothing: Option<SmoothingOptions>,
    pub tx: broadcast::Sender<Outgoing>,
    pub latest: Mutex<Option<Latest>>,
    pub metrics: Metrics,
    pub shutdown: watch::Receiver<bool>,
    pub source_name: String,
    pub access: Access,
    /// Frame uploads decoded and processed at once; more wait for none (503).
    pub frame_posts: Arc<tokio::sync::Semaphore>,
    /// The live Foxglove view, when asked for.
    pub foxglove: Option<foxglove::FoxgloveLive>,
    /// The check against time and tracking of the live source.
    pub motion: Option<MotionLimits>,
    pub tracking: bool,
}

/// Frame uploads in flight at once: beyond this a post gets 503 (they would starve
/// the pipeline thread of cores).
pub const CONCURRENT_FRAME_POSTS: usize = 2;

/// One WebSocket / latest-estimate message (INTERFACES.md fields first).
#[derive(Serialize)]
pub struct StreamMessage<'a> {
    pub frame: u64,
    pub time_s: f64,
    /// Wall-clock time (ms since the Unix epoch) at which the source delivered the frame.
    pub captured_unix_ms: f64,
    pub processed_unix_ms: f64,
    #[serde(flatten)]
    pub estimate: &'a Estimate,
    /// The alarms raised now (empty without limits or alarms).
    pub alarms: &'a [ActiveAlarm],
    #[serde(skip_serializing_if = "Option::is_none")]
    pub smoothed: Option<&'a Smoothed>,
}

/// A raise or clear, sent as its own message (`{"event": "raised", …}`).
#[derive(Serialize)]
pub struct AlarmMessage<'a> {
    pub frame: u64,
    #[serde(flatten)]
    pub alarm: &'a AlarmEvent,
}

pub fn unix_ms() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64() * 1e3)
        .unwrap_or(0.0)
}

pub use routes::app;

/// Runs the pipeline over `source` on its own thread until `stop` is set, publishing
/// each estimate. Paced sources are replayed at their recorded timing.
pub fn spawn_worker(
    state: Arc<AppState>,
    mut source: Source,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let t0 = std::time::Instant::now();
        let mut first_time: Option<f64> = None;
        let mut frame = 0u64;
        let mut monitor = Monitor::new(&state.model, state.limits.clone(), state.smoothing);
        let mut tracker = Tracker::new(&state.pipeline, state.motion, state.tracking);
        while !stop.load(Ordering::Relaxed) {
            let Some(f) = source.next_frame() else { break };
            if source.paced() {
                let start = *first_time.get_or_insert(f.time_s);
                let due = std::time::Duration::from_secs_f64((f.time_s - start).max(0.0));
                if let Some(wait) = due.checked_sub(t0.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
            let captured = unix_ms();
            let (estimate, images) = match f.pair {
                Ok(pair) => {
                    let e = tracker.process(f.time_s, pair.left.view(), pair.right.view());
                    (e, Some(pair))
                }
                Err(e) => (Estimate::without_shape(e.into()), None),
            };
            let watched = monitor.observe(f.time_s, &estimate);
            publish(
                &state, frame, f.time_s, captured, estimate, &watched, images,
            );
            frame += 1;
        }
    })
}

/// Encodes an estimate once and hands it to every subscriber, after the alarm
/// raises and clears it made.
pub fn publish(
    state: &AppState,
    frame: u64,
    time_s: f64,
    captured_unix_ms: f64,
    estimate: Estimate,
    watched: &Observed,
    images: Option<Arc<StereoFrame>>,
) {
    let m = &state.metrics;
    m.frame_processed();
    if estimate.status != Status::Ok {
        m.failure(estimate.status.as_str());
    }
    let t = &estimate.timings;
    m.stages([t.segment_us, t.stereo_us, t.fit_us, t.model_us, t.total_us]);
    for alarm in &watched.events {
        m.alarm(alarm);
        let text = encode(&AlarmMessage { frame, alarm });
        // No receivers is fine: nobody is watching.
        let _ = state.tx.send(Outgoing { text, always: true });
    }
    let msg = StreamMessage {
        frame,
        time_s,
        captured_unix_ms,
        processed_unix_ms: unix_ms(),
        estimate: &estimate,
        alarms: &watched.alarms,
        smoothed: watched.smoothed.as_ref(),
    };
    let text = encode(&msg);
    if let Some(fx) = &state.foxglove {
        let stamp_ns = (captured_unix_ms * 1e6).max(0.0) as u64;
        let left = images.as_ref().map(|i| &i.left);
        fx.publish(
            stamp_ns,
            text.as_bytes(),
            &estimate,
            state.pipeline.rig(),
            state.model.robot(),
            left,
        );
    }
    let _ = state.tx.send(Outgoing {
        text: text.clone(),
        always: false,
    });
    if let Ok(mut l) = state.latest.lock() {
        *l = Some(Latest {
            message: text,
            estimate,
            images,
        });
    }
}

fn encode(msg: &impl Serialize) -> Utf8Bytes {
    Utf8Bytes::from(serde_json::to_string(msg).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}")))
}

/// A running service: its address, and the switch that shuts it down gracefully.
pub struct Running {
    pub addr: SocketAddr,
    pub state: Arc<AppState>,
    shutdown: watch::Sender<bool>,
    server: tokio::task::JoinHandle<std::io::Result<()>>,
    worker: std::thread::JoinHandle<()>,
    stop: Arc<AtomicBool>,
}

impl Running {
    /// Closes every WebSocket with a Close frame, stops accepting, stops the worker.
    pub async fn shutdown(self) -> anyhow::Result<()> {
        let _ = self.shutdown.send(true);
        self.server.await??;
        self.stop.store(true, Ordering::Relaxed);
        let w = self.worker;
        let _ = tokio::task::spawn_blocking(move || w.join()).await;
        if let Some(fx) = &self.state.foxglove {
            fx.stop().await;
        }
        Ok(())
    }
}

/// Binds `bind` (port 0 for an ephemeral one), starts the worker and the server,
/// open to every client (loopback tests).
pub async fn start(
    pipeline: Pipeline,
    source: Source,
    source_name: String,
    bind: SocketAddr,
) -> anyhow::Result<Running> {
    start_with(
        pipeline,
        source,
        source_name,
        bind,
        ServiceOptions::default(),
    )
    .await
}

/// [`start`] with access rules (a token, allowed Origins) and what to watch.
pub async fn start_with(
    pipeline: Pipeline,
    source: Source,
    source_name: String,
    bind: SocketAddr,
    options: impl Into<ServiceOptions>,
) -> anyhow::Result<Running> {
    let options = options.into();
    let (shutdown, shutdown_rx) = watch::channel(false);
    let (tx, _) = broadcast::channel(STREAM_BUFFER);
    let model = pipeline.model().clone();
    let limits = options
        .limits
        .unwrap_or_else(|| model.robot().limits.clone());
    let metrics = Metrics::default();
    metrics.alarm_limits(&limits);
    let foxglove = match options.foxglove {
        Some(addr) => Some(
            foxglove::FoxgloveLive::start(addr)
                .await
                .map_err(|e| anyhow::anyhow!(e))?,
        ),
        None => None,
    };
    let state = Arc::new(AppState {
        pipeline: Arc::new(pipeline),
        model,
        limits,
        smoothing: options.smoothing,
        motion: options.motion,
        tracking: options.tracking,
        tx,
        latest: Mutex::new(None),
        metrics,
        shutdown: shutdown_rx.clone(),
        source_name,
        access: options.access,
        frame_posts: Arc::new(tokio::sync::Semaphore::new(CONCURRENT_FRAME_POSTS)),
        foxglove,
    });
    let listener = tokio::net::TcpListener::bind(bind)
        .await
        .map_err(|e| anyhow::anyhow!("cannot bind {bind}: {e}"))?;
    let addr = listener.local_addr()?;
    // Small messages at 200 Hz: without TCP_NODELAY, Nagle + delayed ACKs add ~40 ms.
    use axum::serve::ListenerExt;
    let listener = listener.tap_io(|tcp| {
        if let Err(e) = tcp.set_nodelay(true) {
            tracing::warn!("cannot set TCP_NODELAY: {e}");
        }
    });
    let stop = Arc::new(AtomicBool::new(false));
    let worker = spawn_worker(state.clone(), source, stop.clone());
    let mut rx = shutdown_rx;
    let serving = axum::serve(listener, app(state.clone())).with_graceful_shutdown(async move {
        let _ = rx.wait_for(|v| *v).await;
    });
    let server = tokio::spawn(async move { serving.await });
    Ok(Running {
        addr,
        state,
        shutdown,
        server,
        worker,
        stop,
    })
}

/// Serves until Ctrl-C or SIGTERM; prints the address it bound.
pub async fn serve(
    pipeline: Pipeline,
    source: Source,
    source_name: String,
    bind: SocketAddr,
    options: ServiceOptions,
) -> anyhow::Result<()> {
    let running = start_with(pipeline, source, source_name, bind, options).await?;
    let addr = running.addr;
    println!(
        "tendonscope serving {} on http://{addr}/  (dashboard; stream ws://{addr}/api/v1/stream)",
        running.state.source_name
    );
    if let Some(fx) = &running.state.foxglove {
        println!(
            "Foxglove WebSocket on ws://{}  (subprotocol foxglove.sdk.v1)",
            fx.addr
        );
    }
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
        tokio::select! {
            _ = ctrl_c => {},
            _ = term.recv() => {},
        }
    }
    #[cfg(not(unix))]
    ctrl_c.await?;
    eprintln!("tendonscope: shutting down");
    running.shutdown().await
}
