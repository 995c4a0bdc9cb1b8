//! The shape pipeline and `process`/`bench` on the committed fixtures, against the
//! renderer's ground truth (`truth.csv`) and the load model at the true shape. The
//! shape-sensing issue's bars are asserted where the pipeline meets them (paper-grid,
//! sweep, hard at twice the bars, the second look with its base registered); the
//! other looks assert today's level (README "Measured figures", docs/NOTES.md).

use super::cli::bin;

fn run_process(rec: &str, extra: &[&str]) -> (String, String) {
    let tmp = crate::scratch();
    let out = tmp.path().join("results.csv");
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

/// Errors of the ok rows of a results CSV against a truth CSV (both as rows), with
/// tensions compared to the model's at the true shape: (ok rows, mean |Δθ|, max |Δθ|,
/// mean |Δϕ| where θ ≥ 10°, mean |ΔLc|, max |ΔLc|, mean tension error).
struct Errors {
    ok: usize,
    theta_mean: f64,
    theta_max: f64,
    phi_mean: f64,
    length_mean: f64,
    length_max: f64,
    tension_mean: f64,
    /// Fractions of the ok frames whose θ and Lc errors lie within 2 reported SDs.
    theta_covered: f64,
    length_covered: f64,
    /// Ok frames more than 1° or 1 mm off, and those within 3 reported SDs.
    gross: usize,
    gross_covered: usize,
}

fn errors(results_csv: &str, rec: &std::path::Path) -> Errors {
    use tendonscope::eval::{accuracy, read_results_csv};
    use tendonscope::model::{LoadModel, Robot};
    // The tensions against the recording's own robot (the paper's by default).
    let robot = Robot::from_file(rec.join("robot.yaml")).unwrap_or_else(|_| Robot::paper(4));
    let model = LoadModel::new(robot);
    let truth = tendonscope::source::recording::Recording::open(rec)
        .unwrap()
        .truth
        .unwrap();
    let a = accuracy(&model, &truth, &read_results_csv(results_csv).unwrap());
    Errors {
        ok: a.frames,
        theta_mean: a.theta_deg.mean,
        theta_max: a.theta_deg.max,
        phi_mean: a.phi_deg.mean,
        length_mean: a.length_mm.mean,
        length_max: a.length_mm.max,
        tension_mean: a.tension_n.mean,
        theta_covered: a.theta_covered_2sd,
        length_covered: a.length_covered_2sd,
        gross: a.gross,
        gross_covered: a.gross_covered_3sd,
    }
}

/// The reported SDs are honest: at least 85 % of the θ and of the Lc errors within
/// two of them (a normal error would put 95 % there).
fn assert_covered(name: &str, e: &Errors) {
    eprintln!(
        "{name}: θ within 2 SD {:.2}, Lc within 2 SD {:.2}",
        e.theta_covered, e.length_covered
    );
    assert!(
        e.theta_covered >= 0.85,
        "{name}: θ within 2 SD {:.2}",
        e.theta_covered
    );
    assert!(
        e.length_covered >= 0.85,
        "{name}: Lc within 2 SD {:.2}",
        e.length_covered
    );
}

/// The shape issue's bars; a test that meets all but one names the one it relaxes
/// (and says why) with struct update syntax instead of altering the measured figure.
#[derive(Clone, Copy)]
struct Bars {
    theta_mean_deg: f64,
    theta_max_deg: f64,
    phi_mean_deg: f64,
    length_mean_mm: f64,
    length_max_mm: f64,
    tension_mean_n: f64,
}

const BARS: Bars = Bars {
    theta_mean_deg: 0.3,
    theta_max_deg: 1.0,
    phi_mean_deg: 0.5,
    length_mean_mm: 0.3,
    length_max_mm: 1.0,
    tension_mean_n: 0.3,
};

impl Bars {
    /// Every bar times `k`.
    fn scaled(k: f64) -> Bars {
        Bars {
            theta_mean_deg: BARS.theta_mean_deg * k,
            theta_max_deg: BARS.theta_max_deg * k,
            phi_mean_deg: BARS.phi_mean_deg * k,
            length_mean_mm: BARS.length_mean_mm * k,
            length_max_mm: BARS.length_max_mm * k,
            tension_mean_n: BARS.tension_mean_n * k,
        }
    }
}

/// Asserts the issue's bars scaled by `k` (1 = the bars).
fn assert_bars(name: &str, e: &Errors, k: f64) {
    assert_within(name, e, &Bars::scaled(k));
}

/// Asserts every measured figure against its bar.
fn assert_within(name: &str, e: &Errors, bars: &Bars) {
    eprintln!(
        "{name}: {} ok; θ {:.3}/{:.3}°, ϕ {:.3}°, Lc {:.3}/{:.3} mm, tension {:.3} N",
        e.ok, e.theta_mean, e.theta_max, e.phi_mean, e.length_mean, e.length_max, e.tension_mean
    );
    for (what, got, bar) in [
        ("mean θ error (°)", e.theta_mean, bars.theta_mean_deg),
        ("max θ error (°)", e.theta_max, bars.theta_max_deg),
        ("mean ϕ error (°)", e.phi_mean, bars.phi_mean_deg),
        ("mean Lc error (mm)", e.length_mean, bars.length_mean_mm),
        ("max Lc error (mm)", e.length_max, bars.length_max_mm),
        (
            "mean tension error (N)",
            e.tension_mean,
            bars.tension_mean_n,
        ),
    ] {
        assert!(got <= bar, "{name}: {what} {got:.3} above {bar:.3}");
    }
}

#[test]
fn paper_grid_and_sweep_meet_the_shape_bars() {
    for (rec, min_ok) in [("fixtures/paper-grid", 25), ("fixtures/sweep", 200)] {
        let (csv, summary) = run_process(rec, &[]);
        let e = errors(&csv, &crate::crate_path(rec));
        assert!(e.ok >= min_ok, "{rec}: {} ok: {summary}", e.ok);
        assert_bars(rec, &e, 1.0);
        assert_covered(rec, &e);
    }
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
    // Every tip of the grid is in plain view of both cameras; the registered base
    // projects onto the catheter (well under a px off in both views).
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (tips, off_l, off_r) = (
        col("tip_views"),
        col("base_offset_left_px"),
        col("base_offset_right_px"),
    );
    assert_eq!(header.last(), Some(&"alarms"));
    for x in r.iter().filter(|x| x[2] == "ok") {
        assert_eq!(x.len(), header.len());
        assert_eq!(x[tips], "2", "frame {}", x[0]);
        for c in [off_l, off_r] {
            let o: f64 = x[c].parse().unwrap();
            assert!(o < 1.0, "frame {}: base offset {o} px", x[0]);
        }
    }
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
    // Tips outside the image (θ 0°, 15° and 30° with this closer rig).
    for i in [0, 1, 9] {
        assert_eq!(r[i][2], "tip_not_visible", "frame {i}: {:?}", r[i]);
    }
    // The measurable ones: 60° behind clutter, both 88° bends; twice the bars.
    for i in [3, 4, 5] {
        assert_eq!(r[i][2], "ok", "frame {i}: {:?}", r[i]);
    }
    assert_bars(
        "hard",
        &errors(&csv, &crate::crate_path("fixtures/hard")),
        2.0,
    );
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
    let tmp = crate::scratch();
    let dir = tmp.path();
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

/// Copies a recording's images and the listed files into `dst`.
fn copy_recording(src: &std::path::Path, dst: &std::path::Path, files: &[&str]) {
    for sub in ["left", "right"] {
        std::fs::create_dir_all(dst.join(sub)).unwrap();
        for e in std::fs::read_dir(src.join(sub)).unwrap() {
            let p = e.unwrap().path();
            std::fs::copy(&p, dst.join(sub).join(p.file_name().unwrap())).unwrap();
        }
    }
    for f in files {
        std::fs::copy(src.join(f), dst.join(f)).unwrap();
    }
}

/// Renders 40 frames (0.2 s of the sweep at 200 Hz) with the given look and rig
/// options into `look/` of a fresh directory (its siblings hold the registration's
/// recordings); the directory lives as long as the returned guard.
fn render_look(look: &[&str]) -> (tempfile::TempDir, std::path::PathBuf) {
    render_look_for(look, 0.2)
}

/// [`render_look`] over `duration_s` of the sweep (200 frames a second).
fn render_look_for(look: &[&str], duration_s: f64) -> (tempfile::TempDir, std::path::PathBuf) {
    let tmp = crate::scratch();
    let dir = tmp.path().join("look");
    let o = bin()
        .args(["render", "--out"])
        .arg(&dir)
        .args([
            "--trajectory",
            "sweep",
            "--duration-s",
            &duration_s.to_string(),
            "--rate-hz",
            "200",
        ])
        .args(look)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (tmp, dir)
}

/// Processes a rendered look and returns the errors against the renderer's truth.
fn measure_look(dir: &std::path::Path) -> Errors {
    measure_rendered(dir, 40)
}

/// Processes a rendered recording of `frames` frames (one row each) and returns the
/// errors against its truth.
fn measure_rendered(dir: &std::path::Path, frames: usize) -> Errors {
    let (csv, summary) = run_process(dir.to_str().unwrap(), &[]);
    eprintln!("{summary}");
    assert_eq!(rows(&csv).len(), frames);
    errors(&csv, dir)
}

/// A rendered look: every frame `ok`, the bars met, the SDs honest.
fn assert_look_meets_the_bars(name: &str, dir: &std::path::Path) {
    assert_look_meets_the_bars_measuring(name, dir, 40);
}

/// [`assert_look_meets_the_bars`] with at least `min_ok` of the 40 frames `ok`.
fn assert_look_meets_the_bars_measuring(name: &str, dir: &std::path::Path, min_ok: usize) {
    let e = measure_look(dir);
    assert!(e.ok >= min_ok, "{name}: {} of 40 ok", e.ok);
    assert_bars(name, &e, 1.0);
    assert_covered(name, &e);
}

/// What a user of a new rig does before measuring: record the catheter at rest and
/// bent 40° by tendon 1 and by tendon 2 alone (3 frames each, same look and rig),
/// and register the base with `register-base` from a rough guess (base point
/// 1.2 mm / 1 mm / 1.2 mm off, axis 1.4° off, rotation about it unknown). Writes the
/// registered frame into the look's `rig.yaml`, in place of the renderer's truth.
fn register_look(dir: &std::path::Path, look: &[&str]) {
    let shapes = [
        (
            "rest",
            "theta_deg,phi_deg,length_mm\n0,0,160\n0,0,160\n0,0,160\n",
        ),
        ("bent1", "theta_deg,phi_deg\n40,0\n40,0\n40,0\n"),
        ("bent2", "theta_deg,phi_deg\n40,90\n40,90\n40,90\n"),
    ];
    for (name, configs) in shapes {
        let csv = dir.with_extension(format!("{name}.csv"));
        std::fs::write(&csv, configs).unwrap();
        let o = bin()
            .args(["render", "--out"])
            .arg(dir.with_extension(name))
            .arg("--configs")
            .arg(&csv)
            .args(look)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let truth = tendonscope::vision::Rig::load(dir.join("rig.yaml")).unwrap();
    let t = truth.left_from_base.unwrap().translation.vector;
    let arg = |e: &str| dir.with_extension(e).to_str().unwrap().to_string();
    let o = bin()
        .args(["register-base", "--rig"])
        .arg(dir.join("rig.yaml"))
        .args(["--rest", &arg("rest"), "--bent", &arg("bent1")])
        .args(["--bent", &format!("{}:2", arg("bent2")), "--frames", "3"])
        .args([
            "--guess-base-mm",
            &format!("{},{},{}", t.x + 1.2, t.y - 1.0, t.z + 1.2),
            "--guess-axis",
            "0.02,1,0.015",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let reg = tendonscope::vision::Rig::load(dir.join("rig.yaml")).unwrap();
    let moved = (reg.left_from_base.unwrap().translation.vector - t).norm();
    eprintln!(
        "registered base {moved:.3} mm from the renderer's\n{}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert!(moved < 1.0, "registered base {moved} mm from the truth");
}

/// Another look and another rig: light from the other side and in front (both limbs
/// dim), brighter background, more noise, seed; another focal length, baseline,
/// distance and viewing direction.
const OTHER_LOOK: [&str; 22] = [
    "--seed",
    "77",
    "--light-azimuth-deg",
    "290",
    "--light-elevation-deg",
    "40",
    "--brightness",
    "0.9",
    "--contrast",
    "1.1",
    "--background-level",
    "85",
    "--noise",
    "2.5",
    "--focal-px",
    "760",
    "--baseline-mm",
    "70",
    "--distance-mm",
    "420",
    "--view-azimuth-deg",
    "20",
];

/// The other look through the renderer's own base frame, then through one
/// registered from the look's own rest and bent recordings. Asserts the level
/// reached (README "Measured figures", docs/NOTES.md): through the true base the θ bars are NOT met (a
/// 0.2 px difference between the two views' edge bias reads as depth); registered,
/// as a user would, that bias is taken up by the base and every bar is met. Where
/// the bars are missed, the SDs say so.
#[test]
fn another_look_and_rig_with_its_base_registered_meets_the_bars() {
    let (_tmp, dir) = render_look(&OTHER_LOOK);
    let e = measure_look(&dir);
    eprintln!(
        "another look, true base: {} ok; θ {:.3}/{:.3}°, ϕ {:.3}°, Lc {:.3}/{:.3} mm, tension {:.3} N",
        e.ok, e.theta_mean, e.theta_max, e.phi_mean, e.length_mean, e.length_max, e.tension_mean
    );
    // All 40: frame 9, `inconsistent` until session 21 (the right view's end, read
    // short at its noise's threshold and overruled, left a run without edges of the
    // tube's polarity), is measured 0.55° / 0.33 mm off since the check counts a
    // pair of reversed edges there as present.
    assert_eq!(e.ok, 40);
    assert!(e.theta_mean < 0.55, "mean θ error {}", e.theta_mean);
    assert!(e.theta_max < 3.0, "max θ error {}", e.theta_max);
    assert!(e.phi_mean < 0.5, "mean ϕ error {}", e.phi_mean);
    assert!(e.length_mean < 0.35, "mean Lc error {}", e.length_mean);
    assert!(e.length_max < 3.0, "max Lc error {}", e.length_max);
    assert!(
        e.tension_mean < 0.35,
        "mean tension error {}",
        e.tension_mean
    );
    assert_covered("another look", &e);
    register_look(&dir, &OTHER_LOOK);
    // All 40 (frame 9 was a false alarm of the image check until session 21; see
    // above and docs/NOTES.md, session 5).
    assert_look_meets_the_bars_measuring("another look, registered base", &dir, 40);
}

/// A second look and rig, on clutter: light from the front-left and low, a brighter
/// catheter, the edges blurred 1 px, a 50 mm baseline at 380 mm seen from −15°.
/// With the base registered from its own rest and bent recordings (the workflow of
/// a new rig) it meets every bar but the largest length error (1.06 mm: a frame
/// bent 65° towards the cameras, both tips read short); through the renderer's true
/// base it does not (its edges sit ≈ 0.15 px outside the outline, more in one view
/// than the other: θ 0.45° mean, Lc 1.1 mm max — README "Measured figures", docs/NOTES.md).
#[test]
fn a_second_look_and_rig_with_its_base_registered_meets_the_mean_bars() {
    let look = [
        "--seed",
        "5",
        "--light-azimuth-deg",
        "120",
        "--light-elevation-deg",
        "30",
        "--brightness",
        "1.1",
        "--background-level",
        "60",
        "--noise",
        "2",
        "--blur-px",
        "1.0",
        "--focal-px",
        "700",
        "--baseline-mm",
        "50",
        "--distance-mm",
        "380",
        "--view-azimuth-deg",
        "-15",
    ];
    let (_tmp, dir) = render_look(&look);
    register_look(&dir, &look);
    let e = measure_look(&dir);
    assert_eq!(e.ok, 40);
    // Every bar but the largest length error: a frame bent 65° towards the cameras
    // reads both tips short (1.06 mm measured; README "Measured figures", docs/NOTES.md).
    let bars = Bars {
        length_max_mm: 1.25,
        ..BARS
    };
    assert_within("second look, registered base", &e, &bars);
    assert_covered("second look, registered base", &e);
}

/// Each side's shift assumes both cameras see a side of the tube lit alike: on the
/// other lab's rig, its cameras 90° apart, `--side-shifts` leaves every row as it
/// is (without the gate the colour twin read θ 0.78° mean against 0.37°); on a
/// stereo pair (paper-grid, cameras ≈ 9° apart) it refits them.
#[test]
fn side_shifts_are_fitted_only_where_the_cameras_look_from_nearly_one_direction() {
    // The shape columns of each row: frame, time, status, θ, ϕ, Lc.
    let shapes = |csv: &str| -> Vec<Vec<String>> {
        rows(csv).into_iter().map(|r| r[..6].to_vec()).collect()
    };
    let lab = crate::green_lab().sweep.to_str().unwrap().to_string();
    let robot = crate::capped_robot();
    let colour = [
        "--robot",
        robot.to_str().unwrap(),
        "--colour",
        "230,230,225",
    ];
    let (plain, _) = run_process(&lab, &colour);
    let (shifted, _) = run_process(&lab, &[&colour[..], &["--side-shifts"]].concat());
    assert_eq!(shapes(&plain).len(), 40);
    assert_eq!(shapes(&plain), shapes(&shifted), "90° rig");
    let grid = crate::crate_path("fixtures/paper-grid");
    let grid = grid.to_str().unwrap();
    let (plain, _) = run_process(grid, &[]);
    let (shifted, _) = run_process(grid, &["--side-shifts"]);
    let changed = shapes(&plain)
        .iter()
        .zip(shapes(&shifted).iter())
        .filter(|(a, b)| a != b)
        .count();
    assert!(changed >= 20, "{changed} of 25 paper-grid rows refitted");
}

/// A dim look (eval seed 607's look 7, which is a tuning seed): a plain background,
/// contrast 0.53, noise σ 4, blur 1.1 px, light from above. The tube stands ≈ 12 grey
/// above the background and its edges peak near the edge threshold, which the noise
/// keeps at 5: by its edges alone about a third of the frames are measured. Read by
/// its bands where the edges find no tube or no end, 195 of these 200 are (θ 0.45°,
/// Lc 0.51 mm mean, 2-SD coverage θ 92 %, Lc 84 %; session 19's code). Of those,
/// the frames whose length rests on one view's end while that end is faint are
/// `tip_not_visible` since session 29 (20 of 193, 8 of them gross errors: 173
/// measured, θ 0.36°, Lc 0.39 mm). Asserted: the tube found in at least 180 (measured
/// or resting on one faint end), at least 160 measured, means within a third above
/// session 19's, the 2-SD coverage at least 80 %. 200 frames, not 40: over 40 one
/// frame is 2.5 points of coverage, and the figure's binomial SD (≈ 5.5 points) put
/// the bar one SD below its expectation.
#[test]
fn a_dim_tube_the_noise_hides_the_edges_of_is_measured_by_its_band() {
    let look = [
        "--seed",
        "7",
        "--light-azimuth-deg",
        "129",
        "--light-elevation-deg",
        "70",
        "--brightness",
        "0.85",
        "--contrast",
        "0.53",
        "--noise",
        "4",
        "--blur-px",
        "1.1",
        "--background",
        "plain",
        "--background-level",
        "70",
        "--focal-px",
        "826",
        "--baseline-mm",
        "68",
        "--distance-mm",
        "361",
        "--view-azimuth-deg",
        "27",
    ];
    let (_tmp, dir) = render_look_for(&look, 1.0);
    let (csv, summary) = run_process(dir.to_str().unwrap(), &[]);
    eprintln!("{summary}");
    let no_end = rows(&csv)
        .iter()
        .filter(|r| r[2] == "tip_not_visible")
        .count();
    let e = errors(&csv, &dir);
    assert!(
        e.ok + no_end >= 180 && e.ok >= 160,
        "{} of 200 measured, {no_end} tip_not_visible",
        e.ok
    );
    assert!(e.theta_mean <= 0.6, "θ mean {:.3}°", e.theta_mean);
    assert!(e.length_mean <= 0.68, "Lc mean {:.3} mm", e.length_mean);
    assert!(
        e.theta_covered >= 0.8 && e.length_covered >= 0.8,
        "within 2 SD: θ {:.2}, Lc {:.2}",
        e.theta_covered,
        e.length_covered
    );
}

/// A third look and rig: light from behind and above, a dimmer catheter at low
/// contrast, dark gradient background, noise σ 3, seed 9, a wide baseline seen from
/// 35° to the side. Meets every
/// bar, through the renderer's true base and through one registered from the
/// look's own rest and bent recordings.
#[test]
fn a_third_look_and_rig_meets_the_bars() {
    let look = [
        "--seed",
        "9",
        "--brightness",
        "0.9",
        "--light-azimuth-deg",
        "200",
        "--light-elevation-deg",
        "60",
        "--contrast",
        "0.9",
        "--background",
        "gradient",
        "--background-level",
        "55",
        "--noise",
        "3",
        "--focal-px",
        "850",
        "--baseline-mm",
        "80",
        "--distance-mm",
        "450",
        "--view-azimuth-deg",
        "35",
    ];
    let (_tmp, dir) = render_look(&look);
    assert_look_meets_the_bars("third look", &dir);
    register_look(&dir, &look);
    assert_look_meets_the_bars("third look, registered base", &dir);
}

/// A dim catheter: the paper's grid at 45 % of the default contrast (its dim limb
/// then as dark as the background over most of the tube, the end face within a few
/// grey levels of it). Every frame is measured and θ, Lc and the tensions meet the
/// bars; ϕ misses (0.57° mean against 0.5°: the 10° bends rest on one limb). At 30 %
/// (23 of 25 measured, 0.89° / 0.83 mm at most) no frame is confidently wrong.
#[test]
fn a_dim_catheter_is_traced_to_its_end() {
    let tmp = crate::scratch();
    let dir = tmp.path().join("dim");
    let o = bin()
        .args(["render", "--out"])
        .arg(&dir)
        .args(["--trajectory", "grid", "--contrast", "0.45"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let e = measure_rendered(&dir, 25);
    assert_eq!(e.ok, 25);
    // Every bar but the mean ϕ error: the 10° bends rest on one limb (0.57° measured).
    let bars = Bars {
        phi_mean_deg: 0.8,
        ..BARS
    };
    assert_within("dim catheter", &e, &bars);
    // At 30 % the dim limb and most of the end are gone: frames get a reason or a
    // number within the largest errors the bars allow — not a confident wrong one
    // (one view's trace with the other's mirror solution was 12 mm off).
    let dir = tmp.path().join("dimmer");
    let o = bin()
        .args(["render", "--out"])
        .arg(&dir)
        .args(["--trajectory", "grid", "--contrast", "0.3"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let e = measure_rendered(&dir, 25);
    eprintln!(
        "dimmer catheter: {} ok; θ {:.3}/{:.3}°, Lc {:.3}/{:.3} mm",
        e.ok, e.theta_mean, e.theta_max, e.length_mean, e.length_max
    );
    assert!(e.ok >= 20, "only {} of 25 measured", e.ok);
    assert!(e.theta_max <= 1.0, "max θ error {}", e.theta_max);
    assert!(e.length_max <= 1.0, "max Lc error {}", e.length_max);
}

/// A catheter that differs from its background in hue, not brightness
/// ([`crate::recoloured_grid`]). `--channel blue` must give the grey recording's
/// numbers exactly; `--colour` at the catheter's colour must meet the bars.
#[test]
fn a_catheter_seen_by_its_colour() {
    let dir = crate::recoloured_grid();
    let rec = dir.to_str().unwrap();
    let (grey, _) = run_process("fixtures/paper-grid", &[]);
    let (blue, _) = run_process(rec, &["--channel", "blue"]);
    let shape = |csv: &str| -> Vec<Vec<String>> {
        rows(csv).into_iter().map(|r| r[..6].to_vec()).collect()
    };
    assert_eq!(shape(&grey), shape(&blue));
    // The catheter's grey level ≈ 215 under full light: (R, G, B) = (128, 40, 215).
    let (near, _) = run_process(rec, &["--colour", "128,40,215"]);
    let e = errors(&near, &crate::crate_path("fixtures/paper-grid"));
    assert_eq!(e.ok, 25);
    assert_bars("paper-grid by colour", &e, 1.0);
    // By luminance the catheter is the darker (half the default's contrast, the
    // clutter reversed): `--polarity dark` finds it as well.
    let (dark, _) = run_process(rec, &["--polarity", "dark"]);
    let e = errors(&dark, &crate::crate_path("fixtures/paper-grid"));
    assert_eq!(e.ok, 25);
    assert_bars("paper-grid, darker in luminance", &e, 1.0);
    // A malformed colour names the flag.
    let o = bin()
        .args(["process", rec, "--out", "/dev/null", "--colour", "12,3"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--colour wants R,G,B"));
}

/// `eval --seed 5 --json` of `looks` × `frames`, its recordings kept in `keep`, with
/// `extra` flags: the JSON it prints.
fn eval_kept(
    keep: &std::path::Path,
    looks: usize,
    frames: usize,
    extra: &[&str],
) -> serde_json::Value {
    let o = bin()
        .args([
            "eval",
            "--looks",
            &looks.to_string(),
            "--frames",
            &frames.to_string(),
        ])
        .args(["--seed", "5", "--json", "--keep"])
        .arg(keep)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// `eval` renders its looks, registers and measures them: its true-base figures are
/// those `process` gives on the recording it keeps (an independent path through the
/// CLI), its counts add up, and the registered base lies near the renderer's.
#[test]
fn eval_measures_kept_looks_as_process_does() {
    let tmp = crate::scratch();
    let keep = tmp.path().join("eval");
    let r = eval_kept(&keep, 1, 8, &[]);
    let look = &r["looks"][0];
    let in_view = look["in_view"].as_u64().unwrap();
    let measured = look["true_base"]["measured_in_view"].as_u64().unwrap();
    assert!(measured <= in_view && in_view <= 8, "{look}");
    let ok = look["true_base"]["statuses"]["ok"].as_u64().unwrap_or(0);
    assert_eq!(
        look["true_base"]["accuracy"]["frames"].as_u64().unwrap(),
        ok
    );
    let offset = look["registered_base_offset_mm"].as_f64().unwrap();
    assert!(offset < 1.0, "registered base {offset} mm off");
    // The tips' split along the line of sight covers the same frames, and the rig's
    // depth resolution there is a side-by-side pair's f·B/D² at the aim distance
    // within the tips' spread in depth (±40 % of D² over ±100 mm at 350–500 mm).
    let sight = &look["true_base"]["tip_sight"];
    assert_eq!(sight["frames"].as_u64().unwrap(), ok);
    let gross = look["true_base"]["accuracy"]["gross"].as_u64().unwrap();
    assert!(sight["gross_along_sight"].as_u64().unwrap() <= gross);
    // Split by where the true tips point, the same frames and gross errors.
    let by: Vec<&serde_json::Value> = sight["by_heading"].as_array().unwrap().iter().collect();
    let total = |k: &str| by.iter().map(|h| h[k].as_u64().unwrap()).sum::<u64>();
    assert_eq!((total("frames"), total("gross")), (ok, gross), "{sight}");
    let g = &look["look"]["rig"];
    let f_b_d2 = g["focal_px"].as_f64().unwrap() * g["baseline_mm"].as_f64().unwrap()
        / g["distance_mm"].as_f64().unwrap().powi(2);
    let px_per_mm = sight["right_px_per_mm"]["median"].as_f64().unwrap();
    assert!(
        px_per_mm > 0.6 * f_b_d2 && px_per_mm < 1.6 * f_b_d2,
        "{px_per_mm} px/mm against f·B/D² = {f_b_d2}"
    );
    // process on the kept recording (its rig.yaml carries the renderer's base).
    let (csv, _) = run_process(keep.join("look-00/measure").to_str().unwrap(), &[]);
    let e = errors(&csv, &keep.join("look-00/measure"));
    assert_eq!(e.ok as u64, ok);
    let eval_mean = look["true_base"]["accuracy"]["theta_deg"]["mean"]
        .as_f64()
        .unwrap();
    // process rounds θ to 5 decimals in its CSV.
    assert!(
        (e.theta_mean - eval_mean).abs() < 1e-4,
        "{} vs {eval_mean}",
        e.theta_mean
    );
    // And through the base it registered, which it keeps beside the recordings.
    let measure = keep.join("look-00/measure");
    let rig = keep.join("look-00/registered-rig.yaml");
    let (csv, _) = run_process(measure.to_str().unwrap(), &["--rig", rig.to_str().unwrap()]);
    let e = errors(&csv, &measure);
    let reg = &look["registered"];
    assert_eq!(e.ok as u64, reg["statuses"]["ok"].as_u64().unwrap_or(0));
    let reg_mean = reg["accuracy"]["theta_deg"]["mean"].as_f64().unwrap();
    assert!(
        (e.theta_mean - reg_mean).abs() < 1e-4,
        "{} vs {reg_mean} through the registered base",
        e.theta_mean
    );
}

/// `eval --only-look K` is look K of the whole run: the same light, rig and shapes
/// (its kept truth and every recorded frame byte for byte) and the same figures;
/// and `register-base` from the rough frame it keeps beside them lands where the
/// benchmark's registration did.
#[test]
fn eval_only_look_is_that_look_of_the_whole_run_and_its_registration_runs_again() {
    let tmp = crate::scratch();
    let run = |name: &str, extra: &[&str]| {
        let keep = tmp.path().join(name);
        let r = eval_kept(&keep, 2, 4, extra);
        (keep, r)
    };
    let (all_dir, all) = run("all", &[]);
    let (one_dir, one) = run("one", &["--only-look", "1"]);
    assert_eq!(one["looks"].as_array().unwrap().len(), 1);
    let (a, b) = (&all["looks"][1], &one["looks"][0]);
    assert_eq!(b["index"], 1);
    assert_eq!(a["look"], b["look"]);
    assert_eq!(a["true_base"], b["true_base"]);
    assert_eq!(a["registered"], b["registered"]);
    assert!(!one_dir.join("look-00").exists());
    for rec in [
        "measure/truth.csv",
        "measure/left/000003.png",
        "rest/right/000002.png",
    ] {
        let (x, y) = (
            all_dir.join("look-01").join(rec),
            one_dir.join("look-01").join(rec),
        );
        assert_eq!(
            std::fs::read(&x).unwrap(),
            std::fs::read(&y).unwrap(),
            "{rec}"
        );
    }
    // The registration again, from the kept rough frame, with the CLI's defaults.
    let look = one_dir.join("look-01");
    let again = tmp.path().join("again.yaml");
    let o = bin()
        .arg("register-base")
        .arg("--rig")
        .arg(look.join("guess-rig.yaml"))
        .arg("--rest")
        .arg(look.join("rest"))
        .arg("--bent")
        .arg(format!("{}:1", look.join("bent1").display()))
        .arg("--bent")
        .arg(format!("{}:2", look.join("bent2").display()))
        .arg("--out")
        .arg(&again)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let base = |p: &std::path::Path| {
        tendonscope::vision::Rig::load(p)
            .unwrap()
            .left_from_base
            .unwrap()
    };
    let (kept, redone) = (base(&look.join("registered-rig.yaml")), base(&again));
    let shift_mm = (kept.translation.vector - redone.translation.vector).norm();
    // ‖R₁ − R₂‖ is √2 times the angle between them for small angles (the acos of
    // a trace rounded over 3 is NaN).
    let turn_deg = ((kept.rotation.matrix() - redone.rotation.matrix()).norm()
        / std::f64::consts::SQRT_2)
        .to_degrees();
    // The rig file keeps 6 decimals or more: far below a micrometre and 1e-3°.
    assert!(
        shift_mm < 1e-3 && turn_deg < 1e-3,
        "{shift_mm} mm, {turn_deg}°"
    );
}

/// `eval --flat-shading` draws the same looks, rigs and shapes as without it and
/// renders them with uniform shading: the catheter's grey across its width is then
/// the same on both limbs, where the lit look's differ.
#[test]
fn eval_with_flat_shading_keeps_its_looks_and_drops_the_light() {
    let tmp = crate::scratch();
    let run = |name: &str, extra: &[&str]| {
        let keep = tmp.path().join(name);
        let r = eval_kept(&keep, 1, 2, extra);
        (r["looks"][0]["look"].clone(), keep)
    };
    let (lit, lit_dir) = run("lit", &[]);
    let (flat, flat_dir) = run("flat", &["--flat-shading"]);
    assert_eq!(lit["appearance"]["flat_shading"], false);
    assert_eq!(flat["appearance"]["flat_shading"], true);
    let mut same = flat.clone();
    same["appearance"]["flat_shading"] = lit["appearance"]["flat_shading"].clone();
    assert_eq!(same, lit, "the flag changes the look beyond its shading");
    for name in ["truth.csv", "rig.yaml"] {
        let read =
            |d: &std::path::Path| std::fs::read(d.join("look-00/measure").join(name)).unwrap();
        assert_eq!(read(&lit_dir), read(&flat_dir), "{name}");
    }
    // The rest recording's straight tube: the grey of each limb's inner third, along
    // the tube, against the other's. Lit, they differ by the light's shading.
    let limbs = |d: &std::path::Path| -> f64 {
        let rest = d.join("look-00/rest");
        let rec = tendonscope::source::recording::Recording::open(&rest).unwrap();
        let pair = tendonscope::source::recording::read_pairs(&rec, 1).remove(0);
        let img = &pair.left;
        let (w, h) = (img.width, img.height);
        let bright = img.data.iter().copied().max().unwrap() as f64;
        let bg = {
            let mut v = img.data.clone();
            v.sort_unstable();
            v[v.len() / 2] as f64
        };
        // Per row, the run of tube pixels (above halfway from the ground to the
        // brightest): its left and right thirds' mean grey.
        let (mut left, mut right, mut n) = (0.0, 0.0, 0usize);
        for y in h / 4..3 * h / 4 {
            let row = &img.data[y * w..(y + 1) * w];
            let inside: Vec<usize> = (0..w)
                .filter(|&x| row[x] as f64 > 0.5 * (bg + bright))
                .collect();
            let (Some(&a), Some(&b)) = (inside.first(), inside.last()) else {
                continue;
            };
            if b - a < 9 || inside.len() != b - a + 1 {
                continue;
            }
            let third = (b - a + 1) / 3;
            left +=
                row[a + 1..a + third].iter().map(|v| *v as f64).sum::<f64>() / (third - 1) as f64;
            right +=
                row[b + 1 - third..b].iter().map(|v| *v as f64).sum::<f64>() / (third - 1) as f64;
            n += 1;
        }
        assert!(n > 20, "tube rows found: {n}");
        (left - right).abs() / n as f64
    };
    let (lit_diff, flat_diff) = (limbs(&lit_dir), limbs(&flat_dir));
    // Uniform shading: the limbs agree within the sensor noise's share (a few grey
    // levels over a third's mean); lit, at least twice as far apart.
    assert!(
        flat_diff < 3.0,
        "uniform shading: limbs {flat_diff:.1} grey apart"
    );
    assert!(
        lit_diff > 2.0 * flat_diff.max(1.0),
        "lit {lit_diff:.1}, flat {flat_diff:.1}"
    );
}

/// A rig whose base frame is 2 cm beside the catheter (a lab's world origin at the
/// sheath exit, not on the axis): the catheter is still found in every frame (never
/// `no_catheter`; before the search: all 25), each row says how far it lies from the
/// base's projection, no frame is `ok` (`base_off` or `fit_failed`), and the summary
/// points to `register-base`.
#[test]
fn an_offset_base_still_finds_the_catheter_and_says_how_far_off_it_is() {
    use tendonscope::vision::rig::pose;
    let tmp = crate::scratch();
    let dir = tmp.path().join("grid");
    let src = crate::crate_path("fixtures/paper-grid");
    copy_recording(&src, &dir, &["truth.csv", "timestamps.csv", "robot.yaml"]);
    let mut rig = tendonscope::vision::Rig::load(src.join("rig.yaml")).unwrap();
    let b = rig.left_from_base.unwrap();
    // 20 mm along the base's x: ≈ 40 px, most of a tube width, in the left view.
    let moved = b.translation.vector + b.rotation * nalgebra::Vector3::new(20.0, 0.0, 0.0);
    rig.left_from_base = Some(pose(*b.rotation.matrix(), moved));
    rig.save(dir.join("rig.yaml")).unwrap();
    let (csv, summary) = run_process(dir.to_str().unwrap(), &[]);
    let r = rows(&csv);
    assert_eq!(r.len(), 25);
    for row in &r {
        assert_ne!(row[2], "no_catheter", "{row:?}");
        // Never a confident number through a base that far off.
        assert_ne!(row[2], "ok", "{row:?}");
    }
    assert!(r.iter().any(|row| row[2] == "base_off"));
    let n = r[0].len();
    let left_off: Vec<f64> = r.iter().map(|row| row[n - 2].parse().unwrap()).collect();
    let mut sorted = left_off.clone();
    sorted.sort_by(f64::total_cmp);
    // The base projects ≈ 40 px beside the tube in the left view (20 mm at ≈ 400 mm
    // with f ≈ 800 px, less the view's foreshortening).
    assert!(sorted[12] > 20.0 && sorted[12] < 50.0, "{sorted:?}");
    assert!(summary.contains("register-base"), "{summary}");
}

/// The README's new-rig walkthrough on the twin of the other lab's rig
/// ([`crate::green_lab`]: a white 2.5 mm catheter with a 2 mm red cap in front of
/// green cloth, in colour, cameras 90° apart at 190 and 230 mm, f 630 px): the lab's
/// calibration gives world→camera poses with the world origin 3.7 mm beside the
/// catheter's axis and one rotation at float precision. `rig --from-poses` accepts
/// it; `process` without registration finds the catheter in every frame and says the
/// base is off; `register-base --rest` alone moves the base onto the axis; then the
/// frames are measured by the catheter's colour, the cap's near edge read as the
/// bending section's end — the issue's bars: ≥ 95 % measured, θ ≤ 0.5° and
/// Lc ≤ 0.3 mm mean.
#[test]
fn a_new_rig_walkthrough_on_the_colour_twin_of_a_small_catheter() {
    let tmp = crate::scratch();
    let robot = crate::capped_robot();
    let lab = crate::green_lab();
    let (rec, rest) = (&lab.sweep, &lab.rest);
    let colour = ["--colour", "230,230,225"];
    // The lab's calibration: world origin 3.7 mm along the base's x, R2 at f32.
    let truth = tendonscope::vision::Rig::load(rec.join("rig.yaml")).unwrap();
    let base = truth.left_from_base.unwrap();
    let world_in_base = nalgebra::Vector3::new(3.7, 0.0, 0.0);
    let left_from_world = tendonscope::vision::rig::pose(
        *base.rotation.matrix(),
        base.translation.vector + base.rotation * world_in_base,
    );
    let right_from_world = truth.right_from_left * left_from_world;
    let m = |name: &str, rows: usize, cols: usize, v: Vec<f64>| {
        super::twin::cv_matrix(name, rows, cols, &v)
    };
    let rm = |r: &nalgebra::Matrix3<f64>| (0..9).map(|k| r[(k / 3, k % 3)]).collect::<Vec<_>>();
    let tv = |t: nalgebra::Vector3<f64>| vec![t.x, t.y, t.z];
    let mut y = String::from("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n");
    y += &m("K1", 3, 3, rm(&truth.left.k));
    y += &m("D1", 1, 5, truth.left.dist[..5].to_vec());
    y += &m("R1", 3, 3, rm(left_from_world.rotation.matrix()));
    y += &m("T1", 3, 1, tv(left_from_world.translation.vector));
    y += &m("K2", 3, 3, rm(&truth.right.k));
    y += &m("D2", 1, 5, truth.right.dist[..5].to_vec());
    let r2: Vec<f64> = rm(right_from_world.rotation.matrix())
        .into_iter()
        .map(|v| v as f32 as f64)
        .collect();
    y += &m("R2", 3, 3, r2);
    y += &m("T2", 3, 1, tv(right_from_world.translation.vector));
    let poses = tmp.path().join("lab-poses.yaml");
    std::fs::write(&poses, y).unwrap();
    let rig = tmp.path().join("rig.yaml");
    let o = bin()
        .args(["rig", "--from-poses"])
        .arg(&poses)
        .arg("--out")
        .arg(&rig)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Unregistered: the catheter is found in every frame, the rows say how far off.
    let process = |extra: &[&str]| {
        let out = tmp.path().join("results.csv");
        let o = bin()
            .args(["process", rec.to_str().unwrap(), "--rig"])
            .arg(&rig)
            .args(["--robot", robot.to_str().unwrap(), "--out"])
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        (
            std::fs::read_to_string(&out).unwrap(),
            String::from_utf8_lossy(&o.stdout).to_string(),
        )
    };
    let (csv, summary) = process(&colour);
    let r = rows(&csv);
    assert!(r.iter().all(|row| row[2] != "no_catheter"), "{summary}");
    assert!(summary.contains("register-base"), "{summary}");
    // register-base from the rest recording alone, from the lab's frame.
    let o = bin()
        .args(["register-base", "--rig"])
        .arg(&rig)
        .args(["--robot", robot.to_str().unwrap(), "--rest"])
        .arg(rest)
        .args(["--frames", "3"])
        .args(colour)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("kept from the starting frame"), "{out}");
    let reg = tendonscope::vision::Rig::load(&rig)
        .unwrap()
        .left_from_base
        .unwrap();
    let moved = (reg.translation.vector - base.translation.vector).norm();
    eprintln!("small catheter: registered base {moved:.3} mm from the renderer's\n{out}");
    assert!(moved < 0.5, "registered base {moved} mm off");
    let (csv, summary) = process(&colour);
    eprintln!("{summary}");
    let e = errors(&csv, rec);
    assert!(e.ok >= 38, "{} of 40 measured", e.ok);
    let bars = Bars {
        theta_mean_deg: 0.5,
        theta_max_deg: 5.0,
        phi_mean_deg: 1.0,
        length_mean_mm: 0.3,
        length_max_mm: 1.0,
        tension_mean_n: 0.3,
    };
    assert_within("colour twin, registered from rest", &e, &bars);
    assert_eq!(e.gross_covered, e.gross, "a gross error outside 3 SD");
}

/// A recording frame whose image claims 20000×20000 pixels (a decompression bomb's
/// header) is that frame's `size_mismatch`, refused before decoding; the run goes on.
#[test]
fn an_oversized_frame_in_a_recording_is_its_own_status() {
    let tmp = crate::scratch();
    let dir = tmp.path().join("grid");
    let src = crate::crate_path("fixtures/paper-grid");
    copy_recording(
        &src,
        &dir,
        &["truth.csv", "timestamps.csv", "robot.yaml", "rig.yaml"],
    );
    std::fs::write(
        dir.join("left/000003.png"),
        super::server::png_header(20000, 20000),
    )
    .unwrap();
    let (csv, _) = run_process(dir.to_str().unwrap(), &[]);
    let r = rows(&csv);
    assert_eq!(r.len(), 25);
    assert_eq!(r[3][2], "size_mismatch", "{:?}", r[3]);
    assert_eq!(r.iter().filter(|x| x[2] == "ok").count(), 24);
}

/// The accuracy issue's six sweeps (seed and light moved from the fixtures' default
/// look, JPEG at quality 90), at 40 frames each (1 s at 40 Hz). Every frame gets a
/// row and at least 38 of 40 are measured; every ok frame more than 1° or 1 mm off
/// lies within 3 of its reported SDs or is flagged (`inconsistent`, with the check
/// against time on: a continuous sweep); the 2-SD
/// coverage is at least 85 %. Seeds 11–15 meet the issue's mean bars. Seed 16
/// (light from 128°, the other side) does not: the edges' shading correction leaves
/// θ 0.53°, ϕ 0.66°, Lc 0.37 mm, 0.39 N mean (docs/NOTES.md); it asserts that level
/// (+25 %) so that it cannot get worse unnoticed.
#[test]
fn the_six_sweeps_with_the_light_moved_give_no_confident_gross_error() {
    let looks: [(&str, &str, &str); 6] = [
        ("11", "223", "57"),
        ("12", "276", "24"),
        ("13", "329", "41"),
        ("14", "22", "58"),
        ("15", "75", "25"),
        ("16", "128", "42"),
    ];
    for (seed, az, el) in looks {
        let tmp = crate::scratch();
        let dir = tmp.path().join("sweep");
        let o = bin()
            .args(["render", "--out"])
            .arg(&dir)
            .args([
                "--trajectory",
                "sweep",
                "--duration-s",
                "1",
                "--rate-hz",
                "40",
            ])
            .args(["--format", "jpg", "--jpeg-quality", "90", "--seed", seed])
            .args(["--light-azimuth-deg", az, "--light-elevation-deg", el])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let name = format!("seed {seed}, light {az}°/{el}°");
        let (csv, summary) = run_process(dir.to_str().unwrap(), &["--time-check"]);
        eprintln!("{summary}");
        assert_eq!(rows(&csv).len(), 40);
        let e = errors(&csv, &dir);
        assert!(e.ok >= 38, "{name}: {} of 40 measured", e.ok);
        eprintln!(
            "{name}: gross {} ({} within 3 SD)",
            e.gross, e.gross_covered
        );
        assert_eq!(
            e.gross_covered, e.gross,
            "{name}: a gross error outside 3 SD"
        );
        assert_covered(&name, &e);
        let bars = if seed == "16" {
            Bars {
                theta_mean_deg: 0.66,
                phi_mean_deg: 0.83,
                length_mean_mm: 0.47,
                tension_mean_n: 0.49,
                ..BARS
            }
        } else {
            BARS
        };
        // The means only: the maxima are the gross errors above.
        assert_within(
            &name,
            &e,
            &Bars {
                theta_max_deg: f64::INFINITY,
                length_max_mm: f64::INFINITY,
                ..bars
            },
        );
    }
}

/// The colour twin of the other lab's rig ([`crate::green_lab`]: a white 2.5 mm
/// bending section with a 2 mm red cap leaving a green sheath in front of green
/// cloth, cameras 90° apart at 190 and 230 mm) through the renderer's base. The
/// images are colour and show the scene's colours where the renderer puts them;
/// `--colour` at the catheter's white measures every frame, the robot file declaring
/// the cap (`tip_cap_mm`): the end is the half of the cap's boundary circle that
/// faces the camera (README). Every gross error lies within 3 SD. By luminance alone
/// the larger bends are `no_catheter`: the white tube's shadowed limb (≈ 103 grey)
/// matches the green cloth's luminance (≈ 95) — the case `--colour` is for.
#[test]
fn the_colour_twin_with_a_red_cap_is_measured_by_its_colour() {
    use opencv::prelude::*;
    let rec = &crate::green_lab().sweep;
    let robot = crate::capped_robot();
    // Frame 0 is straight: the cap's centre projects where the truth's tip + 1 mm
    // along the axis does; background far from the tube is green.
    let img = opencv::imgcodecs::imread(
        rec.join("left/000000.png").to_str().unwrap(),
        opencv::imgcodecs::IMREAD_COLOR,
    )
    .unwrap();
    assert_eq!(img.channels(), 3);
    let rig = tendonscope::vision::Rig::load(rec.join("rig.yaml")).unwrap();
    let pose = rig
        .cam_from_base(tendonscope::vision::rig::View::Left)
        .unwrap();
    use tendonscope::vision::rig::PoseExt;
    let cap_px = rig
        .left
        .project(&pose.apply(&nalgebra::Vector3::new(0.0, 0.0, 24.0)))
        .unwrap();
    let px = |x: f64, y: f64| -> [f64; 3] {
        let v = img
            .at_2d::<opencv::core::Vec3b>(y.round() as i32, x.round() as i32)
            .unwrap();
        [v[2] as f64, v[1] as f64, v[0] as f64]
    };
    let cap = px(cap_px.x, cap_px.y);
    assert!(
        cap[0] > cap[1] + 60.0 && cap[0] > cap[2] + 60.0,
        "cap {cap:?}"
    );
    let cloth = px(40.0, 460.0);
    assert!(
        cloth[1] > cloth[0] + 30.0 && cloth[1] > cloth[2] + 30.0,
        "cloth {cloth:?}"
    );
    // Luminance would hide the cap (≈ 90 against the cloth's ≈ 95); its colour
    // distance from white is large: the tube ends where the cap begins.
    let (csv, summary) = run_process(
        rec.to_str().unwrap(),
        &[
            "--robot",
            robot.to_str().unwrap(),
            "--colour",
            "230,230,225",
        ],
    );
    eprintln!("{summary}");
    let e = errors(&csv, &rec);
    assert!(e.ok >= 38, "{} of 40 measured", e.ok);
    assert_within(
        "colour twin, red cap, by colour",
        &e,
        &Bars {
            theta_mean_deg: 0.5,
            theta_max_deg: 5.0,
            phi_mean_deg: 0.7,
            length_mean_mm: 0.3,
            length_max_mm: 1.0,
            tension_mean_n: 0.3,
        },
    );
    assert_eq!(e.gross_covered, e.gross, "a gross error outside 3 SD");
}

/// `shapes` (frame index, shape) rendered with `look` through `rig` in a scratch
/// folder, each frame's noise following its index as in the eval's recordings, and
/// measured as [`assert_measured_within_gross`] does.
fn assert_rendered_within_gross(
    rig: tendonscope::vision::Rig,
    robot: tendonscope::model::Robot,
    look: &tendonscope::twin::Appearance,
    shapes: &[(usize, tendonscope::model::Configuration)],
) {
    let scratch = crate::scratch();
    let pairs = crate::render_at_frames(scratch.path(), &rig, &robot, look, shapes);
    let frames: Vec<_> = shapes.iter().map(|(i, q)| (&pairs[*i], *q)).collect();
    assert_measured_within_gross(rig, robot, &frames);
}

/// Each of `frames` measured `ok` through `rig`, within 1 mm and 1° (gross) of its
/// shape.
fn assert_measured_within_gross(
    rig: tendonscope::vision::Rig,
    robot: tendonscope::model::Robot,
    frames: &[(
        &tendonscope::vision::StereoFrame,
        tendonscope::model::Configuration,
    )],
) {
    use tendonscope::model::LoadModel;
    use tendonscope::pipeline::{Pipeline, PipelineOptions, Status};
    let pipe = Pipeline::new(rig, LoadModel::new(robot), PipelineOptions::default()).unwrap();
    for (f, q) in frames {
        let e = pipe.process(f.left.view(), f.right.view());
        assert_eq!(e.status, Status::Ok, "{q:?}");
        let dl = e.length_mm.unwrap() - q.length_mm;
        let dth = e.theta_deg.unwrap() - q.theta_deg();
        eprintln!(
            "θ {:.1}°: Lc {dl:+.2} mm (SD {:.2}), θ {dth:+.2}°",
            q.theta_deg(),
            e.length_sd_mm.unwrap()
        );
        assert!(
            dl.abs() < 1.0 && dth.abs() < 1.0,
            "{q:?}: Lc {dl:+.2} mm, θ {dth:+.2}°"
        );
    }
}

/// A tip pointing towards the cameras, lit from the side (drawn by `eval --seed
/// 600`, look 5): its last 8 mm turn away from the light, and where that shaded
/// stretch begins both views read an end that agrees with the other's (a near rim
/// in one, a far rim in the other). The fit through those ends used to be taken,
/// 7.8 mm short with an SD of 0.24 mm; the images show the tube going on past it
/// (a third of the body's contrast), so the look at the ends that reaches the real
/// end is kept. The failure needs frame 20's noise: 21 frames are rendered.
#[test]
fn a_shaded_stretch_before_the_end_is_not_taken_for_the_end() {
    use tendonscope::model::{Configuration, Robot};
    use tendonscope::twin::{Appearance, Background, RigSpec};
    let robot = Robot::paper(4);
    let look = Appearance {
        seed: 13580907064162610164,
        light_azimuth_deg: 90.90247518473372,
        light_elevation_deg: 29.8845249596188,
        brightness: 0.9486199038894532,
        contrast: 0.6152463620826338,
        noise_sigma: 3.903794116483045,
        blur_sigma_px: 0.6356385091911954,
        background: Background::Plain,
        ..Appearance::default()
    };
    let rig = RigSpec {
        focal_px: 922.7455132374248,
        baseline_mm: 84.54541577810251,
        distance_mm: 458.4811588941549,
        view_azimuth_deg: -27.633170934066946,
        ..RigSpec::default()
    }
    .build();
    let q = Configuration::from_degrees(67.706931, 198.842864, 153.498931);
    let scratch = crate::scratch();
    let pairs = crate::render_frames(scratch.path(), &rig, &robot, &look, &[q; 21]);
    let last: Vec<_> = pairs.iter().skip(17).map(|f| (f, q)).collect();
    assert_measured_within_gross(rig, robot, &last);
}

/// Renders `q` as frame `frame` of a look (its noise as the eval drew it) and
/// measures that frame with the rig's own base.
fn measure_frame_at(
    rig: tendonscope::vision::Rig,
    robot: tendonscope::model::Robot,
    look: &tendonscope::twin::Appearance,
    frame: usize,
    q: tendonscope::model::Configuration,
) -> tendonscope::pipeline::Estimate {
    use tendonscope::model::LoadModel;
    use tendonscope::pipeline::{Pipeline, PipelineOptions};
    let scratch = crate::scratch();
    let pairs = crate::render_at_frames(scratch.path(), &rig, &robot, look, &[(frame, q)]);
    let pipe = Pipeline::new(rig, LoadModel::new(robot), PipelineOptions::default()).unwrap();
    pipe.process(pairs[frame].left.view(), pairs[frame].right.view())
}

/// The frame is `ok` and its θ and Lc errors lie within 3 reported SDs of `q`.
fn assert_ok_within_3_sd(
    e: &tendonscope::pipeline::Estimate,
    q: &tendonscope::model::Configuration,
) {
    assert_eq!(e.status, tendonscope::pipeline::Status::Ok, "{q:?}");
    let dth = e.theta_deg.unwrap() - q.theta_deg();
    let dl = e.length_mm.unwrap() - q.length_mm;
    let (sd_th, sd_l) = (e.theta_sd_deg.unwrap(), e.length_sd_mm.unwrap());
    eprintln!("θ {dth:+.2}° (SD {sd_th:.2}), Lc {dl:+.2} mm (SD {sd_l:.2})");
    assert!(
        dth.abs() <= 3.0 * sd_th && dl.abs() <= 3.0 * sd_l,
        "θ {dth:+.2}° (SD {sd_th:.2}), Lc {dl:+.2} mm (SD {sd_l:.2})"
    );
}

/// A tube hanging down, lit from high above (drawn by `eval --seed 10052`, look 9:
/// light at 65° elevation, a sharp image, noise 1.9): its tip points away from the
/// cameras, and the last few pixels before the outline's end (the tube's underside
/// near the rim) are the ground's grey, so both views read the end about at the
/// face's centre, 4.5 px short of the rim's reach, and agree on it. The fit came out
/// 2.07 mm short with an Lc SD of 0.41 mm (5 SD off). The end is faint there (the
/// tube just before it under 2 noise σ above the ground) and its SD now allows for
/// an end anywhere up to the rim's reach.
#[test]
fn a_faint_end_short_of_the_rim_is_within_its_uncertainty() {
    use tendonscope::model::{Configuration, Robot};
    use tendonscope::twin::{Appearance, Background, RigSpec};
    let robot = Robot::paper(4);
    let look = Appearance {
        seed: 6288462232252584904,
        light_azimuth_deg: 34.933716807545,
        light_elevation_deg: 65.40484524013743,
        brightness: 0.8944316145014453,
        contrast: 0.6726275987167378,
        noise_sigma: 1.862969833295208,
        blur_sigma_px: 0.5266660646846345,
        background: Background::Gradient,
        ..Appearance::default()
    };
    let rig = RigSpec {
        focal_px: 948.6114766882753,
        baseline_mm: 68.20409560294163,
        distance_mm: 394.84597319994975,
        view_azimuth_deg: 33.34314196280921,
        ..RigSpec::default()
    }
    .build();
    let q = Configuration::from_degrees(14.499289, 64.575662, 158.529657);
    let e = measure_frame_at(rig, robot, &look, 13, q);
    assert_ok_within_3_sd(&e, &q);
    assert!(e.tip_faint.iter().any(|f| *f), "{:?}", e.tip_faint);
}

/// A length that would rest on one faint end (drawn by `eval --seed 10051`, look 5:
/// cluttered, contrast 0.54, noise 3.9, blur 1.08 px): the right view reads no end,
/// the left view's end stands barely above the ground, and the fit through it came
/// out 7.9 mm long. Where the tube stops the images do not say: the frame is
/// `tip_not_visible`, its shape kept in `rejected` for diagnosis.
#[test]
fn a_length_resting_on_one_faint_end_is_not_measured() {
    use tendonscope::model::{Configuration, Robot};
    use tendonscope::pipeline::Status;
    use tendonscope::twin::{Appearance, Background, RigSpec};
    let robot = Robot::paper(4);
    let look = Appearance {
        seed: 1240038452025354549,
        light_azimuth_deg: 202.11289087792113,
        light_elevation_deg: 32.2836297344776,
        brightness: 1.08687989793289,
        contrast: 0.5392206972407398,
        noise_sigma: 3.931385471015113,
        blur_sigma_px: 1.0849929757891303,
        background: Background::Cluttered,
        ..Appearance::default()
    };
    let rig = RigSpec {
        focal_px: 865.3913663240726,
        baseline_mm: 86.31487697082503,
        distance_mm: 417.2826343613952,
        view_azimuth_deg: -25.443996788273164,
        ..RigSpec::default()
    }
    .build();
    let q = Configuration::from_degrees(75.888163, 34.130258, 152.835618);
    let e = measure_frame_at(rig, robot, &look, 39, q);
    assert_eq!(e.status, Status::TipNotVisible, "{e:?}");
    assert_eq!(
        e.tip_seen.iter().filter(|s| **s).count(),
        1,
        "{:?}",
        e.tip_seen
    );
    assert!(e.tip_faint.iter().any(|f| *f), "{:?}", e.tip_faint);
    let kept = e.rejected.unwrap().length_mm.unwrap();
    // The shape the fit gave is the gross error the status keeps from the numbers.
    assert!((kept - q.length_mm).abs() > 1.0, "kept {kept} mm");
    assert_eq!(e.length_mm, None);
}

/// A low-contrast tube lit from the side before clutter (drawn by `eval --seed
/// 10054`, look 4: contrast 0.58, blur 1.15 px, noise 2.8): in the right view a bright
/// rod touches the tube's shaded limb just below the mount, and the trace ends
/// there. The two views' ends then pull the fit apart until it fails outright (as
/// frames the body cannot take did): each view's end is left out in turn and the
/// fit from the other one's stands, its SD as wide as one view's end leaves it.
#[test]
fn a_fit_that_fails_from_both_ends_is_tried_from_each_end_alone() {
    use tendonscope::model::{Configuration, LoadModel, Robot};
    use tendonscope::pipeline::{Pipeline, PipelineOptions};
    use tendonscope::twin::{Appearance, Background, RigSpec};
    let robot = Robot::paper(4);
    let look = Appearance {
        seed: 4330598884745369811,
        light_azimuth_deg: 60.04486038636359,
        light_elevation_deg: 25.473168455290065,
        brightness: 0.9421016210041362,
        contrast: 0.5808030635289173,
        noise_sigma: 2.806588707839181,
        blur_sigma_px: 1.1549749247273953,
        background: Background::Cluttered,
        ..Appearance::default()
    };
    let rig = RigSpec {
        focal_px: 941.9003244472657,
        baseline_mm: 89.1669887672741,
        distance_mm: 450.36990274147524,
        view_azimuth_deg: 39.25923028245097,
        ..RigSpec::default()
    }
    .build();
    let q = Configuration::from_degrees(40.092095, 144.291260, 156.621010);
    let scratch = crate::scratch();
    let pairs = crate::render_frames(scratch.path(), &rig, &robot, &look, &[q; 5]);
    let pipe = Pipeline::new(rig, LoadModel::new(robot), PipelineOptions::default()).unwrap();
    for f in &pairs {
        assert_ok_within_3_sd(&pipe.process(f.left.view(), f.right.view()), &q);
    }
}

/// Bright rods of clutter across the tube (drawn by `eval --seed 10056`, look 16:
/// cluttered, light from 152° at 54°): a view's trace ends where one crosses, and the
/// fit from that end disagrees with the images. Traced again across the gap, both
/// views' ends are seen and agree, and the frame is measured.
#[test]
fn a_frame_whose_fit_fails_is_traced_again_across_the_gaps() {
    use tendonscope::model::{Configuration, Robot};
    use tendonscope::twin::{Appearance, Background, RigSpec};
    let robot = Robot::paper(4);
    let look = Appearance {
        seed: 5556878633762266055,
        light_azimuth_deg: 151.95030245485717,
        light_elevation_deg: 53.55146293526876,
        brightness: 0.9354060745465967,
        contrast: 0.8167441864321796,
        noise_sigma: 2.246534462787328,
        blur_sigma_px: 0.5444829239646055,
        background: Background::Cluttered,
        ..Appearance::default()
    };
    let rig = RigSpec {
        focal_px: 882.8988619897049,
        baseline_mm: 61.98279662862761,
        distance_mm: 407.99589319677267,
        view_azimuth_deg: -10.782939340993796,
        ..RigSpec::default()
    }
    .build();
    // Frame 61 of that look's recording (each frame's noise is its own).
    let q = Configuration::from_degrees(19.412777, 155.686163, 158.651674);
    let scratch = crate::scratch();
    let pairs = crate::render_frames(scratch.path(), &rig, &robot, &look, &[q; 62]);
    let frames: Vec<_> = pairs.iter().skip(61).map(|f| (f, q)).collect();
    assert_measured_within_gross(rig, robot, &frames);
}

/// A dim, soft tube on a plain ground (drawn by `eval --seed 700`, look 13: contrast
/// 0.50, blur 1.08 px, noise 2.3): its edges stay under the fixed threshold, so the
/// search near the base found nothing and every frame was `no_catheter`, its rest
/// and bent recordings too (no registration). Looked for again at the threshold the
/// image's noise allows, it is found and measured.
#[test]
fn a_tube_too_dim_for_the_fixed_threshold_is_found_at_its_noise_threshold() {
    use tendonscope::model::{Configuration, Robot};
    use tendonscope::twin::{Appearance, Background, RigSpec};
    let robot = Robot::paper(4);
    let look = Appearance {
        seed: 16994752350570135845,
        light_azimuth_deg: 82.2278506836918,
        light_elevation_deg: 30.936844636383544,
        brightness: 1.060203268868326,
        contrast: 0.5005870905786847,
        noise_sigma: 2.3352905727176188,
        blur_sigma_px: 1.0849928292076836,
        background: Background::Plain,
        ..Appearance::default()
    };
    let rig = RigSpec {
        focal_px: 945.1898893097032,
        baseline_mm: 54.36074036521937,
        distance_mm: 362.0102424827475,
        view_azimuth_deg: -20.894073382948157,
        ..RigSpec::default()
    }
    .build();
    let shapes = [
        Configuration::from_degrees(0.0, 0.0, robot.length_mm),
        Configuration::from_degrees(35.0, 120.0, 155.0),
        Configuration::from_degrees(60.0, 250.0, 150.0),
    ];
    let scratch = crate::scratch();
    let pairs = crate::render_frames(scratch.path(), &rig, &robot, &look, &shapes);
    let frames: Vec<_> = pairs.iter().zip(shapes).collect();
    assert_measured_within_gross(rig, robot, &frames);
}

/// A dim tube on a cluttered ground (drawn by `eval --seed 10064`, look 0: contrast
/// 0.64, brightness 0.79, blur 0.87 px): at rest a dark rod leaves the mount beside
/// it in the left view, and in the right view another continues in line past its
/// end to the image's border. Both views are found only at their noise's threshold,
/// and the right view's trace there reaches no end; it stood only with one, so
/// every rest frame but one was `no_catheter` and the look's registration failed.
/// Taken without its end (the left view's sets the length), the frame is measured.
#[test]
fn a_dim_trace_carried_past_the_end_by_clutter_still_finds_the_tube() {
    use tendonscope::model::{Configuration, Robot};
    use tendonscope::twin::{Appearance, Background, RigSpec};
    let robot = Robot::paper(4);
    let look = Appearance {
        seed: 14894562298198999300,
        light_azimuth_deg: 109.44073705307756,
        light_elevation_deg: 58.92860941834315,
        brightness: 0.7916067103531552,
        contrast: 0.6398675603634896,
        noise_sigma: 1.142683644864992,
        blur_sigma_px: 0.8704325928305814,
        background: Background::Cluttered,
        ..Appearance::default()
    };
    let rig = RigSpec {
        focal_px: 989.1358250886553,
        baseline_mm: 71.88765335853287,
        distance_mm: 429.96768398072845,
        view_azimuth_deg: 0.475688364084931,
        ..RigSpec::default()
    }
    .build();
    // The rest recording's frame 0.
    let q = Configuration::from_degrees(0.0, 0.0, robot.length_mm);
    let scratch = crate::scratch();
    let pairs = crate::render_frames(scratch.path(), &rig, &robot, &look, &[q]);
    let frames: Vec<_> = pairs.iter().map(|f| (f, q)).collect();
    assert_measured_within_gross(rig, robot, &frames);
}

/// Tracking the sweep (each frame from the previous one's shape, half the stations)
/// measures it as the full search does: every frame, no error over 1° or 1 mm, and
/// means within 0.03° and 0.03 mm of the full search's (on the six light sweeps of
/// #7 the means moved by −0.09…+0.02°).
#[test]
fn tracking_the_sweep_measures_it_as_well_as_the_full_search() {
    use tendonscope::model::{LoadModel, Robot};
    use tendonscope::pipeline::{MotionLimits, Pipeline, PipelineOptions, Status, Tracker};
    use tendonscope::source::recording::{read_pairs, Recording};
    use tendonscope::vision::rig::Rig;
    let dir = crate::crate_path("fixtures/sweep");
    let rec = Recording::open(&dir).unwrap();
    let truth = rec.truth.clone().unwrap();
    let pipe = Pipeline::new(
        Rig::load(dir.join("rig.yaml")).unwrap(),
        LoadModel::new(Robot::from_file(dir.join("robot.yaml")).unwrap()),
        PipelineOptions::default(),
    )
    .unwrap();
    let frames = read_pairs(&rec, usize::MAX);
    // (mean |Δθ|, max |Δθ|, mean |ΔLc|, max |ΔLc|, mean edges used) over ok frames.
    let measure = |tracking: bool| {
        let mut tracker = Tracker::new(&pipe, Some(MotionLimits::default()), tracking);
        let mut e = [0.0f64; 5];
        for (k, f) in frames.iter().enumerate() {
            let est = tracker.process(rec.frames[k].time_s, f.left.view(), f.right.view());
            assert_eq!(est.status, Status::Ok, "frame {k}, tracking {tracking}");
            let t = truth[k].unwrap();
            let dth = (est.theta_deg.unwrap() - t.theta_deg()).abs();
            let dl = (est.length_mm.unwrap() - t.length_mm).abs();
            e = [
                e[0] + dth,
                e[1].max(dth),
                e[2] + dl,
                e[3].max(dl),
                e[4] + est.points_used as f64,
            ];
        }
        let n = frames.len() as f64;
        [e[0] / n, e[1], e[2] / n, e[3], e[4] / n]
    };
    let full = measure(false);
    let tracked = measure(true);
    eprintln!("full {full:.3?}, tracked {tracked:.3?}");
    assert!(
        tracked[4] < 0.6 * full[4],
        "tracking used {} edges, the full search {}",
        tracked[4],
        full[4]
    );
    assert!(
        tracked[1] < 1.0 && tracked[3] < 1.0,
        "tracked max errors {tracked:?}"
    );
    assert!(
        tracked[0] <= full[0] + 0.03,
        "θ mean {} vs {}",
        tracked[0],
        full[0]
    );
    assert!(
        tracked[2] <= full[2] + 0.03,
        "Lc mean {} vs {}",
        tracked[2],
        full[2]
    );
}

/// A dim tube lit from low down (drawn by `eval --seed 601`, look 15: light 18°
/// above the horizon, contrast 0.58): its middle fades 9–25 mm before the end while
/// one limb stays bright to it. Both views read an end where the middle fades, the
/// two agree, and the fit through them was taken, 9–25 mm short with an SD of
/// 0.2–0.3 mm. The silhouette's limbs run on past those ends in both views, so
/// they are not ends: each shape is measured to within 1° and 1 mm or flagged
/// (frame 96 is measured: 0.02° and 0.17 mm off; 69 and 71 are `inconsistent`).
#[test]
fn ends_that_the_limbs_run_on_past_are_not_taken() {
    use tendonscope::model::{Configuration, Robot};
    use tendonscope::twin::{Appearance, Background, RigSpec};
    let robot = Robot::paper(4);
    let look = Appearance {
        seed: 12300655744480933823,
        light_azimuth_deg: 191.45790456464223,
        light_elevation_deg: 17.70769144326952,
        brightness: 0.7199421542383289,
        contrast: 0.5754873799769685,
        noise_sigma: 2.227249387953097,
        blur_sigma_px: 0.5908410444854113,
        background: Background::Gradient,
        ..Appearance::default()
    };
    let rig = RigSpec {
        focal_px: 734.9042380309152,
        baseline_mm: 74.04419519126915,
        distance_mm: 403.1453423114225,
        view_azimuth_deg: 39.45599075575535,
        dist_left: [-0.21, 0.12, 0.0006, -0.0004, -0.03],
        dist_right: [-0.19, 0.1, -0.0005, 0.0003, -0.02],
        ..RigSpec::default()
    }
    .build();
    // The eval's frames 69, 71 and 96 (each frame's noise follows its index).
    let shapes = [
        (
            69,
            Configuration::from_degrees(38.412238, 17.189738, 156.347743),
        ),
        (
            71,
            Configuration::from_degrees(39.584381, 327.475499, 156.823334),
        ),
        (
            96,
            Configuration::from_degrees(37.481561, 30.574410, 156.724214),
        ),
    ];
    let scratch = crate::scratch();
    let pairs = crate::render_at_frames(scratch.path(), &rig, &robot, &look, &shapes);
    use tendonscope::model::LoadModel;
    use tendonscope::pipeline::{Pipeline, PipelineOptions, Status};
    let pipe = Pipeline::new(rig, LoadModel::new(robot), PipelineOptions::default()).unwrap();
    let mut measured = 0;
    for (i, q) in shapes {
        let f = &pairs[i];
        let e = pipe.process(f.left.view(), f.right.view());
        eprintln!(
            "{q:?}: {:?} θ {:?} Lc {:?}",
            e.status, e.theta_deg, e.length_mm
        );
        if e.status != Status::Ok {
            continue;
        }
        measured += 1;
        let dl = e.length_mm.unwrap() - q.length_mm;
        let dth = e.theta_deg.unwrap() - q.theta_deg();
        assert!(
            dl.abs() < 1.0 && dth.abs() < 1.0,
            "{q:?}: Lc {dl:+.2} mm, θ {dth:+.2}°"
        );
    }
    assert!(measured >= 1, "{measured} of 3 measured");
}

/// Eval seed 601, look 2 (a gradient background, light from 59°/50°): the tube's
/// limb on the brighter side of the background fades 60 px before its end, so
/// neither view's trace reaches the end with both edges; the other limb runs on to
/// an end 3 px from the true one in both views, and frames 5 and 24 were
/// `tip_not_visible` with both tips in plain view. That end is now the start the
/// ends along the model and the image checks judge: both frames are measured to
/// within 1° and 1 mm.
#[test]
fn ends_reached_by_one_limb_in_both_views_are_measured() {
    use tendonscope::model::{Configuration, Robot};
    use tendonscope::twin::{Appearance, Background, RigSpec};
    let robot = Robot::paper(4);
    let look = Appearance {
        seed: 6941487866765796798,
        light_azimuth_deg: 59.383624115031395,
        light_elevation_deg: 50.46476454814326,
        brightness: 0.8502457213105228,
        contrast: 0.6925768268662199,
        noise_sigma: 1.0145354962373705,
        blur_sigma_px: 1.1212497573170843,
        background: Background::Gradient,
        ..Appearance::default()
    };
    let rig = RigSpec {
        focal_px: 748.9523542209738,
        baseline_mm: 50.9048146868828,
        distance_mm: 393.3239668392921,
        view_azimuth_deg: 10.216261324240854,
        dist_left: [-0.21, 0.12, 0.0006, -0.0004, -0.03],
        dist_right: [-0.19, 0.1, -0.0005, 0.0003, -0.02],
        ..RigSpec::default()
    }
    .build();
    let shapes = [
        (
            5,
            Configuration::from_degrees(33.433493, 27.975660, 156.946847),
        ),
        (
            24,
            Configuration::from_degrees(20.282498, 37.938033, 158.443438),
        ),
    ];
    assert_rendered_within_gross(rig, robot, &look, &shapes);
}

/// A tube whose far limb is as dim as its background at the mount (drawn by `eval
/// --seed 601`, look 5: light from behind at 171°/46°, contrast 0.56, clutter): at
/// the fixed threshold no pair of edges starts at the base in the left view, and the
/// search near it reached a blob of clutter 103 px away; 28 of the look's 100 frames
/// were `fit_failed`. At the threshold the image's noise allows the tube is traced
/// from the base, and frames 10 and 11 are measured to within 1° and 1 mm.
#[test]
fn a_tube_dim_on_one_limb_at_the_base_is_traced_from_the_base() {
    use tendonscope::model::{Configuration, Robot};
    use tendonscope::twin::{Appearance, Background, RigSpec};
    let robot = Robot::paper(4);
    let look = Appearance {
        seed: 3920373452031421759,
        light_azimuth_deg: 170.58781605063976,
        light_elevation_deg: 46.093376756918495,
        brightness: 0.8644753800001436,
        contrast: 0.5574949001984142,
        noise_sigma: 2.3778170134706267,
        blur_sigma_px: 1.1554285216832394,
        background: Background::Cluttered,
        ..Appearance::default()
    };
    let rig = RigSpec {
        focal_px: 741.7180987003937,
        baseline_mm: 76.0846432670669,
        distance_mm: 428.9304482435833,
        view_azimuth_deg: -19.605676971530404,
        dist_left: [-0.21, 0.12, 0.0006, -0.0004, -0.03],
        dist_right: [-0.19, 0.1, -0.0005, 0.0003, -0.02],
        ..RigSpec::default()
    }
    .build();
    // The eval's frames 10 and 11 (each frame's noise follows its index).
    let shapes = [
        (
            10,
            Configuration::from_degrees(26.962561, 61.137859, 158.055160),
        ),
        (
            11,
            Configuration::from_degrees(10.245007, 326.437615, 158.586997),
        ),
    ];
    assert_rendered_within_gross(rig, robot, &look, &shapes);
}

/// Eval seed 601, look 4 (cluttered, contrast 0.50, light from 320°/16°): in the
/// left view a bright bar as bright as the tube crosses it, and the left trace
/// ends there, 100–150 px short; with the right view's end the fit went to a curl
/// the body cannot take (Lc 195–315 mm) and 7 of 100 frames were `fit_failed`.
/// Each view's end is now left out in turn when that happens: these three are
/// measured to within 1° and 1 mm.
#[test]
fn an_end_cut_short_by_clutter_in_one_view_leaves_the_other_to_decide() {
    use tendonscope::model::{Configuration, Robot};
    use tendonscope::twin::{Appearance, Background, RigSpec};
    let robot = Robot::paper(4);
    let look = Appearance {
        seed: 12494912489134139871,
        light_azimuth_deg: 320.1360818264897,
        light_elevation_deg: 16.170420793994786,
        brightness: 1.180710680673934,
        contrast: 0.5018564794235812,
        noise_sigma: 2.079296221822017,
        blur_sigma_px: 0.6481725091770695,
        background: Background::Cluttered,
        ..Appearance::default()
    };
    let rig = RigSpec {
        focal_px: 823.2477936147526,
        baseline_mm: 75.27869758845286,
        distance_mm: 442.29095369110127,
        view_azimuth_deg: 3.4448673779420957,
        dist_left: [-0.21, 0.12, 0.0006, -0.0004, -0.03],
        dist_right: [-0.19, 0.1, -0.0005, 0.0003, -0.02],
        ..RigSpec::default()
    }
    .build();
    let shapes = [
        (
            11,
            Configuration::from_degrees(75.783689, 62.773969, 153.100205),
        ),
        (
            26,
            Configuration::from_degrees(49.792251, 52.713834, 155.577838),
        ),
        (
            47,
            Configuration::from_degrees(61.658936, 125.413668, 154.263510),
        ),
    ];
    assert_rendered_within_gross(rig, robot, &look, &shapes);
}

/// The issue's light sweep 13 (seed 13, light from 329° at 41°), frames 66–67: in
/// the left view a bright bar of clutter continues the tube past its end, and the
/// left end, read on the bar, was the longer of the two views' ends, which stood:
/// 8–10 mm too long (SD ≈ 4.5 mm). Each end is now fitted in turn and the shorter
/// taken where both images show it clean and not the longer. Sweep 14 (light from
/// 22° at 58°), frame 83, is the other way round: a bar continues the tube in the
/// right view, whose end is read short of the tube's; the longer end stands there.
/// Each within 1° and 1 mm (PNG here, JPEG in the sweeps).
#[test]
fn clutter_continuing_the_tube_in_one_view_does_not_carry_the_end_on() {
    use tendonscope::model::{Configuration, Robot};
    use tendonscope::twin::{Appearance, RigSpec};
    let robot = Robot::paper(4);
    let cases = [
        (
            13,
            329.0,
            41.0,
            vec![
                (
                    66,
                    Configuration::from_degrees(66.678915, 133.8, 154.014915),
                ),
                (
                    67,
                    Configuration::from_degrees(67.906864, 135.6, 153.904694),
                ),
            ],
        ),
        (
            14,
            22.0,
            58.0,
            vec![(
                83,
                Configuration::from_degrees(83.733391, 164.4, 152.484108),
            )],
        ),
    ];
    for (seed, azimuth, elevation, shapes) in cases {
        let look = Appearance {
            seed,
            light_azimuth_deg: azimuth,
            light_elevation_deg: elevation,
            ..Appearance::default()
        };
        let rig = RigSpec::default().build();
        assert_rendered_within_gross(rig, robot.clone(), &look, &shapes);
    }
}

/// A bright bar of clutter across the end in one view (fresh eval seed 10082, now
/// tuning data: look 5's rest recording, cluttered, light from 59° at 64°): the
/// right view's trace runs on into the bar and reads its end at the bar's far
/// edge, 3.2–3.4 mm past the tube's, and that longer end stood while the left
/// view's own, clean end was overruled (SD ≈ 1.6 mm); the registration then
/// refused the look (its ends missed by 6.7 px). The stretch the longer end
/// overshoots has no limbs in the left view, nor in the right (inside the bar the
/// tube's edges are reversed and stop with it): the shorter end is taken. Each of
/// the three frames within 1° and 1 mm.
#[test]
fn a_bar_across_one_views_end_does_not_carry_the_length_past_the_other_views() {
    use tendonscope::model::{Configuration, Robot};
    let look = r#"{"seed": 17320418196757934127, "light_azimuth_deg": 58.986575180164955, "light_elevation_deg": 64.01089412184791, "brightness": 0.7506279581900044, "contrast": 0.7168044432051955, "noise_sigma": 1.7909436885173806, "blur_sigma_px": 1.0098300585402311, "background": "cluttered", "background_level": 70.0, "catheter_level": 215.0, "flat_shading": false, "catheter": true, "cap_length_mm": 0.0, "cap_level": null, "mount_level": null}"#;
    let rig = r#"{"image_width": 640, "image_height": 480, "focal_px": 897.598611096028, "baseline_mm": 67.23476495642802, "distance_mm": 386.0842519674672, "aim_z_mm": 85.0, "view_azimuth_deg": 20.010511495136726, "dist_left": [-0.21, 0.12, 0.0006, -0.0004, -0.03], "dist_right": [-0.19, 0.1, -0.0005, 0.0003, -0.02], "separation_deg": null, "distance_right_mm": null}"#;
    let robot = Robot::paper(4);
    let look: tendonscope::twin::Appearance = serde_json::from_str(look).unwrap();
    let rig = serde_json::from_str::<tendonscope::twin::RigSpec>(rig)
        .unwrap()
        .build();
    let rest = Configuration {
        theta_rad: 0.0,
        phi_rad: 0.0,
        length_mm: robot.length_mm,
    };
    let shapes = [(0, rest), (1, rest), (2, rest)];
    assert_rendered_within_gross(rig, robot, &look, &shapes);
}

/// A face seen from its front at a slant, under light grazing from 156° at 15°
/// (drawn by `eval --seed 10089`, look 13, now tuning data: plain ground, contrast
/// 0.52, noise 3.5): each view reads the end both as a far rim and as a near rim,
/// 2.3 mm apart, and the looks at the ends alternated between the two. The look
/// kept read the near rims, 3.0 mm long at an Lc SD of 0.71 mm (frame 35) and 5.2
/// mm at 4.0 (frame 67), though both views' limbs stop a fifth of a width short of
/// its end. A look whose end overshoots the limbs in both views now ranks after one
/// that does not. Each frame within 1° and 1 mm.
#[test]
fn looks_alternating_between_an_end_faces_rims_keep_the_one_the_limbs_reach() {
    use tendonscope::model::{Configuration, Robot};
    use tendonscope::twin::{Appearance, Background, RigSpec};
    let robot = Robot::paper(4);
    let look = Appearance {
        seed: 15152481628770003374,
        light_azimuth_deg: 156.089846189069,
        light_elevation_deg: 15.173879341324742,
        brightness: 0.9199846757608178,
        contrast: 0.5182118796270493,
        noise_sigma: 3.5090191553396455,
        blur_sigma_px: 0.9309440670172464,
        background: Background::Plain,
        ..Appearance::default()
    };
    let rig = RigSpec {
        focal_px: 734.0848362558137,
        baseline_mm: 64.8191605343047,
        distance_mm: 459.2355332173914,
        view_azimuth_deg: 19.09054412353923,
        ..RigSpec::default()
    }
    .build();
    let shapes = [
        (
            35,
            Configuration::from_degrees(20.760934, 309.532747, 157.715402),
        ),
        (
            67,
            Configuration::from_degrees(57.521764, 243.287442, 154.533947),
        ),
    ];
    assert_rendered_within_gross(rig, robot, &look, &shapes);
}

/// The issue's sweep 16: light from 128° at 42°, whose specular rim hugs one limb
/// and pulls that side of the outline ≈ 0.3 px out in one view and 0.17 px in the
/// other (the edges' misfit at the true shape); 40 frames of it, JPEG 90 as in the
/// issue.
const RIM_LIT_LOOK: [&str; 10] = [
    "--format",
    "jpg",
    "--jpeg-quality",
    "90",
    "--seed",
    "16",
    "--light-azimuth-deg",
    "128",
    "--light-elevation-deg",
    "42",
];

/// The rim-lit sweep measured by default and with `flag`: (default, flagged) errors.
fn rim_lit_sweep_with(flag: &str) -> (Errors, Errors) {
    let (_tmp, dir) = render_look(&RIM_LIT_LOOK);
    let rec = dir.to_str().unwrap();
    let (plain_csv, _) = run_process(rec, &[]);
    let (csv, summary) = run_process(rec, &[flag]);
    eprintln!("{summary}");
    (errors(&plain_csv, &dir), errors(&csv, &dir))
}

/// With `--side-shifts` each side's common shift is fitted instead of read as a
/// bend: the rim-lit sweep meets the issue's mean bars and its θ error is less than
/// 0.6 of the default fit's (measured: 0.24° against 0.52°, Lc 0.19 against 0.37
/// mm, 1 gross error against 7; as PNG the same look reads 0.29° and 0.39 mm).
#[test]
fn a_rim_lit_sweep_is_measured_within_the_bars_when_each_sides_shift_is_fitted() {
    let (plain, e) = rim_lit_sweep_with("--side-shifts");
    eprintln!(
        "rim-lit sweep: default θ {:.3}°, Lc {:.3} mm, gross {}; side shifts θ {:.3}°, ϕ {:.3}°, Lc {:.3} mm, gross {} ({} within 3 SD)",
        plain.theta_mean, plain.length_mean, plain.gross, e.theta_mean, e.phi_mean, e.length_mean, e.gross, e.gross_covered
    );
    assert_eq!(e.ok, 40);
    assert!(e.theta_mean <= 0.3, "mean θ error {}", e.theta_mean);
    assert!(e.phi_mean <= 0.5, "mean ϕ error {}", e.phi_mean);
    assert!(e.length_mean <= 0.3, "mean Lc error {}", e.length_mean);
    assert!(
        e.theta_mean < 0.6 * plain.theta_mean,
        "θ {} against the default fit's {}",
        e.theta_mean,
        plain.theta_mean
    );
    assert_eq!(e.gross, e.gross_covered, "a gross error outside 3 SD");
}

/// With `--free-width` the last fit takes the edges' common outward offset out
/// instead of reading it as depth: the rim-lit sweep, whose highlight widens the
/// outline by different amounts in the two views, reads θ closer than with the width
/// held, and no gross error is confident. Measured (session 32): θ mean 0.31°
/// against 0.48°, gross errors 1 against 6 of 40, each within 3 SD.
#[test]
fn a_rim_lit_sweep_reads_closer_with_the_width_free() {
    let (plain, e) = rim_lit_sweep_with("--free-width");
    eprintln!(
        "rim-lit sweep: width held θ {:.3}°, gross {}; free θ {:.3}°, ϕ {:.3}°, Lc {:.3} mm, gross {} ({} within 3 SD)",
        plain.theta_mean, plain.gross, e.theta_mean, e.phi_mean, e.length_mean, e.gross, e.gross_covered
    );
    assert_eq!(e.ok, 40);
    assert!(
        e.theta_mean < 0.8 * plain.theta_mean,
        "θ {} against the held width's {}",
        e.theta_mean,
        plain.theta_mean
    );
    assert!(
        e.gross <= plain.gross,
        "gross {} against {}",
        e.gross,
        plain.gross
    );
    assert_eq!(e.gross, e.gross_covered, "a gross error outside 3 SD");
}

/// Bends of 78–86° turned towards the cameras (ϕ 45–135°): the end is foreshortened
/// and sliding it along the fitted circle moves it mostly along the line of sight,
/// so the length rests on where each view sees the end face — across the axis as
/// well as along it, from the rim's outline. Measured: Lc mean 0.18 mm, max 0.68 mm,
/// θ mean 0.11°, no gross error, rims in both views of every frame; the tip alone
/// (before the rims) gave 0.30 / 1.39 mm, 0.20° and 2 gross errors.
#[test]
fn bends_towards_the_cameras_are_measured_through_their_end_faces_rims() {
    let tmp = crate::scratch();
    let csv = tmp.path().join("towards.csv");
    let mut shapes = String::from("theta_deg,phi_deg\n");
    for theta in [78, 82, 86] {
        for phi in [45, 60, 75, 105, 120, 135] {
            shapes += &format!("{theta},{phi}\n");
        }
    }
    std::fs::write(&csv, shapes).unwrap();
    let dir = tmp.path().join("towards");
    let o = bin()
        .args(["render", "--out"])
        .arg(&dir)
        .arg("--configs")
        .arg(&csv)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rec = dir.to_str().unwrap();
    let e = measure_rendered(&dir, 18);
    eprintln!(
        "towards the cameras: θ {:.3}°, Lc {:.3}/{:.3} mm, gross {}",
        e.theta_mean, e.length_mean, e.length_max, e.gross
    );
    assert_eq!(e.ok, 18);
    assert!(e.length_mean <= 0.25, "mean Lc error {} mm", e.length_mean);
    assert!(e.length_max <= 1.0, "max Lc error {} mm", e.length_max);
    assert!(e.theta_mean <= 0.16, "mean θ error {}°", e.theta_mean);
    assert_eq!(e.gross, 0);
    let (jl, _) = run_process(rec, &["--jsonl"]);
    let with_rims = jl
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| {
            v["rim_edges"]
                .as_array()
                .is_some_and(|r| r.iter().all(|n| n.as_u64().unwrap_or(0) >= 4))
        })
        .count();
    assert!(
        with_rims >= 15,
        "{with_rims} of 18 frames fitted both views' rims"
    );
}

/// One frame of an eval look (its appearance and rig as `eval --json` prints them),
/// rendered with that frame's own noise (the frames before it are rendered empty).
fn render_eval_frame(
    look: &str,
    rig: &str,
    robot: &tendonscope::model::Robot,
    frame: usize,
    q: tendonscope::model::Configuration,
) -> (tendonscope::vision::Rig, tendonscope::vision::StereoFrame) {
    let look: tendonscope::twin::Appearance = serde_json::from_str(look).unwrap();
    let rig = serde_json::from_str::<tendonscope::twin::RigSpec>(rig)
        .unwrap()
        .build();
    let scratch = crate::scratch();
    let mut pairs = crate::render_at_frames(scratch.path(), &rig, robot, &look, &[(frame, q)]);
    (rig, pairs.swap_remove(frame))
}

/// Ends seen nearly end-on (bends of 84–90° turned along a camera's line of
/// sight; tuning seed 607's looks 16 and 2, frames 4 and 66): the end outline is
/// the rim's far half, a near circle there, and the search along the fitted axis,
/// whose projection is ill-defined end-on, meets it off the vertex. Read as a point
/// of that curved end (not an end short of the vertex) the length comes out within
/// 1° and 1 mm; read along the axis alone, 6.4 and 15.4 mm short.
#[test]
fn an_end_seen_end_on_is_a_point_of_its_curved_outline() {
    use tendonscope::model::{Configuration, Robot};
    let robot = Robot::paper(4);
    let cases = [
        (
            r#"{"seed": 14635198750675531193, "light_azimuth_deg": 182.54349672508053, "light_elevation_deg": 28.597595991382473, "brightness": 0.7805624948313924, "contrast": 0.5827419918956084, "noise_sigma": 1.6877225964380975, "blur_sigma_px": 0.8317763604977515, "background": "gradient", "background_level": 70.0, "catheter_level": 215.0, "flat_shading": false, "catheter": true, "cap_length_mm": 0.0, "cap_level": null, "mount_level": null}"#,
            r#"{"image_width": 640, "image_height": 480, "focal_px": 953.0814342785854, "baseline_mm": 60.698752447680675, "distance_mm": 464.5681034039477, "aim_z_mm": 85.0, "view_azimuth_deg": -37.44894022834469, "dist_left": [-0.21, 0.12, 0.0006, -0.0004, -0.03], "dist_right": [-0.19, 0.1, -0.0005, 0.0003, -0.02], "separation_deg": null, "distance_right_mm": null}"#,
            (
                4,
                Configuration::from_degrees(84.261411, 25.505894, 152.182219),
            ),
        ),
        (
            r#"{"seed": 7213103258398887345, "light_azimuth_deg": 357.4536794006738, "light_elevation_deg": 55.0676119305885, "brightness": 1.1862262280562854, "contrast": 0.933472963945473, "noise_sigma": 1.0228867128676904, "blur_sigma_px": 0.8204151497057435, "background": "gradient", "background_level": 70.0, "catheter_level": 215.0, "flat_shading": false, "catheter": true, "cap_length_mm": 0.0, "cap_level": null, "mount_level": null}"#,
            r#"{"image_width": 640, "image_height": 480, "focal_px": 849.5184185287989, "baseline_mm": 56.324640485675545, "distance_mm": 460.7337103521348, "aim_z_mm": 85.0, "view_azimuth_deg": 2.0272576199913317, "dist_left": [-0.21, 0.12, 0.0006, -0.0004, -0.03], "dist_right": [-0.19, 0.1, -0.0005, 0.0003, -0.02], "separation_deg": null, "distance_right_mm": null}"#,
            (
                66,
                Configuration::from_degrees(89.741166, 261.591846, 152.187367),
            ),
        ),
    ];
    for (look, rig, (frame, q)) in cases {
        let (rig, pair) = render_eval_frame(look, rig, &robot, frame, q);
        assert_measured_within_gross(rig, robot.clone(), &[(&pair, q)]);
    }
}

/// A tube crossing a bright ring of clutter of its own grey in one view (eval seed
/// 10086, looked at and now tuning data: look 7 frame 78, θ 31°, cluttered, noise
/// σ 3.3): that view's trace stops where the ring begins, 45 px short of the end,
/// and with no edges over that stretch a bend turned in depth fits the rest: θ
/// 40.9° (SD 1.2°) through the renderer's rig. Measured again from its own shape,
/// as a tracked frame is, the trace crosses the ring and the fit misses its edges
/// less (0.21 px against 0.60): within 1° and 1 mm.
#[test]
fn a_trace_stopped_short_of_the_fitted_end_is_measured_again_from_the_fit() {
    use tendonscope::model::{Configuration, Robot};
    let look = r#"{"seed": 11325807566229576567, "light_azimuth_deg": 291.62035562142177, "light_elevation_deg": 56.284978642313824, "brightness": 0.9860236035719424, "contrast": 0.5578160753875233, "noise_sigma": 3.30284369369069, "blur_sigma_px": 0.5612903293291941, "background": "cluttered", "background_level": 70.0, "catheter_level": 215.0, "flat_shading": false, "catheter": true, "cap_length_mm": 0.0, "cap_level": null, "mount_level": null}"#;
    let rig = r#"{"image_width": 640, "image_height": 480, "focal_px": 859.8432231819811, "baseline_mm": 69.331996345655, "distance_mm": 394.9799159451204, "aim_z_mm": 85.0, "view_azimuth_deg": 27.937813655211684, "dist_left": [-0.21, 0.12, 0.0006, -0.0004, -0.03], "dist_right": [-0.19, 0.1, -0.0005, 0.0003, -0.02], "separation_deg": null, "distance_right_mm": null}"#;
    let robot = Robot::paper(4);
    let q = Configuration::from_degrees(30.995471, 237.325754, 157.538701);
    let (rig, pair) = render_eval_frame(look, rig, &robot, 78, q);
    assert_measured_within_gross(rig, robot, &[(&pair, q)]);
}

/// Ends seen end-on whose length slides along the cameras' line of sight (eval seed
/// 10051, looked at and now tuning data: look 0 frame 69, θ 83.7°, and look 15 frame
/// 56, θ 82.2°): a shorter, less bent arc whose end lies nearer the cameras fits
/// both images about as well as the true one. The fit found it (17.4 and 10.6 mm
/// short) and reported Lc SDs of 2.5 and 1.4 mm, 6.9 and 7.5 SD off. Started again
/// along the length's direction of uncertainty, the other answer is found and the
/// SD allows for the choice: each frame within 3 reported SDs in θ and Lc.
#[test]
fn a_length_that_slides_along_the_line_of_sight_is_reported_as_uncertain_as_that() {
    use tendonscope::model::{Configuration, LoadModel, Robot};
    use tendonscope::pipeline::{Pipeline, PipelineOptions, Status};
    let robot = Robot::paper(4);
    let cases = [
        (
            r#"{"seed": 5638273531352688358, "light_azimuth_deg": 217.38784332145565, "light_elevation_deg": 55.034487509436126, "brightness": 0.7641958715676926, "contrast": 0.6553209916218818, "noise_sigma": 2.682504322021685, "blur_sigma_px": 1.0790817555668228, "background": "plain", "background_level": 70.0, "catheter_level": 215.0, "flat_shading": false, "catheter": true, "cap_length_mm": 0.0, "cap_level": null, "mount_level": null}"#,
            r#"{"image_width": 640, "image_height": 480, "focal_px": 798.5803350469042, "baseline_mm": 80.11957737722902, "distance_mm": 474.2569623231488, "aim_z_mm": 85.0, "view_azimuth_deg": -34.89076435452921, "dist_left": [-0.21, 0.12, 0.0006, -0.0004, -0.03], "dist_right": [-0.19, 0.1, -0.0005, 0.0003, -0.02], "separation_deg": null, "distance_right_mm": null}"#,
            (
                69,
                Configuration::from_degrees(83.666204, 229.752365, 152.946573),
            ),
        ),
        (
            r#"{"seed": 9094965207976438750, "light_azimuth_deg": 212.7032433025988, "light_elevation_deg": 70.83682361066721, "brightness": 0.7951540924837114, "contrast": 0.549230798221973, "noise_sigma": 2.113059716070462, "blur_sigma_px": 1.176221632969499, "background": "plain", "background_level": 70.0, "catheter_level": 215.0, "flat_shading": false, "catheter": true, "cap_length_mm": 0.0, "cap_level": null, "mount_level": null}"#,
            r#"{"image_width": 640, "image_height": 480, "focal_px": 861.2276646593059, "baseline_mm": 61.80807450399527, "distance_mm": 359.1416001905573, "aim_z_mm": 85.0, "view_azimuth_deg": 36.868525761755734, "dist_left": [-0.21, 0.12, 0.0006, -0.0004, -0.03], "dist_right": [-0.19, 0.1, -0.0005, 0.0003, -0.02], "separation_deg": null, "distance_right_mm": null}"#,
            (
                56,
                Configuration::from_degrees(82.168521, 124.106688, 152.651657),
            ),
        ),
    ];
    for (look, rig, (frame, q)) in cases {
        let (rig, f) = render_eval_frame(look, rig, &robot, frame, q);
        let pipe = Pipeline::new(
            rig,
            LoadModel::new(robot.clone()),
            PipelineOptions::default(),
        )
        .unwrap();
        let e = pipe.process(f.left.view(), f.right.view());
        assert_eq!(e.status, Status::Ok, "frame {frame}");
        let dl = e.length_mm.unwrap() - q.length_mm;
        let dth = e.theta_deg.unwrap() - q.theta_deg();
        let (sl, sth) = (e.length_sd_mm.unwrap(), e.theta_sd_deg.unwrap());
        eprintln!("frame {frame}: Lc {dl:+.2} mm (SD {sl:.2}), θ {dth:+.2}° (SD {sth:.2})");
        assert!(
            dl.abs() <= 3.0 * sl && dth.abs() <= 3.0 * sth,
            "frame {frame}: Lc {dl:+.2} mm at SD {sl:.2}, θ {dth:+.2}° at SD {sth:.2}"
        );
    }
}

/// A base frame that is uncertain makes every frame's SDs wider by what a base off
/// by that much does to the fit. The independent expectation: fit each frame again
/// through a base actually moved by a small step of one kind (a shift along its
/// axis, one across it, a tilt) and take the change in (θ, ϕ, Lc) per unit step; a
/// variance σ² of that kind alone must widen each SD² by (change × σ)², to 15 % of
/// it and a fifth of the SD (the fits stop within a few hundredths of their SDs,
/// and the expectation is a finite step, the SD a linearisation); near straight
/// (θ < 5°), where the bend's direction turns freely, the two are not compared. A
/// shift along the axis moves the base towards the tip seen where it is: the
/// length shortens by about as much.
#[test]
fn a_base_covariance_widens_each_frame_by_what_moving_the_base_does() {
    use tendonscope::model::{LoadModel, Robot};
    use tendonscope::pipeline::{Estimate, Pipeline, PipelineOptions, Status};
    use tendonscope::source::recording::{read_pairs, Recording};
    use tendonscope::vision::rig::{BaseCovariance, Rig};
    let dir = crate::crate_path("fixtures/paper-grid");
    let rec = Recording::open(&dir).unwrap();
    let frames = read_pairs(&rec, 6);
    let robot = Robot::from_file(dir.join("robot.yaml")).unwrap();
    let rig = Rig::load(dir.join("rig.yaml")).unwrap();
    assert!(rig.base_covariance.is_none());
    let base = rig.left_from_base.unwrap();
    let pipe_for = |rig: Rig| {
        Pipeline::new(
            rig,
            LoadModel::new(robot.clone()),
            PipelineOptions::default(),
        )
        .unwrap()
    };
    let run = |pipe: &Pipeline| -> Vec<Estimate> {
        frames
            .iter()
            .map(|f| pipe.process(f.left.view(), f.right.view()))
            .collect()
    };
    let plain = run(&pipe_for(rig.clone()));
    let values = |e: &Estimate| {
        [
            e.theta_deg.unwrap(),
            e.phi_deg.unwrap_or(0.0),
            e.length_mm.unwrap(),
        ]
    };
    let sds = |e: &Estimate| {
        [
            e.theta_sd_deg.unwrap(),
            e.phi_sd_deg.unwrap_or(0.0),
            e.length_sd_mm.unwrap(),
        ]
    };
    // (which motion, its step, its SD): rad for a turn, mm for a shift.
    let mut checked = 0;
    for (k, step, sd) in [(5usize, 0.2, 0.3), (3, 0.2, 0.3), (0, 2e-3, 2e-3)] {
        let mut delta = [0.0; 6];
        delta[k] = step;
        let mut moved = rig.clone();
        moved.left_from_base = Some(BaseCovariance::moved(&base, &delta));
        let through_moved = run(&pipe_for(moved));
        let mut cov = nalgebra::Matrix6::zeros();
        cov[(k, k)] = sd * sd;
        let mut uncertain = rig.clone();
        uncertain.base_covariance = Some(BaseCovariance(cov));
        let widened = run(&pipe_for(uncertain));
        for f in 0..frames.len() {
            let (p, m, w) = (&plain[f], &through_moved[f], &widened[f]);
            assert_eq!(p.status, Status::Ok, "frame {f}");
            if m.status != Status::Ok {
                continue;
            }
            // The base's uncertainty changes the SDs, never the shape.
            assert_eq!(values(w), values(p), "frame {f}");
            let (vp, vm, sp, sw) = (values(p), values(m), sds(p), sds(w));
            for j in 0..3 {
                if j == 1 && p.phi_deg.is_none() {
                    continue;
                }
                let expected = ((vm[j] - vp[j]) / step * sd).abs();
                let added = (sw[j] * sw[j] - sp[j] * sp[j]).max(0.0).sqrt();
                if vp[0] < 5.0 {
                    continue;
                }
                assert!(
                    (added - expected).abs() <= 0.15 * expected + 0.2 * sp[j],
                    "motion {k}, frame {f}, parameter {j}: added {added:.4}, moving the base gives {expected:.4}"
                );
                checked += usize::from(expected > sp[j]);
            }
            if k == 5 {
                // Along the axis by 0.2 mm: the length shortens by about that.
                let dl = vm[2] - vp[2];
                assert!(
                    (dl + step).abs() < 0.3 * step,
                    "frame {f}: length moved {dl:.4} mm"
                );
            }
        }
    }
    assert!(
        checked >= 6,
        "only {checked} widenings large enough to compare"
    );
}
