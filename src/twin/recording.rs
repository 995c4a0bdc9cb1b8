//! Writes a rendered stereo recording in the folder layout of INTERFACES.md.

use super::render::{RenderError, StereoRenderer};
use super::trajectory::Frame;
use crate::model::Robot;
use opencv::core::Vector;
use opencv::imgcodecs;
use rayon::prelude::*;
use std::io::Write;
use std::path::Path;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ImageFormat {
    Png,
    /// JPEG at the given quality (as many cameras record).
    Jpeg(i32),
}

impl ImageFormat {
    pub fn extension(&self) -> &'static str {
        match self {
            ImageFormat::Png => "png",
            ImageFormat::Jpeg(_) => "jpg",
        }
    }
    pub fn params(&self) -> Vector<i32> {
        match self {
            ImageFormat::Png => Vector::from_slice(&[imgcodecs::IMWRITE_PNG_COMPRESSION, 9]),
            ImageFormat::Jpeg(q) => Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, *q]),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("render: {0}")]
    Render(#[from] RenderError),
    #[error("cannot write {path}: {reason}")]
    Write { path: String, reason: String },
}

fn werr(path: &Path, e: impl std::fmt::Display) -> RecordingError {
    RecordingError::Write {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// Renders `frames` into `dir` (all cores), with `truth.csv`, `timestamps.csv`,
/// `rig.yaml` and `robot.yaml`; `on_frame` is called after each frame (progress).
pub fn write_recording(
    dir: &Path,
    renderer: &StereoRenderer,
    robot: &Robot,
    frames: &[Frame],
    format: ImageFormat,
    on_frame: &(dyn Fn() + Sync),
) -> Result<(), RecordingError> {
    for side in ["left", "right"] {
        std::fs::create_dir_all(dir.join(side)).map_err(|e| werr(&dir.join(side), e))?;
    }
    frames
        .par_iter()
        .enumerate()
        .try_for_each(|(i, (_, q))| -> Result<(), RecordingError> {
            let pair = renderer.render(q.as_ref(), i as u64)?;
            for (side, img) in ["left", "right"].iter().zip(pair.iter()) {
                let p = dir
                    .join(side)
                    .join(format!("{i:06}.{}", format.extension()));
                let ok = imgcodecs::imwrite(&p.display().to_string(), img, &format.params())
                    .map_err(|e| werr(&p, e))?;
                if !ok {
                    return Err(werr(&p, "imwrite refused the file"));
                }
            }
            on_frame();
            Ok(())
        })?;
    let mut truth = String::from("frame,time_s,theta_deg,phi_deg,length_mm\n");
    let mut stamps = String::from("frame,time_s\n");
    for (i, (t, q)) in frames.iter().enumerate() {
        stamps.push_str(&format!("{i},{t:.6}\n"));
        match q {
            Some(q) => truth.push_str(&format!(
                "{i},{t:.6},{:.6},{:.6},{:.6}\n",
                q.theta_deg(),
                q.phi_deg(),
                q.length_mm
            )),
            None => truth.push_str(&format!("{i},{t:.6},,,\n")),
        }
    }
    let write = |name: &str, text: &str| -> Result<(), RecordingError> {
        let p = dir.join(name);
        std::fs::File::create(&p)
            .and_then(|mut f| f.write_all(text.as_bytes()))
            .map_err(|e| werr(&p, e))
    };
    write("truth.csv", &truth)?;
    write("timestamps.csv", &stamps)?;
    write("robot.yaml", &robot.to_yaml_string())?;
    renderer
        .rig()
        .save(dir.join("rig.yaml"))
        .map_err(|e| werr(&dir.join("rig.yaml"), e))?;
    Ok(())
}
