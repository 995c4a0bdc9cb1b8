//! Calibration on rendered chessboards (known truth) and on OpenCV's real sample
//! photos (OpenCV's own figures), and its refusals of bad input.

use super::cli::bin;
use std::path::PathBuf;
use tendonscope::vision::calibrate::calibrate_stereo;
use tendonscope::vision::Rig;

fn files(dir: &str, prefix: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(crate::crate_path(dir))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with(prefix))
        .collect();
    v.sort();
    v
}

#[test]
fn rendered_chessboards_recover_the_rig() {
    let truth = Rig::load(crate::crate_path("fixtures/chessboard/rig.yaml")).unwrap();
    let r = calibrate_stereo(
        &files("fixtures/chessboard/left", ""),
        &files("fixtures/chessboard/right", ""),
        9,
        6,
        20.0,
        false,
        &|| {},
    )
    .unwrap();
    assert_eq!(r.used.len(), 14);
    let rel = |a: f64, b: f64| (a - b).abs() / b;
    for (got, want) in [(&r.rig.left, &truth.left), (&r.rig.right, &truth.right)] {
        assert!(
            rel(got.fx(), want.fx()) < 0.005,
            "fx {} vs {}",
            got.fx(),
            want.fx()
        );
        assert!(
            rel(got.fy(), want.fy()) < 0.005,
            "fy {} vs {}",
            got.fy(),
            want.fy()
        );
    }
    assert!(
        rel(r.rig.baseline_mm(), truth.baseline_mm()) < 0.005,
        "baseline {}",
        r.rig.baseline_mm()
    );
    // Rendered with σ = 2 grey levels of noise and JPEG: corner noise of a few hundredths of a pixel.
    assert!(r.rms_stereo_px < 0.1, "stereo rms {}", r.rms_stereo_px);
    eprintln!(
        "synthetic: rms L {:.4} R {:.4} stereo {:.4} px; baseline {:.3} mm",
        r.rms_left_px,
        r.rms_right_px,
        r.rms_stereo_px,
        r.rig.baseline_mm()
    );
}

#[test]
fn opencv_sample_photos_match_opencvs_figures() {
    let d = "tests/data/opencv-stereo-chessboard";
    let dir = crate::crate_path(d);
    assert!(
        dir.join("left01.jpg").exists(),
        "the vendored OpenCV photos are missing from {}",
        dir.display()
    );
    let r = calibrate_stereo(
        &files(d, "left"),
        &files(d, "right"),
        9,
        6,
        25.0,
        false,
        &|| {},
    )
    .unwrap();
    assert_eq!(r.used.len(), 13, "all 13 pairs used");
    // OpenCV's own figures (folder README): 0.41, 0.46, 0.45 px, baseline 83.6 mm.
    let within = |got: f64, want: f64, tol: f64| (got - want).abs() <= tol * want;
    assert!(
        within(r.rms_left_px, 0.41, 0.10),
        "left rms {}",
        r.rms_left_px
    );
    assert!(
        within(r.rms_right_px, 0.46, 0.10),
        "right rms {}",
        r.rms_right_px
    );
    assert!(
        within(r.rms_stereo_px, 0.45, 0.10),
        "stereo rms {}",
        r.rms_stereo_px
    );
    assert!(
        within(r.rig.baseline_mm(), 83.6, 0.01),
        "baseline {}",
        r.rig.baseline_mm()
    );
    assert!(r.rig.right_from_left.translation.vector.x < 0.0);
}

#[test]
fn calibrate_cli_writes_rig_with_rms_and_keeps_base() {
    let tmp = crate::scratch();
    let dir = tmp.path();
    let out = dir.join("rig.yaml");
    // An existing file with a base frame: calibrate keeps it.
    std::fs::copy(crate::crate_path("calib/rig.yaml"), &out).unwrap();
    let o = bin()
        .args([
            "calibrate",
            "--left",
            "fixtures/chessboard/left/*.jpg",
            "--right",
            "fixtures/chessboard/right/*.jpg",
            "--board",
            "9x6",
            "--square-mm",
            "20",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(
        s.contains("pairs used: 14") && s.contains("baseline"),
        "{s}"
    );
    let rig = Rig::load(&out).unwrap();
    assert!(rig.rms_left_px.is_some() && rig.rms_right_px.is_some() && rig.rms_stereo_px.is_some());
    let old = Rig::load(crate::crate_path("calib/rig.yaml")).unwrap();
    assert_eq!(rig.left_from_base, old.left_from_base);
}

fn cal_fails(left: &str, right: &str, want: &str) {
    let o = bin()
        .args([
            "calibrate",
            "--left",
            left,
            "--right",
            right,
            "--board",
            "9x6",
            "--square-mm",
            "20",
            "--out",
            "/tmp/ts-never.yaml",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains(want), "expected {want:?} in {e}");
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn bad_calibration_input_is_refused_clearly() {
    cal_fails(
        "fixtures/nothing/*.png",
        "fixtures/chessboard/right/*.jpg",
        "matches no file",
    );
    cal_fails(
        "fixtures/chessboard/left/00000[0-5].jpg",
        "fixtures/chessboard/right/*.jpg",
        "do not pair up",
    );
    cal_fails(
        "fixtures/paper-grid/left/*.png",
        "fixtures/paper-grid/right/*.png",
        "board not found",
    );
    // Images of different sizes.
    let tmp = crate::scratch();
    let dir = tmp.path();
    std::fs::create_dir_all(dir.join("l")).unwrap();
    std::fs::create_dir_all(dir.join("r")).unwrap();
    for i in 0..5 {
        let name = format!("{i:06}.jpg");
        std::fs::copy(
            crate::crate_path(&format!("fixtures/chessboard/left/{name}")),
            dir.join("l").join(&name),
        )
        .unwrap();
        let img = opencv::imgcodecs::imread(
            crate::crate_path(&format!("fixtures/chessboard/right/{name}"))
                .to_str()
                .unwrap(),
            0,
        )
        .unwrap();
        let mut small = opencv::core::Mat::default();
        opencv::imgproc::resize(
            &img,
            &mut small,
            opencv::core::Size::new(320, 240),
            0.0,
            0.0,
            1,
        )
        .unwrap();
        opencv::imgcodecs::imwrite(
            dir.join("r").join(&name).to_str().unwrap(),
            &small,
            &opencv::core::Vector::new(),
        )
        .unwrap();
    }
    cal_fails(
        &format!("{}/l/*.jpg", dir.display()),
        &format!("{}/r/*.jpg", dir.display()),
        "differ in size",
    );
    let o = bin()
        .args([
            "calibrate",
            "--left",
            "x",
            "--right",
            "y",
            "--board",
            "9by6",
            "--square-mm",
            "20",
            "--out",
            "/tmp/x.yaml",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--board"));
}
