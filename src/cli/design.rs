use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;
use tendonscope::model::{design_table, Robot};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Robot whose geometry gives the peak tension (default: calib/robot.yaml).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Plot file to write, `.svg` or `.png`.
    #[arg(long, default_value = "design.svg")]
    plot: PathBuf,
    /// Table step in θ (degrees).
    #[arg(long, default_value_t = 10.0)]
    step_deg: f64,
    /// Print the table as JSON rows instead of text.
    #[arg(long)]
    json: bool,
}

pub const TENDON_COUNTS: std::ops::RangeInclusive<usize> = 2..=12;

pub fn run(a: Args) -> Result<ExitCode> {
    if !(a.step_deg > 0.0 && a.step_deg <= 90.0) {
        anyhow::bail!("--step-deg must be in (0, 90], got {}", a.step_deg);
    }
    let robot = Robot::from_file(
        a.robot
            .unwrap_or_else(|| super::default_calib("robot.yaml")),
    )?;
    let steps = (90.0 / a.step_deg).floor() as usize;
    let thetas: Vec<f64> = (0..=steps).map(|i| i as f64 * a.step_deg).collect();
    let rows = design_table(&robot, TENDON_COUNTS, &thetas);
    if a.json {
        println!("{}", serde_json::to_string(&rows)?);
    } else {
        println!(
            "γ = (k−1)θ/n  and peak tension C_F·γ (N) for robot {}",
            robot.name
        );
        print!("{:>8}", "θ (deg)");
        for n in TENDON_COUNTS {
            print!(" {:>13}", format!("n={n}"));
        }
        println!();
        for (ti, theta) in thetas.iter().enumerate() {
            print!("{theta:>8.1}");
            for (ni, _) in TENDON_COUNTS.enumerate() {
                let r = &rows[ni * thetas.len() + ti];
                print!(" {:>5.3} {:>6.2}N", r.gamma, r.peak_tension_n);
            }
            println!();
        }
        println!("n = 2 and n = 4 give the same γ = θ/2 (k − 1 = 1 vs 2 over n = 2 vs 4).");
    }
    let fine: Vec<f64> = (0..=90).map(|d| d as f64).collect();
    super::plot::design_plot(&robot, &design_table(&robot, TENDON_COUNTS, &fine), &a.plot)?;
    eprintln!("wrote {}", a.plot.display());
    Ok(ExitCode::SUCCESS)
}
