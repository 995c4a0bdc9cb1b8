use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::process::ExitCode;
use tendonscope::model::{LoadModel, Robot};
use tendonscope::twin::recording::{write_recording, ImageFormat};
use tendonscope::twin::{
    board_poses, render_chessboard_pair, trajectory, Appearance, Background, ChessboardSpec,
    ColourRenderer, ColourScene, PairRenderer, RigSpec, StereoRenderer,
};
use tendonscope::vision::Rig;

#[derive(clap::Args, Debug, Clone)]
pub struct LookArgs {
    /// Seed of clutter, texture and noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long, default_value_t = 240.0, allow_hyphen_values = true)]
    light_azimuth_deg: f64,
    #[arg(long, default_value_t = 35.0, allow_hyphen_values = true)]
    light_elevation_deg: f64,
    #[arg(long, default_value_t = 1.0)]
    brightness: f64,
    #[arg(long, default_value_t = 1.0)]
    contrast: f64,
    /// Sensor noise σ in grey levels.
    #[arg(long, default_value_t = 2.0)]
    noise: f64,
    /// Optical blur σ in pixels.
    #[arg(long, default_value_t = 0.7)]
    blur_px: f64,
    #[arg(long, value_enum, default_value_t = BackgroundArg::Cluttered)]
    background: BackgroundArg,
    #[arg(long, default_value_t = 70.0)]
    background_level: f64,
    #[arg(long, default_value_t = 215.0)]
    catheter_level: f64,
    /// Uniform shading (geometric checks).
    #[arg(long)]
    flat: bool,
    /// A rigid tip cap this long (mm) past the bending section (drawn in the cap's
    /// colour or at --cap-level); default: the robot file's `tip_cap_mm`, else none.
    /// The recording's robot.yaml declares it.
    #[arg(long)]
    cap_length_mm: Option<f64>,
    #[arg(long)]
    cap_level: Option<f64>,
    /// Colour images of a scene instead of grey: `green-lab` is a white catheter with
    /// a red cap leaving a green sheath in front of green cloth (the levels above
    /// are then the scene's).
    #[arg(long, value_enum)]
    scene: Option<SceneArg>,
}

#[derive(clap::ValueEnum, Debug, Clone, Copy)]
pub enum SceneArg {
    GreenLab,
}

impl SceneArg {
    pub fn colours(&self) -> ColourScene {
        match self {
            SceneArg::GreenLab => ColourScene::GREEN_LAB,
        }
    }
}

#[derive(clap::ValueEnum, Debug, Clone, Copy)]
pub enum BackgroundArg {
    Plain,
    Gradient,
    Cluttered,
}

impl LookArgs {
    pub fn appearance(&self) -> Appearance {
        Appearance {
            seed: self.seed,
            light_azimuth_deg: self.light_azimuth_deg,
            light_elevation_deg: self.light_elevation_deg,
            brightness: self.brightness,
            contrast: self.contrast,
            noise_sigma: self.noise,
            blur_sigma_px: self.blur_px,
            background: match self.background {
                BackgroundArg::Plain => Background::Plain,
                BackgroundArg::Gradient => Background::Gradient,
                BackgroundArg::Cluttered => Background::Cluttered,
            },
            background_level: self.background_level,
            catheter_level: self.catheter_level,
            flat_shading: self.flat,
            catheter: true,
            // The robot file's cap, overridden by the flag: set in `run`.
            cap_length_mm: 0.0,
            cap_level: self.cap_level,
            mount_level: None,
        }
    }
}

#[derive(clap::Args, Debug, Clone)]
pub struct RigSpecArgs {
    /// Build a synthetic rig instead of reading one: focal length (px).
    #[arg(long)]
    focal_px: Option<f64>,
    #[arg(long)]
    baseline_mm: Option<f64>,
    #[arg(long)]
    distance_mm: Option<f64>,
    #[arg(long, allow_hyphen_values = true)]
    aim_z_mm: Option<f64>,
    #[arg(long, allow_hyphen_values = true)]
    view_azimuth_deg: Option<f64>,
    /// Cameras this far apart in azimuth around the catheter (deg) instead of a
    /// side-by-side pair; the right one at --distance-right-mm.
    #[arg(long)]
    separation_deg: Option<f64>,
    #[arg(long)]
    distance_right_mm: Option<f64>,
}

impl RigSpecArgs {
    pub fn spec(&self) -> Option<RigSpec> {
        if self.focal_px.is_none()
            && self.baseline_mm.is_none()
            && self.distance_mm.is_none()
            && self.aim_z_mm.is_none()
            && self.view_azimuth_deg.is_none()
            && self.separation_deg.is_none()
        {
            return None;
        }
        let d = RigSpec::default();
        Some(RigSpec {
            focal_px: self.focal_px.unwrap_or(d.focal_px),
            baseline_mm: self.baseline_mm.unwrap_or(d.baseline_mm),
            distance_mm: self.distance_mm.unwrap_or(d.distance_mm),
            aim_z_mm: self.aim_z_mm.unwrap_or(d.aim_z_mm),
            view_azimuth_deg: self.view_azimuth_deg.unwrap_or(d.view_azimuth_deg),
            separation_deg: self.separation_deg,
            distance_right_mm: self.distance_right_mm,
            ..d
        })
    }
}

#[derive(clap::ValueEnum, Debug, Clone, Copy)]
pub enum TrajectoryArg {
    /// θ 0 → max → 0 while ϕ turns once (no-slack lengths).
    Sweep,
    /// The paper's grid: home, θ ∈ {10, 30, 50}° × ϕ ∈ {0, 45, …, 315}°.
    Grid,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output recording folder.
    #[arg(long)]
    out: PathBuf,
    /// Rig file (default: calib/rig.yaml), unless a synthetic rig is given.
    #[arg(long)]
    rig: Option<PathBuf>,
    #[command(flatten)]
    rig_spec: RigSpecArgs,
    #[arg(long)]
    robot: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = TrajectoryArg::Sweep)]
    trajectory: TrajectoryArg,
    /// CSV of `theta_deg,phi_deg[,length_mm]` rows (or `none`), instead of a trajectory.
    #[arg(long)]
    configs: Option<PathBuf>,
    #[arg(long, default_value_t = 1.0)]
    duration_s: f64,
    #[arg(long, default_value_t = 200.0)]
    rate_hz: f64,
    #[arg(long, default_value_t = 90.0)]
    theta_max_deg: f64,
    /// Image format: png, or jpg (with --jpeg-quality).
    #[arg(long, default_value = "png")]
    format: String,
    #[arg(long, default_value_t = 95)]
    jpeg_quality: i32,
    /// Render this many chessboard pairs (9×6 inner corners) instead of the catheter.
    #[arg(long)]
    chessboard: Option<usize>,
    #[arg(long, default_value_t = 20.0)]
    square_mm: f64,
    #[command(flatten)]
    look: LookArgs,
}

pub fn load_rig(rig: Option<PathBuf>, spec: &RigSpecArgs) -> Result<Rig> {
    if let Some(s) = spec.spec() {
        return Ok(s.build());
    }
    let path = rig.unwrap_or_else(|| super::default_calib("rig.yaml"));
    Ok(Rig::load(&path)?)
}

pub fn run(a: Args) -> Result<ExitCode> {
    let rig = load_rig(a.rig.clone(), &a.rig_spec)?;
    let mut robot = Robot::from_file(
        a.robot
            .clone()
            .unwrap_or_else(|| super::default_calib("robot.yaml")),
    )?;
    if let Some(c) = a.look.cap_length_mm {
        if !(c.is_finite() && c >= 0.0) {
            bail!("--cap-length-mm must be ≥ 0, got {c}");
        }
        robot.tip_cap_mm = (c > 0.0).then_some(c);
    }
    let format = match a.format.as_str() {
        "png" => ImageFormat::Png,
        "jpg" | "jpeg" => {
            if !(1..=100).contains(&a.jpeg_quality) {
                bail!("--jpeg-quality must be 1..100");
            }
            ImageFormat::Jpeg(a.jpeg_quality)
        }
        other => bail!("--format must be png or jpg, got {other}"),
    };
    let look = Appearance {
        cap_length_mm: robot.tip_cap_mm.unwrap_or(0.0),
        ..a.look.appearance()
    };
    let start = std::time::Instant::now();
    if let Some(count) = a.chessboard {
        render_chessboards(&a, &rig, &look, format, count)?;
        eprintln!(
            "rendered {count} chessboard pairs into {} in {:.2} s",
            a.out.display(),
            start.elapsed().as_secs_f64()
        );
        return Ok(ExitCode::SUCCESS);
    }
    let model = LoadModel::new(robot.clone());
    let frames = match &a.configs {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read {}", p.display()))?;
            trajectory::from_csv(&model, &text, a.rate_hz)
                .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
        }
        None => match a.trajectory {
            TrajectoryArg::Sweep => {
                trajectory::sweep(&model, a.duration_s, a.rate_hz, a.theta_max_deg)?
            }
            TrajectoryArg::Grid => trajectory::paper_grid(&model, a.rate_hz)?,
        },
    };
    let renderer: Box<dyn PairRenderer> = match a.look.scene {
        Some(scene) => Box::new(ColourRenderer::new(&rig, &robot, &look, &scene.colours())?),
        None => Box::new(StereoRenderer::new(&rig, &robot, &look)?),
    };
    let bar = progress(frames.len() as u64);
    write_recording(&a.out, renderer.as_ref(), &robot, &frames, format, &|| {
        bar.inc(1)
    })?;
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    eprintln!(
        "rendered {} stereo frames into {} in {:.2} s ({:.1} ms per frame, all cores)",
        frames.len(),
        a.out.display(),
        secs,
        1e3 * secs / frames.len().max(1) as f64
    );
    Ok(ExitCode::SUCCESS)
}

/// `render --chessboard COUNT`: board pairs, their poses, the board and the rig.
fn render_chessboards(
    a: &Args,
    rig: &Rig,
    look: &tendonscope::twin::Appearance,
    format: ImageFormat,
    count: usize,
) -> Result<()> {
    let spec = ChessboardSpec {
        square_mm: a.square_mm,
        ..ChessboardSpec::default()
    };
    let dir = &a.out;
    for s in ["left", "right"] {
        std::fs::create_dir_all(dir.join(s))
            .with_context(|| format!("cannot create {}", dir.join(s).display()))?;
    }
    let dist = rig
        .left_from_base
        .map(|b| b.translation.vector.norm())
        .unwrap_or(400.0);
    let mut poses_csv = csv::Writer::from_path(dir.join("board_poses.csv"))?;
    poses_csv.write_record([
        "pair", "r00", "r01", "r02", "r10", "r11", "r12", "r20", "r21", "r22", "tx_mm", "ty_mm",
        "tz_mm",
    ])?;
    let bar = progress(count as u64);
    for (i, pose) in board_poses(&spec, count, look.seed, dist)
        .iter()
        .enumerate()
    {
        let v = render_chessboard_pair(rig, &spec, pose, look, i as u64)?;
        for (side, img) in ["left", "right"].iter().zip(v.images.iter()) {
            let p = dir
                .join(side)
                .join(format!("{i:06}.{}", format.extension()));
            opencv::imgcodecs::imwrite(&p.display().to_string(), img, &format.params())?;
        }
        let r = pose.rotation.matrix();
        let mut record = vec![i.to_string()];
        record.extend((0..9).map(|k| r[(k / 3, k % 3)].to_string()));
        record.extend(
            [0, 1, 2]
                .map(|k| pose.translation.vector[k])
                .map(|v| v.to_string()),
        );
        poses_csv.write_record(&record)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    poses_csv.flush()?;
    std::fs::write(
        dir.join("board.txt"),
        format!(
            "inner_corners: {}x{}\nsquare_mm: {}\n",
            spec.cols, spec.rows, spec.square_mm
        ),
    )?;
    rig.save(dir.join("rig.yaml"))?;
    Ok(())
}

pub fn progress(n: u64) -> ProgressBar {
    let bar = ProgressBar::new(n);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} {elapsed_precise} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

#[derive(clap::Args, Debug)]
pub struct MakeRigArgs {
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    spec: RigSpecArgs,
}

/// Writes a synthetic rig (the default spec, or the one given).
pub fn make_rig(a: MakeRigArgs) -> Result<ExitCode> {
    let rig = a.spec.spec().unwrap_or_default().build();
    rig.save(&a.out)?;
    eprintln!(
        "wrote {} (baseline {:.2} mm)",
        a.out.display(),
        rig.baseline_mm()
    );
    Ok(ExitCode::SUCCESS)
}
