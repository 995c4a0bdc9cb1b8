//! `tendonscope eval`: the accuracy benchmark over randomised looks and rigs.

use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;
use tendonscope::eval::bench::{run, BaseResult, EvalOptions, EvalReport};
use tendonscope::eval::sight::TipSight;
use tendonscope::eval::Accuracy;
use tendonscope::model::Robot;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Looks (light, image, rig) drawn at random.
    #[arg(long, default_value_t = 20)]
    looks: usize,
    /// Random shapes measured per look.
    #[arg(long, default_value_t = 100)]
    frames: usize,
    /// Seed of every random choice. Report figures only for a seed the pipeline was
    /// not tuned on.
    #[arg(long)]
    seed: u64,
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Keep the rendered recordings (look-NN/{measure,rest,bent1,bent2}, each with the
    /// renderer's rig.yaml), each look's registered base (look-NN/registered-rig.yaml)
    /// and the rough guess its registration started from (look-NN/guess-rig.yaml) here.
    #[arg(long)]
    keep: Option<PathBuf>,
    #[arg(long)]
    json: bool,
    /// Only look K (0-based) of the run, with the same light, rig, shapes and
    /// starting guess as in the whole run of --looks: to see one look again.
    #[arg(long, value_name = "K")]
    only_look: Option<usize>,
    /// Measure with each side's common shift fitted (as `process --side-shifts`).
    #[arg(long)]
    side_shifts: bool,
    /// Measure (and register) with the tube's apparent width free (as
    /// `process --free-width`).
    #[arg(long)]
    free_width: bool,
    /// Render every look with uniform shading (no light, no texture) but otherwise
    /// the same looks and shapes: the error left is the geometry's, not the light's.
    #[arg(long)]
    flat_shading: bool,
}

fn line(name: &str, b: &BaseResult, in_view: usize) -> String {
    let a = &b.accuracy;
    format!(
        "  {name:<11} {}/{in_view} in view measured; θ {:.2}/{:.2}/{:.2}°, ϕ {:.2}°, Lc {:.2}/{:.2}/{:.2} mm, T {:.2} N; gross {} ({} within 3 SD, {} along the line of sight); 2 SD θ {:.0} % Lc {:.0} %",
        b.measured_in_view,
        a.theta_deg.mean,
        a.theta_deg.p95,
        a.theta_deg.max,
        a.phi_deg.mean,
        a.length_mm.mean,
        a.length_mm.p95,
        a.length_mm.max,
        a.tension_n.mean,
        a.gross,
        a.gross_covered_3sd,
        b.tip_sight.gross_along_sight,
        100.0 * a.theta_covered_2sd,
        100.0 * a.length_covered_2sd
    )
}

/// Where the tips are off, along the line of sight (depth) or across it.
fn sight_line(a: &Accuracy, s: &TipSight) {
    println!("  {}", s.describe(a.gross));
    println!("  {}", s.describe_headings());
}

fn overall(name: &str, a: &Accuracy, measured: usize, in_view: usize) {
    println!(
        "{name}: {} frames measured of {in_view} in view ({:.1} %)",
        measured,
        100.0 * measured as f64 / in_view.max(1) as f64
    );
    for (what, d, unit) in [
        ("θ", &a.theta_deg, "°"),
        ("ϕ (θ ≥ 10°)", &a.phi_deg, "°"),
        ("Lc", &a.length_mm, " mm"),
        ("tension", &a.tension_n, " N"),
    ] {
        println!(
            "  {what:<12} mean {:.3}{unit}  median {:.3}  p95 {:.3}  max {:.3}",
            d.mean, d.median, d.p95, d.max
        );
    }
    println!(
        "  gross errors (> 1° or 1 mm): {} of {} ok frames ({:.2} %), {} within 3 SD; 2-SD coverage θ {:.1} %, Lc {:.1} %",
        a.gross,
        a.frames,
        100.0 * a.gross_rate(),
        a.gross_covered_3sd,
        100.0 * a.theta_covered_2sd,
        100.0 * a.length_covered_2sd
    );
}

fn print(r: &EvalReport) {
    println!(
        "eval: seed {}, {} looks × {} frames{}",
        r.seed,
        r.looks.len(),
        r.frames_per_look,
        if r.looks.iter().any(|l| l.look.appearance.flat_shading) {
            ", uniform shading"
        } else {
            ""
        }
    );
    for l in &r.looks {
        let a = &l.look.appearance;
        let g = &l.look.rig;
        println!(
            "look {:2}: light {:.0}°/{:.0}°, brightness {:.2}, contrast {:.2}, noise {:.1}, blur {:.2} px, {:?}; f {:.0} px, baseline {:.0} mm at {:.0} mm, view {:+.0}°, depth {:.2} px/mm at the tips{}",
            l.index,
            a.light_azimuth_deg,
            a.light_elevation_deg,
            a.brightness,
            a.contrast,
            a.noise_sigma,
            a.blur_sigma_px,
            a.background,
            g.focal_px,
            g.baseline_mm,
            g.distance_mm,
            g.view_azimuth_deg,
            l.true_base.tip_sight.right_px_per_mm.median,
            l.registered_base_offset_mm
                .zip(l.registered_base_sd_mm)
                .map(|(d, sd)| format!(
                    "; registered base {d:.2} mm from the renderer's (SD {sd:.2} mm){}",
                    l.registered_base_rotation_deg
                        .zip(l.registered_base_rotation_sd_deg)
                        .map(|(r, rs)| format!(", axes {r:.2}° (SD {rs:.2}°)"))
                        .unwrap_or_default()
                ))
                .unwrap_or_default()
        );
        for why in &l.registration_left_out {
            println!("  registered  left out {why}");
        }
        match (&l.registered, &l.registration_error) {
            (Some(b), _) => println!("{}", line("registered", b, l.in_view)),
            (None, Some(e)) => println!("  registered  failed: {e}"),
            _ => {}
        }
        println!("{}", line("true base", &l.true_base, l.in_view));
    }
    overall(
        "overall, registered base",
        &r.overall_registered,
        r.measured_in_view_registered,
        r.in_view,
    );
    sight_line(&r.overall_registered, &r.overall_tip_sight_registered);
    overall(
        "overall, true base",
        &r.overall_true_base,
        r.measured_in_view_true_base,
        r.in_view,
    );
    sight_line(&r.overall_true_base, &r.overall_tip_sight_true_base);
}

pub fn run_cli(a: Args) -> Result<ExitCode> {
    let robot = Robot::from_file(
        a.robot
            .clone()
            .unwrap_or_else(|| super::default_calib("robot.yaml")),
    )?;
    let opts = EvalOptions {
        looks: a.looks,
        frames: a.frames,
        seed: a.seed,
        keep: a.keep.clone(),
        pipeline: tendonscope::pipeline::PipelineOptions {
            side_shifts: a.side_shifts,
            free_width: a.free_width,
            ..Default::default()
        },
        flat_shading: a.flat_shading,
        only_look: a.only_look,
    };
    if let Some(k) = a.only_look.filter(|k| *k >= a.looks) {
        anyhow::bail!(
            "--only-look {k}: the run has looks 0–{} (--looks {})",
            a.looks.saturating_sub(1),
            a.looks
        );
    }
    let shown = if a.only_look.is_some() { 1 } else { a.looks };
    let bar = super::render::progress((shown * a.frames) as u64);
    let report = run(&robot, &opts, &|| bar.inc(1))?;
    bar.finish_and_clear();
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print(&report);
    }
    Ok(ExitCode::SUCCESS)
}
