use anyhow::{Context, Result};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use tendonscope::model::{LoadModel, Robot};
use tendonscope::pipeline::{Pipeline, PipelineOptions};
use tendonscope::source::live::Source;
use tendonscope::source::recording::Recording;
use tendonscope::twin::{trajectory, Appearance};
use tendonscope::vision::Rig;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long)]
    rig: Option<PathBuf>,
    #[arg(long)]
    robot: Option<PathBuf>,
    /// A recording folder (default: the bundled fixtures/sweep), `synthetic` (the twin
    /// rendering a sweep live), or `camera:L,R` / `camera:D` (two devices, or one
    /// side-by-side device; indices or paths/URLs OpenCV can open).
    #[arg(long)]
    source: Option<String>,
    #[arg(long, default_value = "127.0.0.1:8080")]
    bind: SocketAddr,
    /// Play a recording once instead of looping.
    #[arg(long)]
    no_loop: bool,
    #[command(flatten)]
    image: super::image::ImageArgs,
}

pub fn run(a: Args) -> Result<ExitCode> {
    let spec = a
        .source
        .clone()
        .unwrap_or_else(|| super::bundled("fixtures/sweep").display().to_string());
    let how = a.image.grey_from();
    let (source, rig_default, robot_default, name) = if spec == "synthetic" {
        if how.needs_colour() {
            anyhow::bail!("the synthetic twin renders grey images: --channel and --colour need a colour source");
        }
        let rig = a
            .rig
            .clone()
            .unwrap_or_else(|| super::default_calib("rig.yaml"));
        let robot = a
            .robot
            .clone()
            .unwrap_or_else(|| super::default_calib("robot.yaml"));
        let r = Rig::load(&rig)?;
        let rb = Robot::from_file(&robot)?;
        let traj = trajectory::sweep(&LoadModel::new(rb.clone()), 4.0, 200.0, 90.0)?;
        (
            Source::synthetic(&r, &rb, &Appearance::default(), traj, 200.0)?,
            rig,
            robot,
            "the synthetic twin (rendered live)".to_string(),
        )
    } else if let Some(devs) = spec.strip_prefix("camera:") {
        let mut it = devs.splitn(2, ',');
        let l = it.next().unwrap_or("0");
        let r = it.next();
        let src = Source::cameras(l, r, how).context("cannot start the cameras")?;
        (
            src,
            super::default_calib("rig.yaml"),
            super::default_calib("robot.yaml"),
            format!("cameras {devs}"),
        )
    } else {
        let rec = Recording::open(&spec)?;
        let rig = rec
            .rig_path()
            .unwrap_or_else(|| super::default_calib("rig.yaml"));
        let robot = rec
            .robot_path()
            .unwrap_or_else(|| super::default_calib("robot.yaml"));
        eprintln!(
            "decoding {} frames of {spec} into memory…",
            rec.frames.len()
        );
        (
            Source::replay_as(&rec, !a.no_loop, how),
            rig,
            robot,
            format!("recording {spec}"),
        )
    };
    let rig = Rig::load(a.rig.clone().unwrap_or(rig_default))?;
    let robot = Robot::from_file(a.robot.clone().unwrap_or(robot_default))?;
    let options = PipelineOptions {
        polarity: a.image.polarity(),
    };
    let pipeline =
        Pipeline::new(rig, LoadModel::new(robot), options).map_err(|e| anyhow::anyhow!("{e}"))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    rt.block_on(tendonscope::server::serve(pipeline, source, name, a.bind))?;
    Ok(ExitCode::SUCCESS)
}
