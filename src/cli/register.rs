use anyhow::{bail, Context, Result};
use nalgebra::{Matrix3, Vector3};
use std::path::PathBuf;
use std::process::ExitCode;
use tendonscope::model::Robot;
use tendonscope::register::BentFrames;
use tendonscope::register::{register_base, RestLength};
use tendonscope::source::recording::read_pairs_as;
use tendonscope::source::recording::Recording;
use tendonscope::vision::rig::pose;
use tendonscope::vision::Rig;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Calibrated rig; its base frame (if any) is the starting guess.
    #[arg(long)]
    rig: PathBuf,
    /// Recording of the catheter at rest (straight).
    #[arg(long)]
    rest: PathBuf,
    /// Recording of the catheter bent by pulling one tendon alone, or bent towards
    /// that tendon: `REC` (tendon 1) or `REC:K` (tendon K). Repeat it: a sideways bend
    /// and one towards or away from the cameras together give the best frame.
    /// Without one, the rotation about the rest axis stays as guessed.
    #[arg(long)]
    bent: Vec<String>,
    /// Turn the starting frame about its rest axis by this much first (deg): where
    /// tendon 1 lies relative to the guess, when no bent recording says it.
    #[arg(long, allow_hyphen_values = true)]
    phi_offset_deg: Option<f64>,
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Output rig file (default: overwrite --rig).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Rough base point in left-camera coordinates, mm: "x,y,z".
    #[arg(long, allow_hyphen_values = true)]
    guess_base_mm: Option<String>,
    /// Rough rest axis (base → tip) in left-camera coordinates: "x,y,z" (default 0,1,0:
    /// hanging down the image).
    #[arg(long, allow_hyphen_values = true)]
    guess_axis: Option<String>,
    /// Frames of each recording to average.
    #[arg(long, default_value_t = 20)]
    frames: usize,
    #[arg(long)]
    json: bool,
    /// Fit the rest length instead of holding it at the robot's `length_mm` (when the
    /// mount's edge, where the base frame starts, is not where that length begins).
    #[arg(long)]
    fit_rest_length: bool,
    /// How the images are read, as for `process` (the rest and bent recordings alike).
    #[command(flatten)]
    image: super::image::ImageArgs,
}

fn vec3(s: &str, what: &str) -> Result<Vector3<f64>> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("{what}: expected x,y,z"))?;
    if v.len() != 3 {
        bail!("{what}: expected three numbers x,y,z, got {}", v.len());
    }
    Ok(Vector3::new(v[0], v[1], v[2]))
}

pub fn run(a: Args) -> Result<ExitCode> {
    let mut rig = Rig::load(&a.rig)?;
    if let Some(b) = &a.guess_base_mm {
        let t = vec3(b, "--guess-base-mm")?;
        let z = a
            .guess_axis
            .as_deref()
            .map(|s| vec3(s, "--guess-axis"))
            .transpose()?
            .unwrap_or(Vector3::new(0.0, 1.0, 0.0))
            .normalize();
        // Any x perpendicular to z will do for the guess: the bent recording sets it.
        let x = (Vector3::x() - z * z.x)
            .try_normalize(1e-9)
            .unwrap_or(Vector3::z());
        rig.left_from_base = Some(pose(Matrix3::from_columns(&[x, z.cross(&x), z]), t));
    }
    if let (Some(d), Some(b)) = (a.phi_offset_deg, rig.left_from_base) {
        let turn = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), d.to_radians());
        rig.left_from_base = Some(pose(
            b.rotation.matrix() * turn.matrix(),
            b.translation.vector,
        ));
    }
    let robot = Robot::from_file(
        a.robot
            .clone()
            .unwrap_or_else(|| super::default_calib("robot.yaml")),
    )?;
    let how = a.image.grey_from();
    let rest = read_pairs_as(&Recording::open(&a.rest)?, a.frames, how);
    let mut bents = Vec::new();
    for spec in &a.bent {
        let (path, tendon) = match spec.rsplit_once(':') {
            Some((p, k)) if k.chars().all(|c| c.is_ascii_digit()) && !k.is_empty() => {
                (p.to_string(), k.parse::<usize>()?)
            }
            _ => (spec.clone(), 1),
        };
        bents.push((
            read_pairs_as(&Recording::open(&path)?, a.frames, how),
            tendon,
        ));
    }
    let refs: Vec<BentFrames> = bents
        .iter()
        .map(|(frames, tendon)| BentFrames {
            frames,
            tendon: *tendon,
        })
        .collect();
    let rest_length = if a.fit_rest_length {
        RestLength::Fitted
    } else {
        RestLength::Known
    };
    let options = a.image.pipeline_options();
    let reg = register_base(&rig, &robot, &rest, &refs, rest_length, options)?;
    if let Some(old) = rig.left_from_base {
        let d = (reg.left_from_base.translation.vector - old.translation.vector).norm();
        let ang = ((old.rotation.matrix().transpose() * reg.left_from_base.rotation.matrix())
            .trace()
            - 1.0)
            .clamp(-2.0, 2.0)
            / 2.0;
        eprintln!(
            "moved from the starting frame by {d:.2} mm and {:.2}°",
            ang.clamp(-1.0, 1.0).acos().to_degrees()
        );
    }
    rig.left_from_base = Some(reg.left_from_base);
    rig.base_covariance = Some(reg.base_covariance);
    let out = a.out.clone().unwrap_or(a.rig.clone());
    rig.save(&out)?;
    if a.json {
        println!("{}", serde_json::to_string(&reg)?);
    } else {
        print_registration(&reg, a.fit_rest_length, &out);
    }
    Ok(ExitCode::SUCCESS)
}

/// The human-readable report of a registration.
fn print_registration(
    reg: &tendonscope::register::Registration,
    fit_rest_length: bool,
    out: &std::path::Path,
) {
    let b = reg.base_point_mm;
    println!(
        "base point (left camera) [{:.3}, {:.3}, {:.3}] mm (1σ {:.3} mm); axes 1σ {:.3}°",
        b[0], b[1], b[2], reg.base_point_sd_mm, reg.axes_sd_deg
    );
    // An end miss or a bend's ϕ alone is NaN where nothing measured it.
    let ends = |px: f64| {
        if px.is_nan() {
            "no end read".to_string()
        } else {
            format!("ends {px:.3}")
        }
    };
    println!(
        "rest: {} frames, RMS {:.3} px (median {:.3}, {}), length {:.2} mm{}",
        reg.rest_frames,
        reg.rest_rms_px,
        reg.rest_median_px,
        ends(reg.rest_tip_median_px),
        reg.rest_length_mm,
        if fit_rest_length { "" } else { " (held)" }
    );
    for b in &reg.bent {
        let alone = if b.phi_alone_deg.is_nan() {
            "alone through the new frame none of its frames is measured".to_string()
        } else {
            format!(
                "alone through the new frame it bends {:.3}° from its tendon (0 expected)",
                b.phi_alone_deg
            )
        };
        println!(
            "bent towards tendon {}: {} frames, RMS {:.3} px (median {:.3}, {}), θ {:.2}°, length {:.2} mm{}; {alone}",
            b.tendon,
            b.frames,
            b.rms_px,
            b.median_px,
            ends(b.tip_median_px),
            b.theta_deg,
            b.length_mm,
            if b.tip_median_px.is_nan() { " (held)" } else { "" },
        );
    }
    for why in &reg.left_out {
        println!("warning: left out: {why}");
    }
    if !reg.rotation_about_axis_measured {
        println!(
            "rotation about the rest axis: kept from the starting frame (not measured: \
             give --bent REC:K, a recording bent towards tendon K, or --phi-offset-deg)"
        );
    }
    if !reg.converged {
        println!(
            "warning: the fit was still moving after {} iterations: check the residuals above",
            reg.iterations
        );
    }
    println!("wrote base_R, base_t, base_cov into {}", out.display());
}
