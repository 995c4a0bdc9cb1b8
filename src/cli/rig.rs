//! `tendonscope rig`: a rig.yaml from other calibrations.

use anyhow::Result;
use std::path::PathBuf;
use std::process::ExitCode;
use tendonscope::vision::Rig;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Two per-camera calibrations with world→camera poses (FileStorage YAML:
    /// image_width, image_height, K1, D1, R1, T1, K2, D2, R2, T2; x_cam = R x_world + T,
    /// mm). The rig's base frame becomes the world frame.
    #[arg(long)]
    from_poses: PathBuf,
    #[arg(long)]
    out: PathBuf,
}

pub fn run(a: Args) -> Result<ExitCode> {
    let rig = Rig::load_world_poses(&a.from_poses)?;
    rig.save(&a.out)?;
    let t = rig.right_from_left.translation.vector;
    let r = rig.right_from_left.rotation.angle().to_degrees();
    println!(
        "wrote {}: baseline {:.2} mm, cameras {r:.1}° apart, base frame = the world frame \
         (refine it with `tendonscope register-base`)",
        a.out.display(),
        t.norm()
    );
    Ok(ExitCode::SUCCESS)
}
