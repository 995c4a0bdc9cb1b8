//! The live service against a real server on an ephemeral port: every endpoint, the
//! error codes, and WebSocket messages with the fields INTERFACES.md fixes.

use futures_util::StreamExt;
use std::time::Duration;
use tendonscope::model::{LoadModel, Robot};
use tendonscope::pipeline::{Pipeline, PipelineOptions};
use tendonscope::server::{start, Running};
use tendonscope::source::live::Source;
use tendonscope::source::recording::Recording;
use tendonscope::vision::Rig;

async fn server(robot_file: &str) -> Running {
    server_with(robot_file, tendonscope::server::Access::default()).await
}

/// The paper grid replayed on an ephemeral loopback port, with access rules.
async fn server_with(robot_file: &str, access: tendonscope::server::Access) -> Running {
    let rec = Recording::open(crate::crate_path("fixtures/paper-grid")).unwrap();
    let rig = Rig::load(crate::crate_path("fixtures/paper-grid/rig.yaml")).unwrap();
    let robot = Robot::from_file(crate::crate_path(robot_file)).unwrap();
    let pipe = Pipeline::new(rig, LoadModel::new(robot), PipelineOptions::default()).unwrap();
    tendonscope::server::start_with(
        pipe,
        Source::replay(&rec, true),
        "test".into(),
        "127.0.0.1:0".parse().unwrap(),
        access,
    )
    .await
    .unwrap()
}

/// Body of a GET as text.
async fn get_text(c: &reqwest::Client, url: String) -> String {
    c.get(url).send().await.unwrap().text().await.unwrap()
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

/// Fields every streamed or latest frame carries (INTERFACES.md).
const FRAME_FIELDS: [&str; 8] = [
    "frame",
    "time_s",
    "captured_unix_ms",
    "status",
    "theta_deg",
    "phi_deg",
    "length_mm",
    "tensions_n",
];

#[test]
fn http_endpoints_and_errors() {
    rt().block_on(async {
        let s = server("calib/robot.yaml").await;
        let base = format!("http://{}", s.addr);
        let c = reqwest::Client::new();
        let health: serde_json::Value = c
            .get(format!("{base}/health"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        assert_eq!(health, serde_json::json!({"status": "ok"}));

        // Tensions: the worked value of MODEL-NOTES.md.
        let r = c
            .post(format!("{base}/api/v1/tensions"))
            .body(r#"{"theta_deg":50,"phi_deg":30,"length_mm":157}"#)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        let v: serde_json::Value = r.json().await.unwrap();
        let t = crate::f64s(&v["tensions_n"]);
        for (g, w) in t.iter().zip([7.1802, 5.4675, -0.9245, 0.7882]) {
            assert!((g - w).abs() < 1e-3);
        }
        assert_eq!(v["slack"][2], true);
        // Bad JSON → 400, invalid → 422, too large → 413, each with {"error": …}.
        for (body, code) in [
            (r#"{"theta_deg":50,"#.to_string(), 400),
            (
                r#"{"theta_deg":"x","phi_deg":0,"length_mm":1}"#.to_string(),
                400,
            ),
            (
                r#"{"theta_deg":-5,"phi_deg":0,"length_mm":157}"#.to_string(),
                422,
            ),
            (format!("{{\"pad\":\"{}\"}}", "x".repeat(100_000)), 413),
        ] {
            let r = c
                .post(format!("{base}/api/v1/tensions"))
                .body(body)
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), code);
            let e: serde_json::Value = r.json().await.unwrap();
            assert!(e["error"].as_str().is_some_and(|m| !m.is_empty()), "{e}");
        }

        let robot: serde_json::Value = c
            .get(format!("{base}/api/v1/robot"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        assert_eq!(robot["robot"]["tendons"], 4);
        assert!((robot["axial_stiffness_n"].as_f64().unwrap() - 667.274).abs() < 1e-2);

        // Wait for the worker's first estimates.
        let mut latest = serde_json::Value::Null;
        for _ in 0..100 {
            let r = c
                .get(format!("{base}/api/v1/estimate/latest"))
                .send()
                .await
                .unwrap();
            if r.status() == 200 {
                latest = r.json().await.unwrap();
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        for f in FRAME_FIELDS {
            assert!(latest.get(f).is_some(), "latest lacks {f}: {latest}");
        }

        let jpg = c
            .get(format!("{base}/api/v1/frames/latest.jpg"))
            .send()
            .await
            .unwrap();
        assert_eq!(jpg.status(), 200);
        assert_eq!(jpg.headers()["content-type"], "image/jpeg");
        let bytes = jpg.bytes().await.unwrap();
        assert_eq!(&bytes[..2], &[0xFF, 0xD8], "JPEG magic");

        // A stereo pair uploaded → its estimate (paper-grid frame 9: θ 30°, ϕ 0°).
        let part = |p: &str| {
            reqwest::multipart::Part::bytes(std::fs::read(crate::crate_path(p)).unwrap())
                .file_name("x.png")
        };
        let form = reqwest::multipart::Form::new()
            .part("left", part("fixtures/paper-grid/left/000009.png"))
            .part("right", part("fixtures/paper-grid/right/000009.png"));
        let r = c
            .post(format!("{base}/api/v1/frames"))
            .multipart(form)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        let e: serde_json::Value = r.json().await.unwrap();
        assert_eq!(e["status"], "ok");
        assert!((e["theta_deg"].as_f64().unwrap() - 30.0).abs() < 1.0, "{e}");
        let form = reqwest::multipart::Form::new()
            .part("left", part("fixtures/paper-grid/left/000009.png"));
        assert_eq!(
            c.post(format!("{base}/api/v1/frames"))
                .multipart(form)
                .send()
                .await
                .unwrap()
                .status(),
            400
        );
        let form = reqwest::multipart::Form::new()
            .part(
                "left",
                reqwest::multipart::Part::bytes(b"not an image".to_vec()),
            )
            .part("right", part("fixtures/paper-grid/right/000009.png"));
        assert_eq!(
            c.post(format!("{base}/api/v1/frames"))
                .multipart(form)
                .send()
                .await
                .unwrap()
                .status(),
            400
        );
        let r = c
            .post(format!("{base}/api/v1/frames"))
            .body("plain")
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 400);

        let m = get_text(&c, format!("{base}/metrics")).await;
        for k in [
            "tendonscope_frames_processed_total",
            "tendonscope_stage_latency_seconds_count{stage=\"fit\"}",
            "tendonscope_ws_clients",
            "tendonscope_ws_dropped_messages_total",
        ] {
            assert!(m.contains(k), "metrics lack {k}");
        }
        let r = c.get(format!("{base}/nope")).send().await.unwrap();
        assert_eq!(r.status(), 404);
        let page = get_text(&c, format!("{base}/")).await;
        assert!(page.contains("uPlot") && page.contains("tension-bars"));
        s.shutdown().await.unwrap();
    });
}

#[test]
fn unreachable_configuration_is_422() {
    rt().block_on(async {
        let s = server("tests/data/two-tendon.yaml").await;
        let r = reqwest::Client::new()
            .post(format!("http://{}/api/v1/tensions", s.addr))
            .body(r#"{"theta_deg":30,"phi_deg":45,"length_mm":158}"#)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 422);
        let e: serde_json::Value = r.json().await.unwrap();
        assert!(e["error"].as_str().unwrap().contains("unreachable"));
        s.shutdown().await.unwrap();
    });
}

/// A recording's `truth.csv` rows as numbers (frame, time, θ, ϕ, Lc).
fn truth_of(dir: &std::path::Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(dir.join("truth.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect()
}

/// An estimate within 1° and 1 mm of the truth of its frame (a looping replay
/// counts frames on past the recording's end).
fn assert_near_truth(v: &serde_json::Value, truth: &[Vec<f64>], what: &str) {
    let t = &truth[v["frame"].as_u64().unwrap() as usize % truth.len()];
    let th = v["theta_deg"].as_f64().unwrap();
    let l = v["length_mm"].as_f64().unwrap();
    assert!(
        (th - t[2]).abs() < 1.0 && (l - t[4]).abs() < 1.0,
        "{what}: {v} against {t:?}"
    );
}

/// The service on a catheter seen by its colour ([`crate::recoloured_grid`]): with
/// the colour source every latest estimate is `ok` and within 1° and 1 mm of the
/// truth of its frame; the same recording read by luminance finds no catheter.
#[test]
fn the_service_sees_a_catheter_by_its_colour() {
    use tendonscope::vision::colour::GreyFrom;
    let dir = crate::recoloured_grid();
    let rec = Recording::open(&dir).unwrap();
    let truth = truth_of(&dir);
    let latest = |how: GreyFrom| {
        let rig = Rig::load(dir.join("rig.yaml")).unwrap();
        let robot = Robot::from_file(dir.join("robot.yaml")).unwrap();
        let pipe = Pipeline::new(rig, LoadModel::new(robot), PipelineOptions::default()).unwrap();
        let source = Source::replay_as(&rec, true, how);
        rt().block_on(async {
            let s = start(pipe, source, "test".into(), "127.0.0.1:0".parse().unwrap())
                .await
                .unwrap();
            let c = reqwest::Client::new();
            let mut seen = Vec::new();
            for _ in 0..20 {
                tokio::time::sleep(Duration::from_millis(100)).await;
                let v: serde_json::Value = serde_json::from_str(
                    &get_text(&c, format!("http://{}/api/v1/estimate/latest", s.addr)).await,
                )
                .unwrap();
                if v["frame"].is_u64() {
                    seen.push(v);
                }
            }
            s.shutdown().await.unwrap();
            seen
        })
    };
    let by_colour = latest(GreyFrom::Near([128, 40, 215]));
    assert!(by_colour.len() >= 10, "only {} estimates", by_colour.len());
    for v in &by_colour {
        assert_eq!(v["status"], "ok", "{v}");
        assert_near_truth(v, &truth, "by colour");
    }
    let by_luminance = latest(GreyFrom::Luminance);
    assert!(by_luminance.iter().all(|v| v["status"] != "ok"));
}

/// Kills the spawned service when the test ends, passed or not.
struct KillOnDrop(std::process::Child);
impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `tendonscope serve` as a user starts it, the image options on its command line
/// (the library test above builds its source directly): `--colour` on the
/// re-coloured grid gives `ok` estimates within 1° / 1 mm of their frames' truth;
/// `--polarity dark` on it (the catheter is darker in luminance) is accepted too;
/// a colour option with the grey-only synthetic twin is refused, naming the flags.
#[test]
fn serve_takes_the_image_options_from_its_command_line() {
    use std::io::{BufRead, BufReader};
    let dir = crate::recoloured_grid();
    let truth = truth_of(&dir);
    let start_cli = |extra: &[&str]| {
        let mut child = crate::cli::bin()
            .args(["serve", "--source"])
            .arg(&dir)
            .args(["--bind", "127.0.0.1:0"])
            .args(extra)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let addr = line
            .split("http://")
            .nth(1)
            .and_then(|r| r.split('/').next())
            .unwrap_or_else(|| panic!("no address in {line:?}"))
            .to_string();
        (KillOnDrop(child), addr)
    };
    for extra in [&["--colour", "128,40,215"][..], &["--polarity", "dark"][..]] {
        let (_child, addr) = start_cli(extra);
        let seen = rt().block_on(async {
            let c = reqwest::Client::new();
            let mut seen = Vec::new();
            for _ in 0..30 {
                tokio::time::sleep(Duration::from_millis(100)).await;
                let v: serde_json::Value = serde_json::from_str(
                    &get_text(&c, format!("http://{addr}/api/v1/estimate/latest")).await,
                )
                .unwrap();
                if v["frame"].is_u64() {
                    seen.push(v);
                }
            }
            seen
        });
        assert!(seen.len() >= 10, "{extra:?}: only {} estimates", seen.len());
        let ok: Vec<_> = seen.iter().filter(|v| v["status"] == "ok").collect();
        assert!(
            ok.len() * 10 >= seen.len() * 9,
            "{extra:?}: {} of {} ok",
            ok.len(),
            seen.len()
        );
        for v in ok {
            assert_near_truth(v, &truth, &format!("{extra:?}"));
        }
    }
    let o = crate::cli::bin()
        .args(["serve", "--source", "synthetic", "--colour", "1,2,3"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--colour"), "{err}");
}

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Text messages received within `secs`, parsed.
async fn collect(ws: &mut Ws, secs: f64) -> Vec<serde_json::Value> {
    let until = tokio::time::Instant::now() + Duration::from_secs_f64(secs);
    let mut msgs = Vec::new();
    while let Ok(Some(Ok(m))) = tokio::time::timeout_at(until, ws.next()).await {
        if let Ok(t) = m.to_text() {
            if !t.is_empty() {
                msgs.push(serde_json::from_str::<serde_json::Value>(t).unwrap());
            }
        }
    }
    msgs
}

#[test]
fn websocket_stream_rates_fields_and_clean_close() {
    rt().block_on(async {
        let s = server("calib/robot.yaml").await;
        let url = format!("ws://{}/api/v1/stream", s.addr);
        let (mut full, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
        let (mut slow, _) = tokio_tungstenite::connect_async(format!("{url}?hz=20"))
            .await
            .unwrap();
        let (a, b) = tokio::join!(collect(&mut full, 1.5), collect(&mut slow, 1.5));
        // The 20 Hz client never gets more than 20 Hz allows, whatever the machine's
        // load; the full-rate client gets every frame the worker made (no timing bar:
        // rates are measured by the load test, not asserted here).
        assert!(b.len() <= 35, "20 Hz client got {} in 1.5 s", b.len());
        assert!(b.len() >= 3, "20 Hz client got only {}", b.len());
        assert!(
            a.len() >= b.len() && a.len() > 10,
            "full-rate client got {}",
            a.len()
        );
        for f in FRAME_FIELDS {
            assert!(a[10].get(f).is_some(), "message lacks {f}");
        }
        assert!(a[10]["captured_unix_ms"].is_f64());
        let frames: Vec<u64> = a.iter().map(|m| m["frame"].as_u64().unwrap()).collect();
        assert!(frames.windows(2).all(|w| w[1] > w[0]), "frames in order");
        let bad = reqwest::get(format!("http://{}/api/v1/stream?hz=0", s.addr))
            .await
            .unwrap();
        assert_eq!(bad.status(), 400);
        // Graceful shutdown: the client gets a Close frame.
        let addr = s.addr;
        let closer = tokio::spawn(async move { s.shutdown().await.unwrap() });
        let mut closed = None;
        while let Ok(Some(m)) = tokio::time::timeout(Duration::from_secs(5), full.next()).await {
            if let Ok(tokio_tungstenite::tungstenite::Message::Close(c)) = m {
                closed = c.map(|c| u16::from(c.code));
                break;
            }
        }
        assert_eq!(closed, Some(1001), "clean close from {addr}");
        closer.await.unwrap();
    });
}

/// CRC-32 (IEEE) of `data`, for hand-made PNG chunks.
fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for b in data {
        c ^= *b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// The start of a PNG that claims `w × h` pixels (its IHDR, then nothing): what a
/// decompression bomb's header says before its 1 MB of zlib unfolds.
pub fn png_header(w: u32, h: u32) -> Vec<u8> {
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend(w.to_be_bytes());
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([8, 0, 0, 0, 0]);
    let mut png = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
    png.extend(13u32.to_be_bytes());
    png.extend(&ihdr);
    png.extend(crc32(&ihdr).to_be_bytes());
    // The first bytes of its image data (a zlib stream that would go on for MBs).
    let idat = [b'I', b'D', b'A', b'T', 0x78, 0x9C, 0xED, 0xC1];
    png.extend(4u32.to_be_bytes());
    png.extend(idat);
    png.extend(crc32(&idat).to_be_bytes());
    png
}

/// Uploads are bounded by the rig's image size before decoding: a 20000×20000 PNG is
/// refused with 413 naming both sizes; something not PNG or JPEG with 400; an
/// absurd number in a tension request names its own field.
#[test]
fn uploads_are_bounded_and_numbers_name_their_field() {
    rt().block_on(async {
        let s = server("calib/robot.yaml").await;
        let base = format!("http://{}", s.addr);
        let c = reqwest::Client::new();
        let post = |l: Vec<u8>, r: Vec<u8>| {
            let form = reqwest::multipart::Form::new()
                .part("left", reqwest::multipart::Part::bytes(l))
                .part("right", reqwest::multipart::Part::bytes(r));
            c.post(format!("{base}/api/v1/frames"))
                .multipart(form)
                .send()
        };
        let r = post(png_header(20000, 20000), png_header(20000, 20000))
            .await
            .unwrap();
        assert_eq!(r.status(), 413);
        let e = r.text().await.unwrap();
        assert!(e.contains("20000x20000") && e.contains("640x480"), "{e}");
        let r = post(b"BM not a png".to_vec(), b"BM".to_vec())
            .await
            .unwrap();
        assert_eq!(r.status(), 400);
        assert!(r.text().await.unwrap().contains("PNG or JPEG"));
        for (body, field) in [
            (
                r#"{"theta_deg":1e308,"phi_deg":0,"length_mm":150}"#,
                "theta_deg",
            ),
            (
                r#"{"theta_deg":30,"phi_deg":-1e300,"length_mm":150}"#,
                "phi_deg",
            ),
            (
                r#"{"theta_deg":30,"phi_deg":0,"length_mm":-3}"#,
                "length_mm",
            ),
        ] {
            let r = c
                .post(format!("{base}/api/v1/tensions"))
                .body(body)
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), 422, "{body}");
            let e = r.text().await.unwrap();
            assert!(e.contains(&format!("invalid {field}")), "{body}: {e}");
        }
        s.shutdown().await.unwrap();
    });
}

/// With a token every route but /health answers 401 without it, over a real socket,
/// the WebSocket included; with it (header or ?token=) they answer. A WebSocket from
/// a foreign Origin is refused, from the server's own host accepted.
#[test]
fn a_token_guards_every_route_and_the_origin_is_checked() {
    use tendonscope::server::Access;
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    rt().block_on(async {
        let access = Access {
            token: Some("t0ken".into()),
            allowed_origins: vec![],
        };
        let s = server_with("calib/robot.yaml", access).await;
        let base = format!("http://{}", s.addr);
        let c = reqwest::Client::new();
        assert_eq!(
            c.get(format!("{base}/health"))
                .send()
                .await
                .unwrap()
                .status(),
            200
        );
        for route in [
            "/",
            "/assets/app.js",
            "/metrics",
            "/api/v1/robot",
            "/api/v1/estimate/latest",
            "/api/v1/frames/latest.jpg",
            "/api/v1/stream",
            "/nope",
        ] {
            let r = c.get(format!("{base}{route}")).send().await.unwrap();
            assert_eq!(r.status(), 401, "{route}");
        }
        let r = c
            .post(format!("{base}/api/v1/tensions"))
            .body(r#"{"theta_deg":50,"phi_deg":30,"length_mm":157}"#)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 401);
        let r = c
            .get(format!("{base}/api/v1/robot"))
            .bearer_auth("t0ken")
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        let page = c.get(format!("{base}/?token=t0ken")).send().await.unwrap();
        assert_eq!(page.status(), 200);
        // The page's assets carry the token it was opened with.
        assert!(page
            .text()
            .await
            .unwrap()
            .contains("/assets/app.js?token=t0ken"));
        let ws = format!("ws://{}/api/v1/stream", s.addr);
        assert!(tokio_tungstenite::connect_async(&ws).await.is_err());
        let (mut ok, _) = tokio_tungstenite::connect_async(format!("{ws}?token=t0ken"))
            .await
            .unwrap();
        assert!(tokio::time::timeout(Duration::from_secs(10), ok.next())
            .await
            .unwrap()
            .is_some());
        let with_origin = |origin: &str| {
            let mut req = format!("{ws}?token=t0ken").into_client_request().unwrap();
            req.headers_mut().insert("Origin", origin.parse().unwrap());
            req
        };
        assert!(
            tokio_tungstenite::connect_async(with_origin("http://evil.example"))
                .await
                .is_err()
        );
        assert!(
            tokio_tungstenite::connect_async(with_origin(&format!("http://{}", s.addr)))
                .await
                .is_ok()
        );
        s.shutdown().await.unwrap();
    });
}

/// The Foxglove WebSocket (`serve --foxglove`): the channels advertised, a
/// subscription answered with the frames' transforms, older clients refused.
#[test]
fn the_foxglove_websocket_advertises_and_streams_the_channels() {
    use futures_util::SinkExt;
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    use tokio_tungstenite::tungstenite::Message;
    rt().block_on(async {
        let options = tendonscope::server::ServiceOptions {
            foxglove: Some("127.0.0.1:0".parse().unwrap()),
            ..Default::default()
        };
        let s = crate::replay_service("fixtures/paper-grid", options).await;
        let fx = s.state.foxglove.as_ref().unwrap().addr;
        let request = |protocol: &str| {
            let mut r = format!("ws://{fx}/").into_client_request().unwrap();
            r.headers_mut()
                .insert("sec-websocket-protocol", protocol.parse().unwrap());
            r
        };
        // The crate speaks foxglove.sdk.v1 only: an older client is refused (README).
        assert!(
            tokio_tungstenite::connect_async(request("foxglove.websocket.v1"))
                .await
                .is_err()
        );
        let (mut ws, _) = tokio_tungstenite::connect_async(request("foxglove.sdk.v1"))
            .await
            .unwrap();
        let mut channels = std::collections::BTreeMap::new();
        let until = tokio::time::Instant::now() + Duration::from_secs(10);
        while channels.len() < 4 {
            let m = tokio::time::timeout_at(until, ws.next()).await;
            let Ok(Some(Ok(Message::Text(t)))) = m else {
                panic!("no advertisement: {channels:?}, got {m:?}");
            };
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "advertise" {
                for c in v["channels"].as_array().unwrap() {
                    channels.insert(
                        c["topic"].as_str().unwrap().to_string(),
                        (
                            c["id"].as_u64().unwrap(),
                            c["schemaName"].as_str().unwrap().to_string(),
                        ),
                    );
                }
            }
        }
        assert_eq!(channels["/tf"].1, "foxglove.FrameTransform");
        assert_eq!(channels["/tendonscope/tube"].1, "foxglove.SceneUpdate");
        assert_eq!(
            channels["/tendonscope/left/overlay"].1,
            "foxglove.CompressedImage"
        );
        let subscribe = serde_json::json!({"op": "subscribe", "subscriptions": [
            {"id": 7, "channelId": channels["/tf"].0},
            {"id": 8, "channelId": channels["/tendonscope/estimate"].0},
        ]});
        ws.send(Message::Text(subscribe.to_string().into()))
            .await
            .unwrap();
        // Binary message data: opcode 1, subscription id (u32 LE), log time (u64 LE),
        // then the JSON payload.
        let (mut tips, mut rows) = (0, 0);
        while tips < 3 || rows < 3 {
            let Ok(Some(Ok(m))) = tokio::time::timeout_at(until, ws.next()).await else {
                panic!("{tips} tip transforms, {rows} rows");
            };
            let Message::Binary(b) = m else { continue };
            assert_eq!(b[0], 1);
            let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
            let v: serde_json::Value = serde_json::from_slice(&b[13..]).unwrap();
            match sub {
                7 if v["child_frame_id"] == "catheter_tip" => {
                    assert_eq!(v["parent_frame_id"], "catheter_base");
                    let q = &v["rotation"];
                    let norm: f64 = ["x", "y", "z", "w"]
                        .iter()
                        .map(|k| q[*k].as_f64().unwrap().powi(2))
                        .sum();
                    assert!((norm - 1.0).abs() < 1e-9, "{v}");
                    tips += 1;
                }
                8 => {
                    assert!(v["frame"].is_u64() && v["status"].is_string(), "{v}");
                    rows += 1;
                }
                _ => {}
            }
        }
        s.shutdown().await.unwrap();
    });
}

/// Measurement, not a test (run with `--ignored --nocapture`): for 5 s, the messages
/// per second a Foxglove client receives on the estimate channel and a JSON-stream
/// client receives, both at once.
#[test]
#[ignore]
fn foxglove_and_json_stream_rates() {
    use futures_util::SinkExt;
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    use tokio_tungstenite::tungstenite::Message;
    rt().block_on(async {
        let options = tendonscope::server::ServiceOptions {
            foxglove: Some("127.0.0.1:0".parse().unwrap()),
            ..Default::default()
        };
        let s = crate::replay_service("fixtures/sweep", options).await;
        let fx = s.state.foxglove.as_ref().unwrap().addr;
        let mut req = format!("ws://{fx}/").into_client_request().unwrap();
        req.headers_mut()
            .insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
        let (mut ws, _) = tokio_tungstenite::connect_async(req).await.unwrap();
        let mut estimate = None;
        while estimate.is_none() {
            if let Some(Ok(Message::Text(t))) = ws.next().await {
                let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                if v["op"] == "advertise" {
                    estimate = v["channels"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .find(|c| c["topic"] == "/tendonscope/estimate")
                        .map(|c| c["id"].as_u64().unwrap());
                }
            }
        }
        let sub = serde_json::json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": estimate.unwrap()}]});
        ws.send(Message::Text(sub.to_string().into())).await.unwrap();
        let (mut json, _) = tokio_tungstenite::connect_async(format!("ws://{}/api/v1/stream", s.addr))
            .await
            .unwrap();
        let secs = 5.0;
        let fox = tokio::spawn(async move {
            let until = tokio::time::Instant::now() + Duration::from_secs_f64(secs);
            let mut n = 0u64;
            while let Ok(Some(Ok(m))) = tokio::time::timeout_at(until, ws.next()).await {
                n += matches!(m, Message::Binary(_)) as u64;
            }
            n
        });
        let js = collect(&mut json, secs).await.len();
        let fox = fox.await.unwrap();
        eprintln!(
            "over {secs} s: Foxglove estimate channel {:.1} msg/s, JSON stream {:.1} msg/s",
            fox as f64 / secs,
            js as f64 / secs
        );
        s.shutdown().await.unwrap();
    });
}
