//! `tendonscope rig`: a rig.yaml from other calibrations.

use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;
use tendonscope::vision::{ros_calib, Rig};

#[derive(clap::Args, Debug)]
#[group(required = true, multiple = false, id = "from")]
pub struct From {
    /// Two per-camera calibrations with world→camera poses (FileStorage YAML:
    /// image_width, image_height, K1, D1, R1, T1, K2, D2, R2, T2; x_cam = R x_world + T,
    /// mm). The rig's base frame becomes the world frame.
    #[arg(long)]
    from_poses: Option<PathBuf>,
    /// Two ROS camera_info YAML files (left, right) from a stereo calibration: the
    /// extrinsic from their rectification and the right projection's baseline.
    #[arg(long, num_args = 2, value_names = ["LEFT", "RIGHT"])]
    camera_info: Option<Vec<PathBuf>>,
    /// A Kalibr camchain.yaml (cam0 left, cam1 right; pinhole, radtan).
    #[arg(long)]
    kalibr: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    from: From,
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: Args) -> Result<ExitCode> {
    let (rig, base) = match (&a.from.from_poses, &a.from.camera_info, &a.from.kalibr) {
        (Some(p), _, _) => (
            Rig::load_world_poses(p)?,
            "the world frame (refine it with `tendonscope register-base`)",
        ),
        (_, Some(files), _) => (
            ros_calib::from_camera_info(&files[0], &files[1])?,
            "not known: find it with `tendonscope register-base --rest REC --guess-base-mm X,Y,Z`",
        ),
        (_, _, Some(k)) => (
            ros_calib::from_kalibr(k)?,
            "not known: find it with `tendonscope register-base --rest REC --guess-base-mm X,Y,Z`",
        ),
        _ => anyhow::bail!("give --from-poses, --camera-info LEFT RIGHT or --kalibr"),
    };
    rig.save(&a.out)?;
    let t = rig.right_from_left.translation.vector;
    let r = rig.right_from_left.rotation.angle().to_degrees();
    println!(
        "wrote {}: baseline {:.2} mm, cameras {r:.1}° apart, base frame {base}",
        a.out.display(),
        t.norm()
    );
    Ok(ExitCode::SUCCESS)
}
