//! HTTP and WebSocket routes. Errors are `{"error": "…"}` with 400 (bad JSON or
//! multipart), 413 (too large), 422 (unreachable configuration).

use super::{AppState, FRAMES_BODY_LIMIT, JSON_BODY_LIMIT};
use crate::model::{Configuration, ModelError};
use crate::pipeline::Estimate;
use crate::vision::image::GreyFrame;
use crate::vision::io::{decode_grey_bounded, header_dimensions, ImageError};
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{DefaultBodyLimit, Multipart, Query, State};
use axum::http::{header, StatusCode};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use futures_util::{SinkExt, StreamExt};
use serde::Deserialize;
use std::sync::Arc;
use tokio::sync::broadcast::error::RecvError;

const INDEX_HTML: &str = include_str!("assets/index.html");

/// The dashboard's files: path, content type, content. Vendored and pinned:
/// uPlot 1.6.32, three.js r170 (the last release with one minified module).
const ASSETS: [(&str, &str, &str); 4] = [
    (
        "/assets/app.js",
        "text/javascript",
        include_str!("assets/app.js"),
    ),
    (
        "/assets/uPlot.iife.min.js",
        "text/javascript",
        include_str!("assets/uPlot.iife.min.js"),
    ),
    (
        "/assets/uPlot.min.css",
        "text/css",
        include_str!("assets/uPlot.min.css"),
    ),
    (
        "/assets/three.module.min.js",
        "text/javascript",
        include_str!("assets/three.module.min.js"),
    ),
];

pub fn app(state: Arc<AppState>) -> Router {
    let mut router = Router::new().route("/", get(index));
    for (path, content_type, body) in ASSETS {
        router = router.route(
            path,
            get(move || async move { ([(header::CONTENT_TYPE, content_type)], body) }),
        );
    }
    router
        .route(
            "/health",
            get(|| async { Json(serde_json::json!({"status": "ok"})) }),
        )
        .route("/metrics", get(metrics))
        .route("/api/v1/robot", get(robot))
        .route(
            "/api/v1/tensions",
            post(tensions).layer(DefaultBodyLimit::max(JSON_BODY_LIMIT)),
        )
        .route("/api/v1/estimate/latest", get(latest))
        .route(
            "/api/v1/frames",
            post(frames).layer(DefaultBodyLimit::max(FRAMES_BODY_LIMIT)),
        )
        .route("/api/v1/frames/latest.jpg", get(latest_jpg))
        .route("/api/v1/stream", get(stream))
        .fallback(|| async { error(StatusCode::NOT_FOUND, "no such route".into()) })
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            super::access::require_token,
        ))
        .with_state(state)
}

/// The dashboard; opened with `?token=…`, its own asset and API requests carry it.
async fn index(State(s): State<Arc<AppState>>, q: axum::extract::RawQuery) -> Response {
    let token = super::access::request_token(&axum::http::HeaderMap::new(), q.0.as_deref());
    match (token, &s.access.token) {
        (Some(t), Some(_)) => {
            let enc: String =
                serde_urlencoded::to_string([("token", t.as_str())]).unwrap_or_default();
            let page = ASSETS
                .iter()
                .fold(INDEX_HTML.to_string(), |page, (path, _, _)| {
                    page.replace(&format!("\"{path}\""), &format!("\"{path}?{enc}\""))
                });
            Html(page).into_response()
        }
        _ => Html(INDEX_HTML).into_response(),
    }
}

fn error(status: StatusCode, message: String) -> Response {
    (status, Json(serde_json::json!({ "error": message }))).into_response()
}

async fn metrics(State(s): State<Arc<AppState>>) -> impl IntoResponse {
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        s.metrics.render(),
    )
}

async fn robot(State(s): State<Arc<AppState>>) -> Response {
    let r = s.model.robot();
    Json(serde_json::json!({
        "robot": r,
        "area_mm2": r.area_mm2(),
        "second_moment_mm4": r.second_moment_mm4(),
        "axial_stiffness_n": r.axial_stiffness_n(),
        "bending_stiffness_nmm2": r.bending_stiffness_nmm2(),
        "source": s.source_name,
        "limits": s.limits,
        "smoothing": s.smoothing.is_some(),
    }))
    .into_response()
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TensionsRequest {
    theta_deg: f64,
    phi_deg: f64,
    length_mm: f64,
}

impl TensionsRequest {
    /// Each number finite and within what a catheter can be: named by its field.
    fn validate(&self) -> Result<(), String> {
        let check = |name: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(format!(
                    "invalid {name}: must be a number in [{lo}, {hi}], got {v}"
                ))
            }
        };
        check("theta_deg", self.theta_deg, 0.0, 360.0)?;
        check("phi_deg", self.phi_deg, -3600.0, 3600.0)?;
        check("length_mm", self.length_mm, f64::MIN_POSITIVE, 1e5)
    }
}

async fn tensions(State(s): State<Arc<AppState>>, body: Result<Bytes, BytesRejection>) -> Response {
    let body = match body {
        Ok(b) => b,
        Err(e) => return error(e.status(), format!("request body: {}", e.body_text())),
    };
    let req: TensionsRequest = match serde_json::from_slice(&body) {
        Ok(r) => r,
        Err(e) => return error(StatusCode::BAD_REQUEST, format!("bad JSON: {e}")),
    };
    if let Err(e) = req.validate() {
        return error(StatusCode::UNPROCESSABLE_ENTITY, e);
    }
    let q = Configuration::from_degrees(req.theta_deg, req.phi_deg, req.length_mm);
    match s.model.report(&q) {
        Ok(r) => Json(r).into_response(),
        Err(e @ ModelError::Unreachable { .. }) | Err(e @ ModelError::InvalidInput { .. }) => {
            error(StatusCode::UNPROCESSABLE_ENTITY, e.to_string())
        }
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()),
    }
}

async fn latest(State(s): State<Arc<AppState>>) -> Response {
    let msg = s
        .latest
        .lock()
        .ok()
        .and_then(|l| l.as_ref().map(|l| l.message.clone()));
    match msg {
        Some(m) => (
            [(header::CONTENT_TYPE, "application/json")],
            m.as_str().to_string(),
        )
            .into_response(),
        None => error(
            StatusCode::SERVICE_UNAVAILABLE,
            "no frame processed yet".into(),
        ),
    }
}

/// Bytes of an upload enough for its header (PNG's IHDR and first IDAT, a JPEG's
/// SOF behind a modest EXIF block).
const HEADER_BYTES: usize = 64 * 1024;

/// Decodes an upload, refusing before decoding anything larger than the rig's image.
fn decode(bytes: &[u8], what: &str, max: (u32, u32)) -> Result<GreyFrame, Response> {
    decode_grey_bounded(bytes, max.0, max.1).map_err(|e| match e {
        ImageError::TooLarge { .. } => error(StatusCode::PAYLOAD_TOO_LARGE, format!("{what}: {e}")),
        ImageError::Unsupported => error(StatusCode::BAD_REQUEST, format!("{what}: {e}")),
        _ => error(
            StatusCode::BAD_REQUEST,
            format!("{what}: not an image OpenCV can decode"),
        ),
    })
}

/// A stereo pair uploaded as multipart fields `left` and `right` → its estimate.
async fn frames(
    State(s): State<Arc<AppState>>,
    mp: Result<Multipart, axum::extract::multipart::MultipartRejection>,
) -> Response {
    let mut mp = match mp {
        Ok(m) => m,
        Err(e) => return error(e.status(), format!("multipart: {}", e.body_text())),
    };
    let (mut left, mut right) = (None, None);
    let max = (s.pipeline.rig().image_width, s.pipeline.rig().image_height);
    loop {
        match mp.next_field().await {
            Ok(Some(mut f)) => {
                let name = f.name().unwrap_or("").to_string();
                // Read chunk by chunk: an image whose header already says it is too
                // large is refused before the rest of it is even received.
                let mut data = Vec::new();
                let mut checked = false;
                loop {
                    match f.chunk().await {
                        Ok(Some(c)) => data.extend_from_slice(&c),
                        Ok(None) => break,
                        Err(e) => {
                            return error(
                                e.status(),
                                format!("multipart field {name}: {}", e.body_text()),
                            )
                        }
                    }
                    if !checked && data.len() >= HEADER_BYTES {
                        checked = true;
                        if let Some((w, h)) = header_dimensions(&data) {
                            if w > max.0 || h > max.1 {
                                let e = ImageError::TooLarge {
                                    width: w,
                                    height: h,
                                    max_width: max.0,
                                    max_height: max.1,
                                };
                                return error(
                                    StatusCode::PAYLOAD_TOO_LARGE,
                                    format!("{name}: {e}"),
                                );
                            }
                        }
                    }
                }
                let data = Bytes::from(data);
                match name.as_str() {
                    "left" => left = Some(data),
                    "right" => right = Some(data),
                    other => {
                        return error(
                            StatusCode::BAD_REQUEST,
                            format!(
                                "unexpected multipart field {other:?} (expected left and right)"
                            ),
                        )
                    }
                }
            }
            Ok(None) => break,
            Err(e) => return error(e.status(), format!("multipart: {}", e.body_text())),
        }
    }
    let (Some(l), Some(r)) = (left, right) else {
        return error(
            StatusCode::BAD_REQUEST,
            "multipart needs both fields `left` and `right`".into(),
        );
    };
    // Receiving and the header checks cost no CPU to speak of: every upload gets
    // them, so an oversized one is refused at once however many arrive. Decoding and
    // measuring are what would starve the pipeline thread: only so many at a time.
    let Ok(_permit) = s.frame_posts.clone().try_acquire_owned() else {
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            [(header::RETRY_AFTER, "1")],
            Json(serde_json::json!({
                "error": format!("{} frame uploads are already being processed; retry", super::CONCURRENT_FRAME_POSTS)
            })),
        )
            .into_response();
    };
    let (l, r) = match (decode(&l, "left", max), decode(&r, "right", max)) {
        (Ok(l), Ok(r)) => (l, r),
        (Err(e), _) | (_, Err(e)) => return e,
    };
    let pipe = s.pipeline.clone();
    let captured = super::unix_ms();
    let est: Result<Estimate, _> =
        tokio::task::spawn_blocking(move || pipe.process(l.view(), r.view())).await;
    match est {
        Ok(e) => Json(super::StreamMessage {
            frame: 0,
            time_s: 0.0,
            captured_unix_ms: captured,
            processed_unix_ms: super::unix_ms(),
            estimate: &e,
            // A posted frame is measured on its own, outside the watched stream.
            alarms: &[],
            smoothed: None,
        })
        .into_response(),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()),
    }
}

/// The latest left view with the traced centreline (green) and the fitted arc (red).
async fn latest_jpg(State(s): State<Arc<AppState>>) -> Response {
    let snapshot = s.latest.lock().ok().and_then(|l| {
        l.as_ref()
            .and_then(|l| l.images.clone().map(|g| (g, l.estimate.clone())))
    });
    let Some((images, est)) = snapshot else {
        return error(
            StatusCode::SERVICE_UNAVAILABLE,
            "no frame processed yet".into(),
        );
    };
    let pipe = s.pipeline.clone();
    let jpg = tokio::task::spawn_blocking(move || {
        crate::export::overlay::overlay(pipe.rig(), &images.left, &est)
    })
    .await;
    match jpg {
        Ok(Ok(bytes)) => (
            [
                (header::CONTENT_TYPE, "image/jpeg"),
                (header::CACHE_CONTROL, "no-store"),
            ],
            bytes,
        )
            .into_response(),
        Ok(Err(e)) => error(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()),
    }
}

/// A client whose send has not completed for this long (its socket buffers, megabytes
/// on loopback, full the whole time) is disconnected as stalled.
const STALLED_AFTER: std::time::Duration = std::time::Duration::from_secs(5);

#[derive(Deserialize)]
struct StreamQuery {
    /// Highest message rate this client wants (Hz); default: every frame.
    hz: Option<f64>,
}

async fn stream(
    State(s): State<Arc<AppState>>,
    Query(q): Query<StreamQuery>,
    headers: axum::http::HeaderMap,
    ws: WebSocketUpgrade,
) -> Response {
    if !s.access.allows_origin(&headers) {
        return error(
            StatusCode::FORBIDDEN,
            "WebSocket from a foreign Origin (allow it with --allow-origin)".into(),
        );
    }
    if let Some(hz) = q.hz {
        if !(hz > 0.0 && hz.is_finite()) {
            return error(
                StatusCode::BAD_REQUEST,
                format!("hz must be a positive number, got {hz}"),
            );
        }
    }
    let min_gap_ms = q.hz.map(|hz| 1000.0 / hz).unwrap_or(0.0);
    ws.on_upgrade(move |socket| client(socket, s, min_gap_ms))
}

/// One WebSocket client: forwards shared, pre-encoded messages; skips (and counts)
/// what it fell behind on; closes cleanly on server shutdown.
async fn client(socket: WebSocket, s: Arc<AppState>, min_gap_ms: f64) {
    let m = &s.metrics;
    m.clients.inc();
    let mut rx = s.tx.subscribe();
    let mut shutdown = s.shutdown.clone();
    let (mut sink, mut incoming) = socket.split();
    let mut last_sent = f64::MIN;
    loop {
        tokio::select! {
            msg = rx.recv() => match msg {
                Ok(out) => {
                    let now = super::unix_ms();
                    if !out.always {
                        if now - last_sent + 0.5 < min_gap_ms {
                            continue;
                        }
                        last_sent = now;
                    }
                    match tokio::time::timeout(STALLED_AFTER, sink.send(Message::Text(out.text))).await {
                        Ok(Ok(())) => {
                            m.messages_sent.inc();
                        }
                        Ok(Err(_)) => break,
                        Err(_) => {
                            // Its socket buffers have been full for seconds: a stalled
                            // reader. Count what it missed and let it go.
                            m.dropped_messages.inc_by(rx.len() as u64);
                            m.stalled_disconnects.inc();
                            break;
                        }
                    }
                }
                Err(RecvError::Lagged(n)) => {
                    m.dropped_messages.inc_by(n);
                }
                Err(RecvError::Closed) => break,
            },
            inc = incoming.next() => match inc {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
                Some(Ok(_)) => {}
            },
            changed = shutdown.changed() => {
                let stopping = changed.is_err() || *shutdown.borrow();
                if !stopping {
                    continue;
                }
                let _ = sink.send(Message::Close(Some(CloseFrame { code: 1001, reason: "server shutting down".into() }))).await;
                break;
            }
        }
    }
    m.clients.dec();
}
