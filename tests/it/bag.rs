//! ROS 2 bags in, MCAP out, against bags written and results read by the reference
//! Python `mcap` / `mcap-ros2-support` packages (tests/tools/bagtool.py), not by
//! this project's own code.

use crate::cli::bin;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The venv's python, made once per test run by scripts/bag-tools.sh.
fn python() -> &'static Path {
    static PY: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    PY.get_or_init(|| {
        let o = Command::new(crate::crate_path("scripts/bag-tools.sh"))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        PathBuf::from(String::from_utf8(o.stdout).unwrap().trim())
    })
}

/// Writes the first `frames` of the sweep as a bag, the right camera `offset_ms` late.
fn write_bag(
    dir: &Path,
    name: &str,
    left: &str,
    right: &str,
    offset_ms: f64,
    frames: usize,
    truncate: usize,
) -> PathBuf {
    let args = [
        "--left".to_string(),
        left.into(),
        "--right".into(),
        right.into(),
        "--right-offset-ms".into(),
        offset_ms.to_string(),
        "--frames".into(),
        frames.to_string(),
        "--truncate-bytes".into(),
        truncate.to_string(),
    ];
    write_bag_with(
        dir,
        name,
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
    )
}

/// The sweep written as a bag by the reference writer with `args` (bagtool.py).
fn write_bag_with(dir: &Path, name: &str, args: &[&str]) -> PathBuf {
    let out = dir.join(name);
    let o = Command::new(python())
        .arg(crate::crate_path("tests/tools/bagtool.py"))
        .args([
            "write",
            crate::crate_path("fixtures/sweep").to_str().unwrap(),
        ])
        .arg(&out)
        .args(args)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// `process BAG` with `extra`: (exit ok, stdout + stderr, CSV rows).
fn process(bag: &Path, dir: &Path, extra: &[&str]) -> (bool, String, Vec<Vec<String>>) {
    let out = dir.join(format!(
        "{}.csv",
        bag.file_stem().unwrap().to_str().unwrap()
    ));
    let o = bin()
        .arg("process")
        .arg(bag)
        .arg("--rig")
        .arg(crate::crate_path("fixtures/sweep/rig.yaml"))
        .arg("--out")
        .arg(&out)
        .args(extra)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let rows = std::fs::read_to_string(&out)
        .map(|s| {
            s.lines()
                .skip(1)
                .map(|l| l.split(',').map(String::from).collect())
                .collect()
        })
        .unwrap_or_default();
    (o.status.success(), text, rows)
}

/// Mean |θ − θ_true| and |Lc − Lc_true| of the ok rows (rows are frames 0…).
fn errors(rows: &[Vec<String>]) -> (usize, f64, f64) {
    let truth = crate::numbers_csv("fixtures/sweep/truth.csv");
    let ok: Vec<&Vec<String>> = rows.iter().filter(|r| r[2] == "ok").collect();
    let (mut th, mut l) = (0.0, 0.0);
    for r in &ok {
        let t = &truth[r[0].parse::<usize>().unwrap()];
        th += (r[3].parse::<f64>().unwrap() - t[2]).abs();
        l += (r[5].parse::<f64>().unwrap() - t[4]).abs();
    }
    (ok.len(), th / ok.len() as f64, l / ok.len() as f64)
}

#[test]
fn a_bag_of_raw_and_compressed_images_is_measured_like_its_folder() {
    let tmp = crate::scratch();
    // Left raw mono8, right JPEG 0.3 ms late: paired within 1 ms, not exactly.
    let bag = write_bag(tmp.path(), "sweep.mcap", "mono8", "jpeg", 0.3, 60, 0);
    let (ok, text, rows) = process(
        &bag,
        tmp.path(),
        &[
            "--pair-tolerance-ms",
            "1",
            "--mcap-out",
            tmp.path().join("out.mcap").to_str().unwrap(),
        ],
    );
    assert!(ok, "{text}");
    assert!(
        text.contains("60 pairs") && text.contains("unpaired: 0 left, 0 right"),
        "{text}"
    );
    let (measured, theta, length) = errors(&rows);
    // The sweep's bars (README): θ 0.3° and Lc 0.3 mm mean; every frame measured.
    assert_eq!(measured, 60, "{text}");
    assert!(
        theta < 0.3 && length < 0.3,
        "θ {theta:.3}°, Lc {length:.3} mm"
    );
    // time_s from the stamps: 5 ms apart.
    assert!((rows[1][1].parse::<f64>().unwrap() - 0.005).abs() < 1e-6);
    // Exact pairing finds none of them and says so.
    let (ok, text, _) = process(&bag, tmp.path(), &[]);
    assert!(ok, "{text}");
    assert!(
        text.contains("0 pairs") && text.contains("unpaired: 60 left, 60 right"),
        "{text}"
    );
    // The MCAP written back, read by the reference reader.
    let o = Command::new(python())
        .arg(crate::crate_path("tests/tools/bagtool.py"))
        .arg("summary")
        .arg(tmp.path().join("out.mcap"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for (topic, schema, count) in [
        ("/tendonscope/estimate", "tendonscope.Estimate", 60),
        ("/tf", "foxglove.FrameTransform", 120),
        ("/tendonscope/tube", "foxglove.SceneUpdate", 60),
        ("/tendonscope/left/overlay", "foxglove.CompressedImage", 60),
    ] {
        assert_eq!(s[topic]["schema"], schema, "{s}");
        assert_eq!(s[topic]["count"], count, "{topic}: {s}");
    }
    let first = &s["/tendonscope/estimate"]["first"];
    assert_eq!(first["status"], "ok");
    assert!(
        first["theta_deg"].is_f64() && first["tensions_n"].is_array(),
        "{first}"
    );
    let tf = &s["/tf"]["first"];
    assert_eq!(tf["parent_frame_id"], "camera_left");
    assert_eq!(tf["timestamp"]["sec"], 1_700_000_000u64);
}

#[test]
fn colour_and_16_bit_images_decode_and_bad_bags_say_what_is_wrong() {
    let tmp = crate::scratch();
    let bag = write_bag(tmp.path(), "colour.mcap", "rgb8", "mono16", 0.0, 12, 0);
    let (ok, text, rows) = process(&bag, tmp.path(), &[]);
    assert!(ok, "{text}");
    let (measured, theta, length) = errors(&rows);
    assert_eq!(measured, 12, "{text}");
    assert!(
        theta < 0.3 && length < 0.3,
        "θ {theta:.3}°, Lc {length:.3} mm"
    );
    // An encoding it cannot read: every frame unreadable, the encoding named.
    let bag = write_bag(tmp.path(), "yuv.mcap", "yuv422", "jpeg", 0.0, 5, 0);
    let (ok, text, rows) = process(&bag, tmp.path(), &[]);
    assert!(ok, "{text}");
    assert!(rows.iter().all(|r| r[2] == "unreadable_image"), "{rows:?}");
    assert!(text.contains("`yuv422`"), "{text}");
    // A missing topic names the ones there are.
    let (ok, text, _) = process(
        &bag,
        tmp.path(),
        &[
            "--left-topic",
            "/cam/left",
            "--right-topic",
            "/stereo/right/image_raw/compressed",
        ],
    );
    assert!(
        !ok && text.contains("/cam/left") && text.contains("/stereo/left/image_raw"),
        "{text}"
    );
    // Truncated mid-way: what was read is processed, where it stopped is said.
    let whole = write_bag(tmp.path(), "whole.mcap", "mono8", "jpeg", 0.0, 20, 0);
    let len = std::fs::metadata(&whole).unwrap().len() as usize;
    let cut = write_bag(
        tmp.path(),
        "cut.mcap",
        "mono8",
        "jpeg",
        0.0,
        20,
        len * 6 / 10,
    );
    let (ok, text, rows) = process(&cut, tmp.path(), &[]);
    assert!(ok, "{text}");
    assert!(text.contains("the bag ends early"), "{text}");
    assert!(!rows.is_empty() && rows.len() < 20, "{} rows", rows.len());
    assert!(rows.iter().all(|r| r[2] == "ok"), "{rows:?}");
    // inspect lists topics, types, counts and rates.
    let o = bin().arg("inspect").arg(&whole).output().unwrap();
    let listing = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success());
    for want in [
        "/stereo/left/image_raw ",
        "sensor_msgs/msg/Image",
        "/notes",
        "200.0",
    ] {
        assert!(listing.contains(want), "{want} in {listing}");
    }
}

/// The bar of #10: the whole sweep in one bag, as raw mono8 and as its JPEGs; each
/// gives the folder's rows (raw: to the printed digit).
#[test]
fn the_sweep_twice_in_a_bag_gives_the_folders_rows() {
    let tmp = crate::scratch();
    let bag = write_bag_with(tmp.path(), "twice.mcap", &["--twice"]);
    let folder_csv = tmp.path().join("folder.csv");
    let o = bin()
        .args(["process", "fixtures/sweep", "--out"])
        .arg(&folder_csv)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let folder: Vec<Vec<String>> = std::fs::read_to_string(&folder_csv)
        .unwrap()
        .lines()
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    let header = &folder[0];
    let col = |n: &str| header.iter().position(|h| h == n).unwrap();
    let robot = crate::crate_path("fixtures/sweep/robot.yaml");
    for (topic, exact) in [("image_raw", true), ("image_raw/compressed", false)] {
        let (ok, text, rows) = process(
            &bag,
            tmp.path(),
            &[
                "--robot",
                robot.to_str().unwrap(),
                "--left-topic",
                &format!("/stereo/left/{topic}"),
                "--right-topic",
                &format!("/stereo/right/{topic}"),
            ],
        );
        assert!(ok, "{text}");
        assert_eq!(rows.len(), 200, "{text}");
        for (f, b) in folder[1..].iter().zip(&rows) {
            if exact {
                for (i, (x, y)) in f.iter().zip(b).enumerate() {
                    if header[i] != "total_ms" {
                        assert_eq!(x, y, "frame {}, {}", f[0], header[i]);
                    }
                }
            } else {
                assert_eq!(f[2], b[2], "frame {} status", f[0]);
                for (name, tol) in [("theta_deg", 0.05), ("length_mm", 0.05)] {
                    let (x, y) = (&f[col(name)], &b[col(name)]);
                    if let (Ok(x), Ok(y)) = (x.parse::<f64>(), y.parse::<f64>()) {
                        assert!((x - y).abs() <= tol, "frame {} {name}: {x} vs {y}", f[0]);
                    }
                }
            }
        }
    }
}
