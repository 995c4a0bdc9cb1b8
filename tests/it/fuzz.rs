//! Generated inputs for every parser a user or a network client can reach: no panic,
//! no 5xx. The case count per target comes from TENDONSCOPE_FUZZ_CASES (default
//! 2 000: the test run; `make fuzz` runs 200 000 per target, 1 M in all; the HTTP
//! target sends two requests per case).

use axum::body::Body;
use axum::http::Request;
use proptest::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use tendonscope::model::{LoadModel, Robot};
use tendonscope::pipeline::{Pipeline, PipelineOptions};
use tendonscope::server::{Access, AppState, Metrics};
use tendonscope::vision::Rig;
use tower::ServiceExt;

fn cases() -> u32 {
    std::env::var("TENDONSCOPE_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2000)
}

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: cases(),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// Counts a target's cases and prints the count when dropped (the fuzz summary).
struct Count(&'static str, AtomicU64);
impl Count {
    fn hit(&self) {
        self.1.fetch_add(1, Ordering::Relaxed);
    }
}
impl Drop for Count {
    fn drop(&mut self) {
        eprintln!("fuzz {}: {} cases", self.0, self.1.load(Ordering::Relaxed));
    }
}

/// Text that looks like YAML or CSV often enough to get past the first line: keys and
/// values of the real formats mixed with arbitrary strings.
fn yamlish() -> impl Strategy<Value = String> {
    let key = prop::sample::select(vec![
        "name",
        "tendons",
        "length_mm",
        "outer_radius_mm",
        "inner_radius_mm",
        "tendon_offset_mm",
        "youngs_modulus_mpa",
        "tendon",
        "diameter_mm",
        "youngs_modulus_gpa",
        "rest_length_mm",
        "image_width",
        "K1",
        "D1",
        "R",
        "T",
        "base_R",
        "rows",
        "cols",
        "dt",
        "data",
    ]);
    let value = prop_oneof![
        any::<f64>().prop_map(|v| v.to_string()),
        any::<i64>().prop_map(|v| v.to_string()),
        "[ -~]{0,12}",
        Just("!!opencv-matrix".to_string()),
        Just("[ 1., 0., 0. ]".to_string()),
        Just("".to_string()),
    ];
    prop::collection::vec((key, value, 0usize..4), 0..14).prop_map(|lines| {
        lines
            .into_iter()
            .map(|(k, v, indent)| format!("{}{k}: {v}\n", "  ".repeat(indent)))
            .collect()
    })
}

#[test]
fn robot_files_never_panic() {
    let n = Count("robot.yaml", AtomicU64::new(0));
    proptest!(config(), |(text in prop_oneof![yamlish(), any::<String>()])| {
        n.hit();
        let _ = Robot::from_yaml_str(&text, "fuzz");
    });
}

#[test]
fn rig_files_never_panic() {
    let n = Count("rig.yaml", AtomicU64::new(0));
    let tmp = crate::scratch();
    let path = tmp.path().join("rig.yaml");
    let good = std::fs::read_to_string(crate::crate_path("calib/rig.yaml")).unwrap();
    proptest!(config(), |(cut in 0usize..2000, junk in "[ -~\n]{0,40}", head in any::<bool>())| {
        n.hit();
        // The real file cut short and spliced with junk, or junk under a YAML header.
        let text = if head {
            format!("%YAML:1.0\n---\n{junk}")
        } else {
            let cut = cut.min(good.len());
            let cut = (0..=cut).rev().find(|c| good.is_char_boundary(*c)).unwrap_or(0);
            format!("{}{junk}", &good[..cut])
        };
        std::fs::write(&path, text).unwrap();
        let _ = Rig::load(&path);
    });
}

#[test]
fn recording_csvs_never_panic() {
    let n = Count("timestamps.csv/truth.csv", AtomicU64::new(0));
    let tmp = crate::scratch();
    let dir = tmp.path().join("rec");
    for side in ["left", "right"] {
        std::fs::create_dir_all(dir.join(side)).unwrap();
        std::fs::write(dir.join(side).join("000000.png"), b"x").unwrap();
    }
    let row = prop_oneof![
        "[0-9]{1,3},[0-9.]{1,6}".prop_map(|s| s),
        "[0-9]{1,2},[0-9.]{1,5},[-0-9.e]{0,6},[-0-9.]{0,6},[0-9.]{0,6}".prop_map(|s| s),
        "[ -~]{0,30}".prop_map(|s| s),
    ];
    let file = prop::collection::vec(row, 0..6);
    proptest!(config(), |(ts in file.clone(), truth in file)| {
        n.hit();
        std::fs::write(dir.join("timestamps.csv"), format!("frame,time_s\n{}", ts.join("\n"))).unwrap();
        std::fs::write(
            dir.join("truth.csv"),
            format!("frame,time_s,theta_deg,phi_deg,length_mm\n{}", truth.join("\n")),
        )
        .unwrap();
        let _ = tendonscope::source::recording::Recording::open(&dir);
    });
}

#[test]
fn image_headers_never_panic() {
    let n = Count("image headers", AtomicU64::new(0));
    let png = std::fs::read(crate::crate_path("fixtures/paper-grid/left/000000.png")).unwrap();
    let jpg = std::fs::read(crate::crate_path("fixtures/sweep/left/000000.jpg")).unwrap();
    proptest!(config(), |(which in any::<bool>(), cut in 0usize..400, flip in 0usize..400, byte in any::<u8>())| {
        n.hit();
        // A real header, cut short and with one byte changed (the decoder never sees
        // more than the header unless the size is right).
        let src = if which { &png } else { &jpg };
        let mut b = src[..cut.min(src.len())].to_vec();
        if let Some(x) = b.get_mut(flip) {
            *x = byte;
        }
        let _ = tendonscope::vision::io::decode_grey_bounded(&b, 640, 480);
    });
}

/// The service's router in-process, over the paper grid's rig.
fn router() -> axum::Router {
    let rig = Rig::load(crate::crate_path("fixtures/paper-grid/rig.yaml")).unwrap();
    let model = LoadModel::new(Robot::paper(4));
    let pipe = Pipeline::new(rig, model.clone(), PipelineOptions::default()).unwrap();
    let (tx, _) = tokio::sync::broadcast::channel(4);
    let (_stop, shutdown) = tokio::sync::watch::channel(false);
    let state = Arc::new(AppState {
        pipeline: Arc::new(pipe),
        limits: model.robot().limits.clone(),
        smoothing: None,
        model,
        tx,
        latest: Mutex::new(None),
        metrics: Metrics::default(),
        shutdown,
        source_name: "fuzz".into(),
        access: Access::default(),
        frame_posts: Arc::new(tokio::sync::Semaphore::new(64)),
        foxglove: None,
    });
    tendonscope::server::app(state)
}

#[test]
fn json_and_multipart_requests_never_get_a_5xx() {
    let n = Count("HTTP JSON + multipart", AtomicU64::new(0));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let app = router();
    let number = prop_oneof![
        any::<f64>().prop_map(|v| format!("{v:e}")),
        Just("1e308".to_string()),
        Just("-0".to_string()),
        Just("null".to_string()),
        Just("\"7\"".to_string()),
        "[0-9]{1,4}".prop_map(|s| s),
    ];
    let json = prop_oneof![
        (number.clone(), number.clone(), number).prop_map(|(a, b, c)| {
            format!(r#"{{"theta_deg":{a},"phi_deg":{b},"length_mm":{c}}}"#)
        }),
        "[ -~]{0,60}".prop_map(|s| s),
    ];
    let boundary = "fuzzb";
    let multipart = prop::collection::vec(
        (
            prop::sample::select(vec!["left", "right", "other"]),
            prop::collection::vec(any::<u8>(), 0..64),
        ),
        0..3,
    )
    .prop_map(move |parts| {
        let mut body = Vec::new();
        for (name, data) in parts {
            body.extend(
                format!("--{boundary}\r\nContent-Disposition: form-data; name=\"{name}\"\r\n\r\n")
                    .as_bytes(),
            );
            body.extend(data);
            body.extend(b"\r\n");
        }
        body.extend(format!("--{boundary}--\r\n").as_bytes());
        body
    });
    proptest!(config(), |(j in json, m in multipart, raw_mp in any::<bool>())| {
        n.hit();
        let status = rt.block_on(async {
            let r = Request::post("/api/v1/tensions").body(Body::from(j)).unwrap();
            let a = app.clone().oneshot(r).await.unwrap().status();
            let ct = if raw_mp { "multipart/form-data" } else { "multipart/form-data; boundary=fuzzb" };
            let r = Request::post("/api/v1/frames")
                .header("content-type", ct)
                .body(Body::from(m))
                .unwrap();
            let b = app.clone().oneshot(r).await.unwrap().status();
            (a, b)
        });
        prop_assert!(!status.0.is_server_error(), "tensions: {}", status.0);
        prop_assert!(!status.1.is_server_error(), "frames: {}", status.1);
    });
}
