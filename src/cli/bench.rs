use anyhow::{bail, Result};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;
use tendonscope::pipeline::{MotionLimits, Tracker};
use tendonscope::source::recording::{read_pair, Recording};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Recording folder; its frames are decoded into memory first.
    rec: PathBuf,
    #[arg(long)]
    rig: Option<PathBuf>,
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Passes over the recording.
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// One line of JSON: {"pairs_per_s":…,"p50_ms":…,"p99_ms":…,…}.
    #[arg(long)]
    json: bool,
    /// Track: each frame starts from the previous frame's shape (the trace is the
    /// same; triangulation and the starting grid are skipped), with the check
    /// against time, as `serve --track` does.
    #[arg(long)]
    track: bool,
    /// Fit each side's common shift (as `process --side-shifts`).
    #[arg(long)]
    side_shifts: bool,
    /// Fit the tube's apparent width free (as `process --free-width`).
    #[arg(long)]
    free_width: bool,
}

/// The pipeline alone, on one thread, on frames already decoded in memory.
pub fn run(a: Args) -> Result<ExitCode> {
    let rec = Recording::open(&a.rec)?;
    let pipe = super::process::setup(
        &rec,
        a.rig.clone(),
        a.robot.clone(),
        tendonscope::pipeline::PipelineOptions {
            side_shifts: a.side_shifts,
            free_width: a.free_width,
            ..Default::default()
        },
    )?;
    let frames: Vec<_> = rec
        .frames
        .iter()
        .filter_map(|f| read_pair(f).ok().map(|p| (f.time_s, p)))
        .collect();
    if frames.is_empty() {
        bail!("{}: no readable stereo pair", a.rec.display());
    }
    let mut lat = Vec::with_capacity(frames.len() * a.repeat.max(1));
    let mut ok = 0usize;
    let start = Instant::now();
    for _ in 0..a.repeat.max(1) {
        // Each pass is a fresh recording: nothing tracked across passes.
        let mut tracker = Tracker::new(&pipe, Some(MotionLimits::default()), true);
        for (time_s, f) in &frames {
            let t = Instant::now();
            let e = if a.track {
                tracker.process(*time_s, f.left.view(), f.right.view())
            } else {
                pipe.process(f.left.view(), f.right.view())
            };
            lat.push(t.elapsed().as_secs_f64() * 1e3);
            ok += (e.status == tendonscope::pipeline::Status::Ok) as usize;
        }
    }
    let total = start.elapsed().as_secs_f64();
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| lat[((lat.len() as f64 - 1.0) * p).round() as usize];
    let pairs_per_s = lat.len() as f64 / total;
    if a.json {
        println!(
            "{}",
            serde_json::json!({"pairs_per_s": pairs_per_s, "p50_ms": q(0.5), "p99_ms": q(0.99), "pairs": lat.len(), "ok": ok, "threads": 1, "tracking": a.track, "width": frames[0].1.left.width, "height": frames[0].1.left.height})
        );
    } else {
        println!(
            "{} pairs ({} ok) of {}x{} on one thread{}: {:.1} pairs/s, p50 {:.3} ms, p99 {:.3} ms",
            lat.len(),
            ok,
            frames[0].1.left.width,
            frames[0].1.left.height,
            if a.track { ", tracking" } else { "" },
            pairs_per_s,
            q(0.5),
            q(0.99)
        );
    }
    Ok(ExitCode::SUCCESS)
}
