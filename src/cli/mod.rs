//! Command definitions (clap) and dispatch.

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

mod bag;
mod bench;
mod calibrate;
mod design;
mod eval;
mod image;
mod inspect;
mod loadtest;
mod monitor;
mod plot;
mod process;
mod register;
mod render;
mod rig;
mod serve;
mod tensions;
mod track;

/// Sensorless tendon-tension monitoring for tendon-driven catheters.
#[derive(Parser, Debug)]
#[command(name = "tendonscope", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Log level filter (also RUST_LOG), e.g. `info`, `debug`.
    #[arg(long, global = true, default_value = "warn")]
    log: String,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Tendon tensions for one configuration (θ, ϕ, Lc) of a robot.
    Tensions(tensions::Args),
    /// Tendon-count design study (paper Fig. 4): γ and peak tension over θ for n = 2…12.
    Design(design::Args),
    /// Render a synthetic stereo recording (or chessboard pairs) with exact ground truth.
    Render(render::Args),
    /// Write a synthetic rig.yaml (the bundled default rig, or one given by its numbers).
    MakeRig(render::MakeRigArgs),
    /// Build rig.yaml from other calibrations (two world→camera poses).
    Rig(rig::Args),
    /// Calibrate a stereo rig from chessboard photos and write rig.yaml.
    Calibrate(calibrate::Args),
    /// Register the catheter's base frame from a rest recording and bent-by-one-tendon recordings.
    RegisterBase(register::Args),
    /// Process a stereo recording (folder, two videos or a ROS 2 bag) into θ, ϕ, Lc and tensions per frame.
    Process(process::Args),
    /// List a ROS 2 bag's (MCAP) topics, types, counts and rates.
    Inspect(inspect::Args),
    /// Accuracy benchmark over randomised looks and rigs (render, register, measure).
    Eval(eval::Args),
    /// Pipeline speed on one thread over a recording decoded in memory.
    Bench(bench::Args),
    /// Live service: HTTP + WebSocket stream + dashboard.
    Serve(serve::Args),
    /// Load test of a running service's WebSocket stream.
    Loadtest(loadtest::Args),
}

/// A bundled file (`calib/…`, `fixtures/…`): relative to the working directory, else
/// to the crate root the binary was built from.
pub fn bundled(rel: &str) -> PathBuf {
    let local = PathBuf::from(rel);
    if local.exists() {
        return local;
    }
    let built = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel);
    if built.exists() {
        built
    } else {
        local
    }
}

/// A bundled calibration file: `calib/<file>`.
pub fn default_calib(file: &str) -> PathBuf {
    bundled(&format!("calib/{file}"))
}

pub fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(&cli.log));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    match cli.command {
        Command::Tensions(a) => tensions::run(a),
        Command::Design(a) => design::run(a),
        Command::Render(a) => render::run(a),
        Command::MakeRig(a) => render::make_rig(a),
        Command::Rig(a) => rig::run(a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::RegisterBase(a) => register::run(a),
        Command::Process(a) => process::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Eval(a) => eval::run_cli(a),
        Command::Serve(a) => serve::run(a),
        Command::Loadtest(a) => loadtest::run(a),
    }
}
