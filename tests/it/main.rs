//! One integration-test binary (STYLE.md): modules per concern.

mod bag;
mod calibrate;
mod cli;
mod edges;
mod fuzz;
mod model;
mod monitor;
mod pipeline;
mod register;
mod robot_file;
mod ros_calib;
mod server;
mod twin;

/// Path of a file in the crate (tests run with the crate root as working directory).
pub fn crate_path(rel: &str) -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// A fresh directory unique to the calling test (tests run in parallel), removed when
/// the guard drops.
pub fn scratch() -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix("tendonscope-test-")
        .tempdir()
        .unwrap()
}

/// Renders `shapes` (one frame every 5 ms, PNG) into `dir` with the renderer's
/// noise of those frame numbers, and reads them back: a look `tendonscope eval` drew
/// is rebuilt from the appearance and rig it printed.
pub fn render_frames(
    dir: &std::path::Path,
    rig: &tendonscope::vision::Rig,
    robot: &tendonscope::model::Robot,
    look: &tendonscope::twin::Appearance,
    shapes: &[tendonscope::model::Configuration],
) -> Vec<tendonscope::vision::StereoFrame> {
    use tendonscope::source::recording::{read_pairs, Recording};
    use tendonscope::twin::recording::{write_recording, ImageFormat};
    let renderer = tendonscope::twin::StereoRenderer::new(rig, robot, look).unwrap();
    let frames: Vec<_> = shapes
        .iter()
        .enumerate()
        .map(|(i, q)| (i as f64 / 200.0, Some(*q)))
        .collect();
    write_recording(dir, &renderer, robot, &frames, ImageFormat::Png, &|| {}).unwrap();
    read_pairs(&Recording::open(dir).unwrap(), usize::MAX)
}

/// Renders `shapes` at their frame indices (each frame's noise follows its index:
/// an eval's frame is drawn again as it was) into `dir`, no catheter in the frames
/// between, and reads the pairs back, indexed by frame.
pub fn render_at_frames(
    dir: &std::path::Path,
    rig: &tendonscope::vision::Rig,
    robot: &tendonscope::model::Robot,
    look: &tendonscope::twin::Appearance,
    shapes: &[(usize, tendonscope::model::Configuration)],
) -> Vec<tendonscope::vision::StereoFrame> {
    use tendonscope::source::recording::{read_pairs, Recording};
    use tendonscope::twin::recording::{write_recording, ImageFormat};
    let renderer = tendonscope::twin::StereoRenderer::new(rig, robot, look).unwrap();
    let last = shapes.iter().map(|(i, _)| *i).max().unwrap_or(0);
    let frames: Vec<_> = (0..=last)
        .map(|i| {
            let q = shapes.iter().find(|(k, _)| *k == i).map(|(_, q)| *q);
            (i as f64 / 200.0, q)
        })
        .collect();
    write_recording(dir, &renderer, robot, &frames, ImageFormat::Png, &|| {}).unwrap();
    read_pairs(&Recording::open(dir).unwrap(), usize::MAX)
}

/// A fixture recording replayed (looping) with the default robot by a service on an
/// ephemeral loopback port.
pub async fn replay_service(
    fixture: &str,
    options: tendonscope::server::ServiceOptions,
) -> tendonscope::server::Running {
    use tendonscope::model::{LoadModel, Robot};
    use tendonscope::pipeline::{Pipeline, PipelineOptions};
    let rec = tendonscope::source::recording::Recording::open(crate_path(fixture)).unwrap();
    let rig = tendonscope::vision::Rig::load(crate_path(&format!("{fixture}/rig.yaml"))).unwrap();
    let robot = Robot::from_file(crate_path("calib/robot.yaml")).unwrap();
    let pipe = Pipeline::new(rig, LoadModel::new(robot), PipelineOptions::default()).unwrap();
    tendonscope::server::start_with(
        pipe,
        tendonscope::source::live::Source::replay(&rec, true),
        fixture.into(),
        "127.0.0.1:0".parse().unwrap(),
        options,
    )
    .await
    .unwrap()
}

/// A CSV of numbers in the crate, header skipped (a cell that is not a number: NaN).
pub fn numbers_csv(rel: &str) -> Vec<Vec<f64>> {
    std::fs::read_to_string(crate_path(rel))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect()
}

/// A JSON array of numbers as a vector (panics, as a test should, on anything else).
pub fn f64s(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// The paper-grid recording re-coloured, once per test run: blue carries the grey
/// level, green its inverse, red a constant 128 — in luminance the catheter is now
/// darker than its background; by colour it is (128, 40, 215) against (128, 185, 70).
pub fn recoloured_grid() -> std::path::PathBuf {
    use opencv::core::{Mat, Vector};
    use opencv::prelude::*;
    use opencv::{core, imgcodecs};
    static DIR: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let src = crate_path("fixtures/paper-grid");
        // Kept for the whole run (a static is never dropped); unique to this run.
        let dir = scratch().keep();
        for sub in ["left", "right"] {
            std::fs::create_dir_all(dir.join(sub)).unwrap();
            for e in std::fs::read_dir(src.join(sub)).unwrap() {
                let p = e.unwrap().path();
                let g =
                    imgcodecs::imread(p.to_str().unwrap(), imgcodecs::IMREAD_GRAYSCALE).unwrap();
                let mut inv = Mat::default();
                core::bitwise_not_def(&g, &mut inv).unwrap();
                let half =
                    Mat::new_rows_cols_with_default(g.rows(), g.cols(), core::CV_8U, 128.into())
                        .unwrap();
                let planes: Vector<Mat> = vec![g, inv, half].into_iter().collect();
                let mut bgr = Mat::default();
                core::merge(&planes, &mut bgr).unwrap();
                let out = dir.join(sub).join(p.file_name().unwrap());
                imgcodecs::imwrite_def(out.to_str().unwrap(), &bgr).unwrap();
            }
        }
        for f in ["truth.csv", "timestamps.csv", "rig.yaml", "robot.yaml"] {
            if src.join(f).exists() {
                std::fs::copy(src.join(f), dir.join(f)).unwrap();
            }
        }
        dir
    })
    .clone()
}

/// The other lab's kind of rig rendered by the twin, once per test run (issue 13's
/// spec): a white 2.5 mm, 23 mm bending section with a 2 mm red cap (declared in
/// its robot file) leaving a green sheath in front of green cloth, in colour,
/// f 630 px, cameras 90° apart at 190 and 230 mm, seed 21. `sweep`: 40 frames
/// (0.2 s at 200 Hz, θ up to 90°); `rest`: three straight frames.
pub struct GreenLab {
    pub sweep: std::path::PathBuf,
    pub rest: std::path::PathBuf,
}

/// The robot file of the green-lab twin's catheter (`tip_cap_mm: 2`).
pub fn capped_robot() -> std::path::PathBuf {
    crate_path("calib/robots/small-2.5mm-red-cap.yaml")
}

pub fn green_lab() -> &'static GreenLab {
    static LAB: std::sync::OnceLock<GreenLab> = std::sync::OnceLock::new();
    LAB.get_or_init(|| {
        // Kept for the whole run (a static is never dropped); unique to this run.
        let dir = scratch().keep();
        let render = |out: &std::path::Path, extra: &[&str]| {
            let o = std::process::Command::new(env!("CARGO_BIN_EXE_tendonscope"))
                .args(["render", "--out"])
                .arg(out)
                .arg("--robot")
                .arg(capped_robot())
                .args(["--focal-px", "630", "--distance-mm", "190"])
                .args(["--distance-right-mm", "230", "--separation-deg", "90"])
                .args(["--aim-z-mm", "12", "--seed", "21", "--scene", "green-lab"])
                .args(extra)
                .output()
                .unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        };
        let sweep = dir.join("sweep");
        render(&sweep, &["--trajectory", "sweep", "--duration-s", "0.2"]);
        let configs = dir.join("rest.csv");
        std::fs::write(
            &configs,
            "theta_deg,phi_deg,length_mm\n0,0,23\n0,0,23\n0,0,23\n",
        )
        .unwrap();
        let rest = dir.join("rest");
        render(&rest, &["--configs", configs.to_str().unwrap()]);
        GreenLab { sweep, rest }
    })
}
