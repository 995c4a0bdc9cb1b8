//! Writes a rendered stereo recording in the folder layout of INTERFACES.md.

use super::render::{PairRenderer, RenderError};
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
    renderer: &dyn PairRenderer,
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
    let csv_err = |name: &str, e: csv::Error| werr(&dir.join(name), e);
    let mut truth =
        csv::Writer::from_path(dir.join("truth.csv")).map_err(|e| csv_err("truth.csv", e))?;
    let mut stamps = csv::Writer::from_path(dir.join("timestamps.csv"))
        .map_err(|e| csv_err("timestamps.csv", e))?;
    truth
        .write_record(["frame", "time_s", "theta_deg", "phi_deg", "length_mm"])
        .map_err(|e| csv_err("truth.csv", e))?;
    stamps
        .write_record(["frame", "time_s"])
        .map_err(|e| csv_err("timestamps.csv", e))?;
    for (i, (t, q)) in frames.iter().enumerate() {
        let (frame, time) = (i.to_string(), format!("{t:.6}"));
        stamps
            .write_record([&frame, &time])
            .map_err(|e| csv_err("timestamps.csv", e))?;
        let shape = match q {
            Some(q) => [q.theta_deg(), q.phi_deg(), q.length_mm].map(|v| format!("{v:.6}")),
            None => Default::default(),
        };
        truth
            .write_record([&frame, &time, &shape[0], &shape[1], &shape[2]])
            .map_err(|e| csv_err("truth.csv", e))?;
    }
    truth.flush().map_err(|e| werr(&dir.join("truth.csv"), e))?;
    stamps
        .flush()
        .map_err(|e| werr(&dir.join("timestamps.csv"), e))?;
    let write = |name: &str, text: &str| -> Result<(), RecordingError> {
        let p = dir.join(name);
        std::fs::File::create(&p)
            .and_then(|mut f| f.write_all(text.as_bytes()))
            .map_err(|e| werr(&p, e))
    };
    write("robot.yaml", &robot.to_yaml_string())?;
    renderer
        .rig()
        .save(dir.join("rig.yaml"))
        .map_err(|e| werr(&dir.join("rig.yaml"), e))?;
    Ok(())
}
