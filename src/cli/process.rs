use anyhow::{Context, Result};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use tendonscope::eval::sight::{frame_sights, TipSight};
use tendonscope::eval::{accuracy, Distribution, Measurement};
use tendonscope::export::overlay::overlay;
use tendonscope::export::McapExport;
use tendonscope::model::{LoadModel, Robot};
use tendonscope::monitor::Observed;
use tendonscope::pipeline::{Estimate, Pipeline, PipelineOptions, Status, TimeVerdict};
use tendonscope::source::bag;
use tendonscope::source::recording::{read_pair_within, Recording};
use tendonscope::source::video::VideoPair;
use tendonscope::vision::Rig;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Recording folder (left/, right/, optional truth.csv, rig.yaml, robot.yaml), or a
    /// ROS 2 bag (`.mcap`).
    #[arg(required_unless_present = "left_video")]
    rec: Option<PathBuf>,
    #[command(flatten)]
    bag: super::bag::BagArgs,
    /// Also write the results as MCAP (estimates, transforms, the tube, the overlay).
    #[arg(long)]
    mcap_out: Option<PathBuf>,
    /// Read the recording from two video files instead (frame counts must match).
    #[arg(long, requires = "right_video")]
    left_video: Option<PathBuf>,
    #[arg(long, requires = "left_video")]
    right_video: Option<PathBuf>,
    #[arg(long)]
    rig: Option<PathBuf>,
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Results file (CSV; JSON Lines with --jsonl).
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    jsonl: bool,
    /// Plot θ, ϕ, Lc and the tensions over time into this PNG/SVG.
    #[arg(long)]
    plot: Option<PathBuf>,
    #[command(flatten)]
    image: super::image::ImageArgs,
    #[command(flatten)]
    monitor: super::monitor::MonitorArgs,
    #[command(flatten)]
    track: super::track::TrackArgs,
}

/// Rig and robot: flags, then the recording's own files, then calib/.
pub fn setup(
    rec: &Recording,
    rig: Option<PathBuf>,
    robot: Option<PathBuf>,
    options: PipelineOptions,
) -> Result<Pipeline> {
    let rig_path = rig
        .or_else(|| rec.rig_path())
        .unwrap_or_else(|| super::default_calib("rig.yaml"));
    let robot_path = robot
        .or_else(|| rec.robot_path())
        .unwrap_or_else(|| super::default_calib("robot.yaml"));
    let rig = Rig::load(&rig_path)?;
    let robot = Robot::from_file(&robot_path)?;
    Ok(Pipeline::new(rig, LoadModel::new(robot), options)
        .map_err(|e| anyhow::anyhow!("{}: {e}", rig_path.display()))?)
}

/// The results CSV's columns (INTERFACES.md) for a robot of `n` tendons; the
/// smoothed ones with `--smooth`.
pub fn header(n: usize, smoothed: bool) -> Vec<String> {
    let mut h: Vec<String> = [
        "frame",
        "time_s",
        "status",
        "theta_deg",
        "phi_deg",
        "length_mm",
    ]
    .map(String::from)
    .into();
    h.extend((1..=n).map(|i| format!("tension_{i}_n")));
    h.extend((1..=n).map(|i| format!("tension_{i}_sd_n")));
    h.extend((1..=n).map(|i| format!("no_slack_tension_{i}_n")));
    h.extend(
        [
            "theta_sd_deg",
            "phi_sd_deg",
            "length_sd_mm",
            "rms_px",
            "points_used",
            "total_ms",
            "tip_views",
            "base_offset_left_px",
            "base_offset_right_px",
            "alarms",
        ]
        .map(String::from),
    );
    if smoothed {
        h.extend(
            [
                "smoothed_theta_deg",
                "smoothed_phi_deg",
                "smoothed_length_mm",
            ]
            .map(String::from),
        );
        h.extend((1..=n).map(|i| format!("smoothed_tension_{i}_n")));
    }
    h
}

/// The alarms raised after a frame, e.g. `3:max_tension 4:rate` (tendons 1-based).
fn alarms_cell(o: &Observed) -> String {
    o.alarms
        .iter()
        .map(|a| format!("{}:{}", a.tendon, a.kind.as_str()))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The smoothed columns of a row (empty where the frame has none).
fn smoothed_cells(o: &Observed, n: usize) -> Vec<String> {
    let s = o.smoothed.as_ref();
    let mut cells = vec![
        opt(s.map(|s| s.theta_deg)),
        opt(s.and_then(|s| s.phi_deg)),
        opt(s.map(|s| s.length_mm)),
    ];
    let t = s.and_then(|s| s.tensions_n.as_ref());
    cells.extend((0..n).map(|i| opt(t.map(|t| t[i]))));
    cells
}

fn opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.5}")).unwrap_or_default()
}

/// One results row: numbers at 5 decimals, empty where the frame has none.
pub fn csv_record(frame: usize, t: f64, e: &Estimate, n: usize) -> Vec<String> {
    let mut s = vec![
        frame.to_string(),
        format!("{t:.6}"),
        e.status.as_str().to_string(),
        opt(e.theta_deg),
        opt(e.phi_deg),
        opt(e.length_mm),
    ];
    for v in [&e.tensions_n, &e.tension_sd_n, &e.no_slack_tensions_n] {
        s.extend((0..n).map(|i| opt(v.as_ref().map(|x| x[i]))));
    }
    let ok = e.status == Status::Ok;
    s.push(opt(e.theta_sd_deg));
    s.push(opt(e.phi_sd_deg));
    s.push(opt(e.length_sd_mm));
    s.push(opt(e.rms_px.filter(|_| ok)));
    s.push(if ok {
        e.points_used.to_string()
    } else {
        String::new()
    });
    s.push(format!("{:.3}", e.timings.total_us / 1e3));
    // How many views' ends the length rests on (1: along that view's rays only).
    s.push(if ok {
        e.tip_seen.iter().filter(|t| **t).count().to_string()
    } else {
        String::new()
    });
    // How far each view's catheter lies from the base's projection.
    for v in 0..2 {
        s.push(
            e.base_offset_px
                .map(|o| format!("{:.2}", o[v]))
                .unwrap_or_default(),
        );
    }
    s
}

/// Above this median distance (px) from the base's projection the rig's base frame
/// is not where the catheter leaves its mount (registered: ≈ 0.1–0.5 px).
const BASE_OFF_PX: f64 = 2.0;

/// Warns when the catheter is traced away from where the rig's base projects.
fn warn_base_offset(results: &[Estimate]) {
    for (v, name) in ["left", "right"].iter().enumerate() {
        let mut off: Vec<f64> = results
            .iter()
            .filter_map(|e| e.base_offset_px.map(|o| o[v]))
            .filter(|o| o.is_finite())
            .collect();
        if off.is_empty() {
            continue;
        }
        off.sort_by(f64::total_cmp);
        let median = off[off.len() / 2];
        if median > BASE_OFF_PX {
            println!(
                "warning: in the {name} view the catheter lies {median:.1} px (median) from where \
                 the rig's base frame projects: the base frame is off; measure it with \
                 `tendonscope register-base` before trusting the numbers"
            );
        }
    }
}

/// One JSON Lines row: the estimate, its alarms (and the raises and clears it
/// made, when it made any) and, with `--smooth`, the smoothed shape.
pub fn json_row(frame: usize, t: f64, e: &Estimate, watched: &Observed) -> serde_json::Value {
    let mut v = serde_json::to_value(e).unwrap_or_default();
    if let Some(o) = v.as_object_mut() {
        o.insert("frame".into(), frame.into());
        o.insert("time_s".into(), t.into());
        o.insert("status".into(), e.status.as_str().into());
        o.insert(
            "alarms".into(),
            serde_json::to_value(&watched.alarms).unwrap_or_default(),
        );
        if !watched.events.is_empty() {
            o.insert(
                "alarm_events".into(),
                serde_json::to_value(&watched.events).unwrap_or_default(),
            );
        }
        if let Some(sm) = &watched.smoothed {
            o.insert(
                "smoothed".into(),
                serde_json::to_value(sm).unwrap_or_default(),
            );
        }
    }
    v
}

/// Decoded video frames processed per parallel batch (bounded memory).
const VIDEO_BATCH: usize = 64;

/// Whether a path names a bag rather than a recording folder.
pub fn is_bag(p: &std::path::Path) -> bool {
    p.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
}

pub fn run(a: Args) -> Result<ExitCode> {
    let bag_path = a.rec.clone().filter(|p| is_bag(p));
    let rec = match &a.rec {
        Some(p) if !is_bag(p) => Some(Recording::open(p)?),
        _ => None,
    };
    let pipe = match &rec {
        Some(r) => setup(
            r,
            a.rig.clone(),
            a.robot.clone(),
            a.image.pipeline_options(),
        )?,
        None => setup_files(a.rig.clone(), a.robot.clone(), a.image.pipeline_options())?,
    };
    let n = pipe.model().tendons();
    let start = std::time::Instant::now();
    // (frame, time, estimate), one per input frame whatever happens to it.
    let mut rows: Vec<(usize, f64, Estimate)> = Vec::new();
    // A bag's header stamps (ns), for the MCAP written back.
    let mut stamps: Vec<u64> = Vec::new();
    let mut bag_source: Option<bag::Bag> = None;
    if let (Some(lv), Some(rv)) = (&a.left_video, &a.right_video) {
        let mut video = VideoPair::open(lv, rv)?;
        video.grey_from = a.image.grey_from();
        let bar = super::render::progress(video.frames.max(0) as u64);
        loop {
            let batch: Vec<_> = std::iter::from_fn(|| video.next_pair())
                .take(VIDEO_BATCH)
                .collect();
            if batch.is_empty() {
                break;
            }
            let done: Vec<(usize, f64, Estimate)> = batch
                .into_par_iter()
                .map(|(i, t, pair)| {
                    let e = match pair {
                        Ok(p) => pipe.process(p.left.view(), p.right.view()),
                        Err(s) => Estimate::without_shape(s.into()),
                    };
                    (i, t, e)
                })
                .collect();
            bar.inc(done.len() as u64);
            rows.extend(done);
        }
        bar.finish_and_clear();
    } else if let Some(path) = &bag_path {
        let bag = a.bag.open(path)?;
        println!(
            "bag {}: {} pairs from {} and {}; unpaired: {} left, {} right",
            path.display(),
            bag.pairs.len(),
            bag.left_topic,
            bag.right_topic,
            bag.unpaired_left,
            bag.unpaired_right
        );
        if let Some(why) = &bag.stopped {
            println!("warning: the bag ends early ({why}); processed what was read");
        }
        let how = a.image.grey_from();
        let max = (pipe.rig().image_width, pipe.rig().image_height);
        let bar = super::render::progress(bag.pairs.len() as u64);
        let decoded: Vec<(usize, f64, Estimate, Option<String>)> = bag
            .pairs
            .par_iter()
            .map(|p| {
                let (e, why) = match bag::decode_pair(p, how, max) {
                    Ok(f) => (pipe.process(f.left.view(), f.right.view()), None),
                    Err(err) => (Estimate::without_shape(err.1.into()), Some(err.0)),
                };
                bar.inc(1);
                (p.index, p.time_s, e, why)
            })
            .collect();
        bar.finish_and_clear();
        let mut reasons: BTreeMap<String, usize> = BTreeMap::new();
        for (_, _, _, why) in &decoded {
            if let Some(w) = why {
                *reasons.entry(w.clone()).or_default() += 1;
            }
        }
        for (why, count) in &reasons {
            println!("  {count} frames unreadable: {why}");
        }
        stamps = bag.pairs.iter().map(|p| p.stamp_ns).collect();
        bag_source = Some(bag);
        rows = decoded.into_iter().map(|(i, t, e, _)| (i, t, e)).collect();
    } else if let Some(rec) = &rec {
        let how = a.image.grey_from();
        let max = (pipe.rig().image_width, pipe.rig().image_height);
        let bar = super::render::progress(rec.frames.len() as u64);
        rows = rec
            .frames
            .par_iter()
            .map(|f| {
                let e = match read_pair_within(f, how, max) {
                    Ok(p) => pipe.process(p.left.view(), p.right.view()),
                    Err(s) => Estimate::without_shape(s.into()),
                };
                bar.inc(1);
                (f.index, f.time_s, e)
            })
            .collect();
        bar.finish_and_clear();
    }
    // The check against time needs the frames in order: a pass after the parallel
    // one, measuring a frame again (from the previous shape) where it jumped.
    if let Some(mut check) = a.track.time_check()? {
        let how = a.image.grey_from();
        let max = (pipe.rig().image_width, pipe.rig().image_height);
        let mut verdicts: BTreeMap<&'static str, usize> = BTreeMap::new();
        for (k, (_, t, e)) in rows.iter_mut().enumerate() {
            let again = |q: &tendonscope::model::Configuration| -> Option<Estimate> {
                if let Some(rec) = &rec {
                    let f = read_pair_within(rec.frames.get(k)?, how, max).ok()?;
                    Some(pipe.process_from(f.left.view(), f.right.view(), q))
                } else if let Some(bag) = &bag_source {
                    let f = bag::decode_pair(bag.pairs.get(k)?, how, max).ok()?;
                    Some(pipe.process_from(f.left.view(), f.right.view(), q))
                } else {
                    None
                }
            };
            let taken = std::mem::replace(e, Estimate::without_shape(Status::MissingImage));
            let (checked, verdict) = check.observe(*t, taken, again);
            *e = checked;
            let name = match verdict {
                TimeVerdict::Kept => continue,
                TimeVerdict::Remeasured => "measured again from the previous shape",
                TimeVerdict::Flagged => "flagged inconsistent",
                TimeVerdict::Moved => "taken as a real move",
            };
            *verdicts.entry(name).or_default() += 1;
        }
        for (name, count) in verdicts {
            println!("time check: {count} frames {name}");
        }
    }
    let secs = start.elapsed().as_secs_f64();
    // Alarms and smoothing need the frames in time order: one pass after the
    // parallel one.
    let mut monitor = a.monitor.monitor(pipe.model())?;
    let watched: Vec<Observed> = rows
        .iter()
        .map(|(_, t, e)| monitor.observe(*t, e))
        .collect();
    let file = std::fs::File::create(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    if a.jsonl {
        let mut out = std::io::BufWriter::new(file);
        for ((i, t, e), w) in rows.iter().zip(&watched) {
            writeln!(out, "{}", json_row(*i, *t, e, w))?;
        }
        out.flush()?;
    } else {
        let mut out = csv::Writer::from_writer(file);
        out.write_record(header(n, a.monitor.smooth))?;
        for ((i, t, e), w) in rows.iter().zip(&watched) {
            let mut record = csv_record(*i, *t, e, n);
            record.push(alarms_cell(w));
            if a.monitor.smooth {
                record.extend(smoothed_cells(w, n));
            }
            out.write_record(record)?;
        }
        out.flush()?;
    }
    if let Some(path) = &a.mcap_out {
        let n_rows = rows.len();
        let mut out = McapExport::create(path)?;
        let how = a.image.grey_from();
        let max = (pipe.rig().image_width, pipe.rig().image_height);
        for (k, ((i, t, e), w)) in rows.iter().zip(&watched).enumerate() {
            let stamp_ns = stamps
                .get(k)
                .copied()
                .unwrap_or((t * 1e9).round().max(0.0) as u64);
            let left = match (&bag_source, &rec) {
                (Some(bag), _) => bag::decode(&bag.pairs[k].left, how, max).ok(),
                (None, Some(r)) => r
                    .frames
                    .get(k)
                    .and_then(|f| tendonscope::vision::io::read_grey(&f.left, how).ok()),
                _ => None,
            };
            let overlay = left.and_then(|l| overlay(pipe.rig(), &l, e).ok());
            out.frame(
                stamp_ns,
                &json_row(*i, *t, e, w),
                e,
                pipe.rig(),
                pipe.model().robot(),
                overlay.as_deref(),
            )?;
        }
        out.finish()?;
        eprintln!("wrote {} ({n_rows} frames)", path.display());
    }
    let results: Vec<Estimate> = rows.iter().map(|r| r.2.clone()).collect();
    let mut by: BTreeMap<&str, usize> = BTreeMap::new();
    for e in &results {
        *by.entry(e.status.as_str()).or_default() += 1;
    }
    let ok = by.get("ok").copied().unwrap_or(0);
    println!(
        "frames {}  ok {}  failed {}  ({:.1} frames/s incl. decoding, {} threads)",
        results.len(),
        ok,
        results.len() - ok,
        results.len() as f64 / secs,
        rayon::current_num_threads()
    );
    for (k, v) in &by {
        if *k != "ok" {
            println!("  {k}: {v}");
        }
    }
    warn_base_offset(&results);
    super::monitor::print_intervals(monitor.alarms().intervals());
    let truth = rec.as_ref().and_then(|r| r.truth.as_ref());
    if let Some(truth) = truth {
        print_errors(&pipe, truth, &results);
        if a.monitor.smooth {
            print_smoothed_errors(truth, &results, &watched);
        }
    }
    if let Some(p) = &a.plot {
        let times: Vec<f64> = rows.iter().map(|r| r.1).collect();
        let truth_tensions = truth.map(|t| super::plot::truth_tensions(pipe.model(), t));
        super::plot::time_series_plot(&times, &results, truth_tensions.as_deref(), n, p)?;
        eprintln!("wrote {}", p.display());
    }
    eprintln!("wrote {}", a.out.display());
    Ok(ExitCode::SUCCESS)
}

/// Rig and robot from flags or calib/ (no recording folder to take them from).
fn setup_files(
    rig: Option<PathBuf>,
    robot: Option<PathBuf>,
    options: PipelineOptions,
) -> Result<Pipeline> {
    let rig_path = rig.unwrap_or_else(|| super::default_calib("rig.yaml"));
    let rig = Rig::load(&rig_path)?;
    let robot = Robot::from_file(robot.unwrap_or_else(|| super::default_calib("robot.yaml")))?;
    Pipeline::new(rig, LoadModel::new(robot), options)
        .map_err(|e| anyhow::anyhow!("{}: {e}", rig_path.display()))
}

/// The accuracy summary against the recording's truth.
fn print_errors(
    pipe: &Pipeline,
    truth: &[Option<tendonscope::model::Configuration>],
    results: &[Estimate],
) {
    let measured: Vec<Measurement> = results.iter().map(Measurement::from).collect();
    let s = accuracy(pipe.model(), truth, &measured);
    println!(
        "errors against truth.csv over {} ok frames (mean / median / p95 / max):",
        s.frames
    );
    let row = |name: &str, d: &Distribution, unit: &str| {
        println!(
            "  {name:<13}{:.3} / {:.3} / {:.3} / {:.3} {unit}",
            d.mean, d.median, d.p95, d.max
        )
    };
    row("θ", &s.theta_deg, "deg");
    row("ϕ (θ ≥ 10°)", &s.phi_deg, "deg");
    row("Lc", &s.length_mm, "mm");
    row(
        "tension",
        &s.tension_n,
        "N (vs the model at the true shape)",
    );
    println!(
        "  gross errors (> 1° or 1 mm): {} of {} ({:.1} %), {} within 3 SD; within 2 SD: θ {:.0} %, Lc {:.0} %",
        s.gross,
        s.frames,
        100.0 * s.gross_rate(),
        s.gross_covered_3sd,
        100.0 * s.theta_covered_2sd,
        100.0 * s.length_covered_2sd
    );
    let sight = TipSight::of(&frame_sights(pipe.rig(), truth, &measured));
    if sight.frames > 0 {
        println!("  {}", sight.describe(s.gross));
        println!("  {}", sight.describe_headings());
    }
}

/// The smoothed shape's errors against the truth beside the raw ones, over the
/// frames that have both (RMS / max).
fn print_smoothed_errors(
    truth: &[Option<tendonscope::model::Configuration>],
    results: &[Estimate],
    watched: &[Observed],
) {
    let mut err = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
    for ((w, e), q) in watched.iter().zip(results).zip(truth) {
        if let (Some(s), Some(q), Some(theta), Some(length)) =
            (&w.smoothed, q, e.theta_deg, e.length_mm)
        {
            err[0].push((theta - q.theta_deg()).abs());
            err[1].push((length - q.length_mm).abs());
            err[2].push((s.theta_deg - q.theta_deg()).abs());
            err[3].push((s.length_mm - q.length_mm).abs());
        }
    }
    if err[0].is_empty() {
        return;
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    for (name, t, l) in [("raw", &err[0], &err[1]), ("smoothed", &err[2], &err[3])] {
        println!(
            "  {name:<9} RMS / max: θ {:.3} / {:.3} deg, Lc {:.3} / {:.3} mm ({} frames)",
            rms(t),
            max(t),
            rms(l),
            max(l),
            t.len()
        );
    }
}
