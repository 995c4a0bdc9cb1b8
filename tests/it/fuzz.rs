//! Generated inputs for every parser a user or a network client can reach (ROS 2 bags
//! included): no panic, no abort, no 5xx. The case count per target comes from TENDONSCOPE_FUZZ_CASES (default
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
        "base_cov",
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
        motion: None,
        tracking: false,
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

/// A small bag of two mono8 images per side, written in-process (the `mcap` writer,
/// CDR by `cdr-encoding`), for mutation.
fn small_bag() -> Vec<u8> {
    use std::collections::BTreeMap;
    #[derive(serde::Serialize)]
    struct Time {
        sec: i32,
        nanosec: u32,
    }
    #[derive(serde::Serialize)]
    struct Header {
        stamp: Time,
        frame_id: String,
    }
    #[derive(serde::Serialize)]
    struct Image {
        header: Header,
        height: u32,
        width: u32,
        encoding: String,
        is_bigendian: u8,
        step: u32,
        data: Vec<u8>,
    }
    let mut out = std::io::Cursor::new(Vec::new());
    {
        let mut w = mcap::Writer::new(&mut out).unwrap();
        let schema = w
            .add_schema("sensor_msgs/msg/Image", "ros2msg", b"")
            .unwrap();
        let channels =
            ["/l", "/r"].map(|t| w.add_channel(schema, t, "cdr", &BTreeMap::new()).unwrap());
        for k in 0..2u32 {
            for ch in channels {
                let img = Image {
                    header: Header {
                        stamp: Time {
                            sec: 1,
                            nanosec: k * 5_000_000,
                        },
                        frame_id: "c".into(),
                    },
                    height: 6,
                    width: 8,
                    encoding: "mono8".into(),
                    is_bigendian: 0,
                    step: 8,
                    data: (0..48).map(|i| (i * 5) as u8).collect(),
                };
                let mut data = vec![0u8, 1, 0, 0];
                data.extend(cdr_encoding::to_vec::<_, byteorder::LittleEndian>(&img).unwrap());
                let header = mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: k,
                    log_time: 1_000_000_000 + k as u64 * 5_000_000,
                    publish_time: 0,
                };
                w.write_to_known_channel(&header, &data).unwrap();
            }
        }
        w.finish().unwrap();
    }
    out.into_inner()
}

#[test]
fn bags_never_panic() {
    use tendonscope::source::bag;
    use tendonscope::vision::colour::GreyFrom;
    let n = Count("ROS 2 bags", AtomicU64::new(0));
    let good = small_bag();
    let tmp = crate::scratch();
    let path = tmp.path().join("bag.mcap");
    // The unmutated bag is read: two pairs of 8x6 images.
    std::fs::write(&path, &good).unwrap();
    let b = bag::open(&path, Some("/l"), Some("/r"), 0.0).unwrap();
    assert_eq!(b.pairs.len(), 2);
    assert_eq!(
        bag::decode_pair(&b.pairs[0], GreyFrom::Luminance, (8, 6))
            .unwrap()
            .left
            .width,
        8
    );
    let len = good.len();
    // Every single byte set to 0, 0x7f and 0xff: one of them (in the zstd data of
    // the chunk) made the mcap crate's chunk reader allocate 5.9 PB and abort.
    for at in 0..len {
        for byte in [0u8, 0x7f, 0xff] {
            let mut bytes = good.clone();
            bytes[at] = byte;
            std::fs::write(&path, &bytes).unwrap();
            let _ = bag::inspect(&path);
        }
    }
    proptest!(config(), |(cut in 0usize..=len, at in 0usize..len, byte in any::<u8>(), payload in prop::collection::vec(any::<u8>(), 0..200))| {
        n.hit();
        let mut bytes = good[..cut].to_vec();
        if at < bytes.len() {
            bytes[at] = byte;
        }
        std::fs::write(&path, &bytes).unwrap();
        if let Ok(b) = bag::open(&path, Some("/l"), Some("/r"), 1.0) {
            for p in &b.pairs {
                let _ = bag::decode_pair(p, GreyFrom::Luminance, (8, 6));
            }
        }
        let _ = bag::inspect(&path);
        // Any payload as an image message of either type.
        for schema in [bag::IMAGE_TYPE, bag::COMPRESSED_TYPE] {
            let m = bag::ImageMessage { stamp_ns: 0, schema: schema.into(), cdr: payload.clone() };
            let _ = bag::decode(&m, GreyFrom::Luminance, (640, 480));
        }
    });
}
