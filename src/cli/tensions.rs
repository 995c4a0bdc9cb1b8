use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::ExitCode;
use tendonscope::model::{Configuration, LoadModel, Robot};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Robot file (default: calib/robot.yaml).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Bending angle θ in degrees (≥ 0).
    #[arg(long, allow_hyphen_values = true)]
    theta_deg: f64,
    /// Bending-plane angle ϕ in degrees, from the base x axis (tendon 1) towards y.
    #[arg(long, allow_hyphen_values = true)]
    phi_deg: f64,
    /// Centreline length Lc in mm.
    #[arg(long, allow_hyphen_values = true)]
    length_mm: f64,
    /// Print the JSON object of `POST /api/v1/tensions` instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<ExitCode> {
    let path = a
        .robot
        .unwrap_or_else(|| super::default_calib("robot.yaml"));
    let robot = Robot::from_file(&path)?;
    let model = LoadModel::new(robot);
    let q = Configuration::from_degrees(a.theta_deg, a.phi_deg, a.length_mm);
    let report = model.report(&q).context("cannot compute tensions")?;
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "robot {} ({} tendons)  θ = {:.4}°  ϕ = {:.4}°  Lc = {:.4} mm",
        report.robot, report.tendons, report.theta_deg, report.phi_deg, report.length_mm
    );
    println!(
        "no-slack length: worst case {:.4} mm, exact {:.4} mm",
        report.no_slack_worst_case_length_mm, report.no_slack_exact_length_mm
    );
    print!(
        "{:>6} {:>12} {:>6} {:>14} {:>14} {:>14}",
        "tendon", "tension_n", "slack", "dT/dθ N/deg", "dT/dϕ N/deg", "dT/dLc N/mm"
    );
    let disp = report.actuator_displacements_mm.as_ref();
    if disp.is_some() {
        print!(" {:>12} {:>16}", "stretch_mm", "actuator_mm");
    }
    println!();
    let j = &report.jacobian;
    for i in 0..report.tendons {
        print!(
            "{:>6} {:>12.4} {:>6} {:>14.5} {:>14.5} {:>14.5}",
            i + 1,
            report.tensions_n[i],
            if report.slack[i] { "SLACK" } else { "" },
            j.dtension_dtheta_n_per_rad[i].to_radians(),
            j.dtension_dphi_n_per_rad[i].to_radians(),
            j.dtension_dlength_n_per_mm[i]
        );
        if let (Some(d), Some(s)) = (disp, report.stretch_mm.as_ref()) {
            print!(" {:>12.5} {:>16.5}", s[i], d[i]);
        }
        println!();
    }
    if report.any_slack {
        println!("warning: slack tendons would have to push; shorten Lc to the no-slack length");
    }
    Ok(ExitCode::SUCCESS)
}
