use anyhow::{Context, Result};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use tendonscope::model::{LoadModel, Robot};
use tendonscope::pipeline::Pipeline;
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
    /// Every route but /health then needs it: `Authorization: Bearer TOKEN`, or
    /// `?token=TOKEN` (WebSockets, the dashboard page).
    #[arg(long, env = "TENDONSCOPE_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Bind to a non-loopback address without a token (anyone who can reach the port
    /// reads the stream and posts frames).
    #[arg(long)]
    insecure_no_token: bool,
    /// Origins allowed to open the WebSocket besides the server's own
    /// (e.g. http://lab-dashboard:3000); repeatable.
    #[arg(long)]
    allow_origin: Vec<String>,
    #[command(flatten)]
    monitor: super::monitor::MonitorArgs,
    #[command(flatten)]
    time: super::track::TrackArgs,
    /// Start each frame's fit from the previous frame's shape (skips the
    /// triangulation and the grid of starting bends; the full search where it fails).
    #[arg(long)]
    track: bool,
    /// Also speak the Foxglove WebSocket protocol here (e.g. 127.0.0.1:8765): the
    /// estimate, transforms, tube and overlay, at the stream's rate.
    #[arg(long)]
    foxglove: Option<SocketAddr>,
    /// For a bag source: its image topics and the pairing (as for process).
    #[command(flatten)]
    bag: super::bag::BagArgs,
}

/// OpenCV's own limit on the pixels of one decoded image (its default is 2^30): the
/// service decodes only what the rig's cameras give, with room for colour frames.
const OPENCV_MAX_PIXELS: u64 = 1 << 24;

pub fn run(a: Args) -> Result<ExitCode> {
    if !a.bind.ip().is_loopback() && a.token.is_none() {
        if !a.insecure_no_token {
            anyhow::bail!(
                "binding {} (not loopback) without --token would let anyone on the network read the stream and post frames: give --token (or TENDONSCOPE_TOKEN), or --insecure-no-token",
                a.bind
            );
        }
        eprintln!(
            "warning: serving {} without a token (--insecure-no-token): anyone who can reach it reads the stream and posts frames",
            a.bind
        );
    }
    if let Some(fx) = a.foxglove {
        if !fx.ip().is_loopback() && !a.insecure_no_token {
            anyhow::bail!(
                "the Foxglove WebSocket has no token: binding it to {fx} (not loopback) would let anyone on the network read it; bind it to 127.0.0.1 (tunnel or proxy it), or pass --insecure-no-token"
            );
        }
    }
    if std::env::var_os("OPENCV_IO_MAX_IMAGE_PIXELS").is_none() {
        // Read by OpenCV at its first decode, which is below.
        std::env::set_var("OPENCV_IO_MAX_IMAGE_PIXELS", OPENCV_MAX_PIXELS.to_string());
    }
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
    } else if super::process::is_bag(std::path::Path::new(&spec)) {
        let bag = a.bag.open(std::path::Path::new(&spec))?;
        if let Some(why) = &bag.stopped {
            eprintln!("warning: the bag ends early ({why}); replaying what was read");
        }
        let rig = a
            .rig
            .clone()
            .unwrap_or_else(|| super::default_calib("rig.yaml"));
        let max = {
            let r = Rig::load(&rig)?;
            (r.image_width, r.image_height)
        };
        eprintln!(
            "decoding {} pairs of {spec} into memory ({} left, {} right unpaired)…",
            bag.pairs.len(),
            bag.unpaired_left,
            bag.unpaired_right
        );
        let frames = bag
            .pairs
            .iter()
            .map(|p| {
                let pair = tendonscope::source::bag::decode_pair(p, how, max)
                    .map(std::sync::Arc::new)
                    .map_err(Into::into);
                (p.time_s, pair)
            })
            .collect();
        (
            Source::replay_frames(frames, !a.no_loop),
            rig,
            super::default_calib("robot.yaml"),
            format!("bag {spec}"),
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
    let options = a.image.pipeline_options();
    let model = LoadModel::new(robot);
    let (limits, smoothing) = a.monitor.watching(&model)?;
    let pipeline = Pipeline::new(rig, model, options).map_err(|e| anyhow::anyhow!("{e}"))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let options = tendonscope::server::ServiceOptions {
        access: tendonscope::server::Access {
            token: a.token.clone().filter(|t| !t.is_empty()),
            allowed_origins: a.allow_origin.clone(),
        },
        limits: Some(limits),
        smoothing,
        foxglove: a.foxglove,
        motion: a.time.time_check()?.map(|_| a.time.limits()),
        tracking: a.track,
    };
    rt.block_on(tendonscope::server::serve(
        pipeline, source, name, a.bind, options,
    ))?;
    Ok(ExitCode::SUCCESS)
}
