//! The shape pipeline and `process`/`bench` on the committed fixtures. The accuracy
//! asserted here is the pipeline's current regression level, NOT yet the bars of the
//! shape-sensing issue (see README "Status").

use super::cli::bin;

fn run_process(rec: &str, extra: &[&str]) -> (String, String) {
    let out = std::env::temp_dir().join(format!(
        "ts-proc-{}-{}.out",
        std::process::id(),
        rec.replace('/', "_")
    ));
    let o = bin()
        .args(["process", rec, "--out"])
        .arg(&out)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (
        std::fs::read_to_string(&out).unwrap(),
        String::from_utf8_lossy(&o.stdout).to_string(),
    )
}

fn rows(csv: &str) -> Vec<Vec<String>> {
    csv.lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

#[test]
fn results_csv_has_the_fixed_columns() {
    let (csv, summary) = run_process("fixtures/paper-grid", &[]);
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    assert_eq!(
        &header[..10],
        &[
            "frame",
            "time_s",
            "status",
            "theta_deg",
            "phi_deg",
            "length_mm",
            "tension_1_n",
            "tension_2_n",
            "tension_3_n",
            "tension_4_n"
        ]
    );
    let r = rows(&csv);
    assert_eq!(r.len(), 25);
    let ok = r.iter().filter(|x| x[2] == "ok").count();
    assert!(ok >= 24, "only {ok} of 25 frames ok: {summary}");
    assert!(summary.contains("errors against truth.csv"));
    // Regression level against the truth (independent: the renderer's configurations).
    let truth =
        std::fs::read_to_string(crate::crate_path("fixtures/paper-grid/truth.csv")).unwrap();
    let t = rows(&truth);
    let pairs: Vec<(&Vec<String>, &Vec<String>)> =
        r.iter().zip(&t).filter(|(a, _)| a[2] == "ok").collect();
    let mut dth: Vec<f64> = pairs
        .iter()
        .map(|(a, b)| (a[3].parse::<f64>().unwrap() - b[2].parse::<f64>().unwrap()).abs())
        .collect();
    let mut dl: Vec<f64> = pairs
        .iter()
        .map(|(a, b)| (a[5].parse::<f64>().unwrap() - b[4].parse::<f64>().unwrap()).abs())
        .collect();
    dth.sort_by(f64::total_cmp);
    dl.sort_by(f64::total_cmp);
    let (mth, ml) = (dth[dth.len() / 2], dl[dl.len() / 2]);
    eprintln!("paper-grid median |Δθ| {mth:.3}°, median |ΔLc| {ml:.3} mm");
    assert!(mth < 0.5, "median θ error {mth}");
    assert!(ml < 0.5, "median Lc error {ml}");
    // In-plane bends (ϕ = 0°) are measured well already: frames 9 and 17.
    for i in [9, 17] {
        let e = (r[i][3].parse::<f64>().unwrap() - t[i][2].parse::<f64>().unwrap()).abs();
        assert!(e < 1.0, "frame {i}: θ error {e}");
    }
}

#[test]
fn hard_recording_gives_every_frame_a_row_and_a_reason() {
    let (csv, _) = run_process("fixtures/hard", &[]);
    let r = rows(&csv);
    assert_eq!(r.len(), 10, "one row per input frame");
    assert_eq!(r[6][2], "no_catheter");
    assert_eq!(r[7][2], "unreadable_image");
    assert_eq!(r[8][2], "missing_image");
    for row in &r {
        if row[2] != "ok" {
            assert!(
                row[3..10].iter().all(|v| v.is_empty()),
                "numbers in a failed row: {row:?}"
            );
        }
    }
}

#[test]
fn jsonl_rows_carry_uncertainty() {
    let (jl, _) = run_process("fixtures/paper-grid", &["--jsonl"]);
    let v: Vec<serde_json::Value> = jl
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(v.len(), 25);
    let bent = &v[12];
    assert_eq!(bent["status"], "ok");
    let sd = bent["tension_sd_n"].as_array().unwrap();
    assert_eq!(sd.len(), 4);
    assert!(sd.iter().all(|x| x.as_f64().unwrap() > 0.0));
    assert!(bent["no_slack_tensions_n"].as_array().unwrap().len() == 4);
    // Straight frame: ϕ undefined.
    assert!(v[0]["phi_deg"].is_null() || v[0]["theta_deg"].as_f64().unwrap() >= 1.0);
}

#[test]
fn bench_json_line() {
    let o = bin()
        .args(["bench", "fixtures/paper-grid", "--repeat", "1", "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["pairs_per_s"].as_f64().unwrap() > 0.0);
    assert!(v["p50_ms"].as_f64().unwrap() <= v["p99_ms"].as_f64().unwrap());
    assert_eq!(v["pairs"], 25);
}

fn write_video(path: &std::path::Path, frames: &[std::path::PathBuf]) {
    use opencv::prelude::*;
    let four = opencv::videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    let mut w = opencv::videoio::VideoWriter::new(
        path.to_str().unwrap(),
        four,
        200.0,
        opencv::core::Size::new(640, 480),
        false,
    )
    .unwrap();
    assert!(w.is_opened().unwrap(), "VideoWriter cannot write MJPG");
    for f in frames {
        let img =
            opencv::imgcodecs::imread(f.to_str().unwrap(), opencv::imgcodecs::IMREAD_GRAYSCALE)
                .unwrap();
        w.write(&img).unwrap();
    }
    w.release().unwrap();
}

/// `process` on a pair of video files with the paper-grid rig.
fn process_videos(
    left: &std::path::Path,
    right: &std::path::Path,
    out: &std::path::Path,
) -> std::process::Output {
    bin()
        .args([
            "process",
            "--rig",
            "fixtures/paper-grid/rig.yaml",
            "--left-video",
        ])
        .arg(left)
        .arg("--right-video")
        .arg(right)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn process_reads_two_videos_and_checks_their_lengths() {
    let dir = std::env::temp_dir().join(format!("ts-video-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let list = |side: &str| {
        let mut v: Vec<_> =
            std::fs::read_dir(crate::crate_path(&format!("fixtures/paper-grid/{side}")))
                .unwrap()
                .map(|e| e.unwrap().path())
                .collect();
        v.sort();
        v
    };
    let (l, r) = (list("left"), list("right"));
    write_video(&dir.join("left.avi"), &l);
    write_video(&dir.join("right.avi"), &r);
    write_video(&dir.join("short.avi"), &r[..20]);
    let out = dir.join("v.csv");
    let o = process_videos(&dir.join("left.avi"), &dir.join("right.avi"), &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(&out).unwrap();
    let rows = rows(&csv);
    assert_eq!(rows.len(), 25);
    let ok = rows.iter().filter(|r| r[2] == "ok").count();
    assert!(ok >= 23, "only {ok} ok frames from video");
    // θ of frame 9 (30°) survives MJPG compression within 1°.
    assert!(
        (rows[9][3].parse::<f64>().unwrap() - 30.0).abs() < 1.0,
        "{:?}",
        rows[9]
    );
    let o = process_videos(&dir.join("left.avi"), &dir.join("short.avi"), &out);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("differ in length"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Another look and another rig, rendered at test time: other light, brightness,
/// contrast, background, noise, seed; another focal length, baseline, distance and
/// viewing direction. Asserts the level reached today (README "Status"); the shape
/// issue's bars (θ 0.3°, Lc 0.3 mm mean) are NOT yet met on this look.
#[test]
fn another_look_and_rig_regression_level() {
    let dir = std::env::temp_dir().join(format!("ts-look-{}", std::process::id()));
    let o = bin()
        .args(["render", "--out"])
        .arg(&dir)
        .args([
            "--trajectory",
            "sweep",
            "--duration-s",
            "0.2",
            "--rate-hz",
            "200",
            "--seed",
            "77",
            "--light-azimuth-deg",
            "290",
            "--light-elevation-deg",
            "40",
        ])
        .args([
            "--brightness",
            "0.9",
            "--contrast",
            "1.1",
            "--background-level",
            "85",
            "--noise",
            "2.5",
        ])
        .args([
            "--focal-px",
            "760",
            "--baseline-mm",
            "70",
            "--distance-mm",
            "420",
            "--view-azimuth-deg",
            "20",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (csv, summary) = run_process(dir.to_str().unwrap(), &[]);
    eprintln!("{summary}");
    let r = rows(&csv);
    assert_eq!(r.len(), 40);
    let truth = rows(&std::fs::read_to_string(dir.join("truth.csv")).unwrap());
    let ok: Vec<(&Vec<String>, &Vec<String>)> =
        r.iter().zip(&truth).filter(|(a, _)| a[2] == "ok").collect();
    assert!(ok.len() >= 36, "only {} of 40 frames ok", ok.len());
    let mean = |k: usize, tk: usize| {
        ok.iter()
            .map(|(a, b)| (a[k].parse::<f64>().unwrap() - b[tk].parse::<f64>().unwrap()).abs())
            .sum::<f64>()
            / ok.len() as f64
    };
    let (dth, dl) = (mean(3, 2), mean(5, 4));
    eprintln!("another look: mean |Δθ| {dth:.3}°, mean |ΔLc| {dl:.3} mm");
    assert!(dth < 1.5, "mean θ error {dth}");
    assert!(dl < 1.5, "mean Lc error {dl}");
}
