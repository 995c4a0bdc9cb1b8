//! The command line as users and scripts call it.

use std::process::Command;

pub fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_tendonscope"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

#[test]
fn tensions_json_is_the_api_object() {
    let out = bin()
        .args([
            "tensions",
            "--robot",
            "calib/robot.yaml",
            "--theta-deg",
            "50",
            "--phi-deg",
            "30",
            "--length-mm",
            "157",
        ])
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let t = crate::f64s(&v["tensions_n"]);
    let want = [7.1802, 5.4675, -0.9245, 0.7882];
    for (g, w) in t.iter().zip(want) {
        assert!((g - w).abs() < 1e-3, "{t:?}");
    }
    let slack: Vec<bool> = v["slack"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_bool().unwrap())
        .collect();
    assert_eq!(slack, vec![false, false, true, false]);
    assert_eq!(v["actuator_displacements_mm"].as_array().unwrap().len(), 4);
    assert_eq!(
        v["jacobian"]["dtension_dlength_n_per_mm"]
            .as_array()
            .unwrap()
            .len(),
        4
    );
    assert!(v["no_slack_worst_case_length_mm"].as_f64().unwrap() < 160.0);
}

#[test]
fn tensions_table_by_default() {
    let out = bin()
        .args([
            "tensions",
            "--theta-deg",
            "30",
            "--phi-deg",
            "0",
            "--length-mm",
            "157.3072",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("5.615") && s.contains("2.807"), "{s}");
}

#[test]
fn unreachable_two_tendon_configuration_fails_with_reason() {
    let out = bin()
        .args([
            "tensions",
            "--robot",
            "tests/data/two-tendon.yaml",
            "--theta-deg",
            "30",
            "--phi-deg",
            "45",
            "--length-mm",
            "158",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unreachable") && err.contains("n = 2"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "one-line reason: {err}");
    assert!(out.stdout.is_empty());
}

#[test]
fn invalid_robot_file_fails_naming_field() {
    let tmp = crate::scratch();
    let dir = tmp.path();
    let f = dir.join("bad.yaml");
    std::fs::write(&f, "name: x\ntendons: 4\nlength_mm: 160\nouter_radius_mm: 3\ntendon_offset_mm: 3.5\nyoungs_modulus_mpa: 5.9\n").unwrap();
    let out = bin()
        .args([
            "tensions",
            "--robot",
            f.to_str().unwrap(),
            "--theta-deg",
            "30",
            "--phi-deg",
            "0",
            "--length-mm",
            "158",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("tendon_offset_mm"));
}

#[test]
fn design_writes_table_and_plot() {
    let tmp = crate::scratch();
    let dir = tmp.path();
    for ext in ["svg", "png"] {
        let p = dir.join(format!("design.{ext}"));
        let out = bin()
            .args(["design", "--plot", p.to_str().unwrap(), "--json"])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let rows: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(rows.len(), 11 * 10);
        // n = 4, θ = 90°: γ = π/4; peak = 2 EI /(L0 Ra) γ = 21.45 N·rad⁻¹ · π/4.
        let r = rows
            .iter()
            .find(|r| r["tendons"] == 4 && r["theta_deg"] == 90.0)
            .unwrap();
        assert!((r["gamma"].as_f64().unwrap() - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        let cf = 2.0 * 5.9 * std::f64::consts::PI * 6f64.powi(4) / 4.0 / (160.0 * 3.5);
        assert!(
            (r["peak_tension_n"].as_f64().unwrap() - cf * std::f64::consts::FRAC_PI_4).abs() < 1e-9
        );
        let meta = std::fs::metadata(&p).unwrap();
        assert!(meta.len() > 1000, "{ext} plot is {} bytes", meta.len());
    }
}

#[test]
fn serve_with_a_missing_camera_fails_at_start() {
    let out = bin()
        .args([
            "serve",
            "--source",
            "camera:/dev/video-none-97",
            "--bind",
            "127.0.0.1:0",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("camera") && err.contains("video-none-97"),
        "{err}"
    );
}

#[test]
fn process_of_a_missing_folder_names_it() {
    let out = bin()
        .args(["process", "/nonexistent/rec", "--out", "/tmp/never.csv"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/rec"));
}

/// `serve` on a non-loopback address without a token is refused, naming the way out.
#[test]
fn serve_refuses_an_open_bind_without_a_token() {
    let o = bin()
        .args([
            "serve",
            "--bind",
            "0.0.0.0:0",
            "--source",
            "fixtures/paper-grid",
        ])
        .env_remove("TENDONSCOPE_TOKEN")
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("--token") && e.contains("--insecure-no-token"),
        "{e}"
    );
}
