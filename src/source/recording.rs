//! A stereo recording folder (INTERFACES.md): `left/`, `right/` with the same names,
//! optional `timestamps.csv`, `truth.csv`, `rig.yaml`, `robot.yaml`.

use crate::model::Configuration;
use crate::pipeline::Status;
use crate::vision::colour::{to_grey, GreyFrom};
use opencv::core::Mat;
use opencv::imgcodecs;
use opencv::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("recording {path}: {reason}")]
    Layout { path: String, reason: String },
    #[error("recording {path}: {file} line {line}: {reason}")]
    Csv {
        path: String,
        file: &'static str,
        line: usize,
        reason: String,
    },
}

#[derive(Debug, Clone)]
pub struct FrameEntry {
    pub index: usize,
    pub name: String,
    pub left: PathBuf,
    /// `None` where the right image is missing.
    pub right: Option<PathBuf>,
    pub time_s: f64,
}

#[derive(Debug, Clone)]
pub struct Recording {
    pub dir: PathBuf,
    pub frames: Vec<FrameEntry>,
    /// Ground truth per frame (synthetic recordings); `None` inside for "no catheter".
    pub truth: Option<Vec<Option<Configuration>>>,
}

const IMAGE_EXT: [&str; 8] = ["png", "jpg", "jpeg", "bmp", "tif", "tiff", "pgm", "ppm"];

fn list(dir: &Path) -> Result<BTreeMap<String, PathBuf>, std::io::Error> {
    let mut m = BTreeMap::new();
    for e in std::fs::read_dir(dir)? {
        let p = e?.path();
        let ext = p
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        if p.is_file() && IMAGE_EXT.contains(&ext.as_str()) {
            if let Some(stem) = p.file_stem() {
                m.insert(stem.to_string_lossy().to_string(), p);
            }
        }
    }
    Ok(m)
}

impl Recording {
    pub fn open(dir: impl AsRef<Path>) -> Result<Self, RecordingError> {
        let dir = dir.as_ref().to_path_buf();
        let shown = dir.display().to_string();
        let lay = |reason: String| RecordingError::Layout {
            path: shown.clone(),
            reason,
        };
        let left = list(&dir.join("left")).map_err(|e| lay(format!("cannot list left/: {e}")))?;
        let right =
            list(&dir.join("right")).map_err(|e| lay(format!("cannot list right/: {e}")))?;
        // Frame order: sorted names of both sides (a frame missing on one side is kept).
        let mut names: Vec<String> = left.keys().chain(right.keys()).cloned().collect();
        names.sort();
        names.dedup();
        if names.is_empty() {
            return Err(lay("left/ and right/ hold no images".into()));
        }
        let times = read_timestamps(&dir)?;
        let frames = names
            .iter()
            .enumerate()
            .map(|(i, n)| FrameEntry {
                index: i,
                name: n.clone(),
                left: left
                    .get(n)
                    .cloned()
                    .unwrap_or_else(|| dir.join("left").join(format!("{n}.png"))),
                right: right.get(n).cloned(),
                time_s: times.get(&i).copied().unwrap_or(i as f64 / 200.0),
            })
            .collect();
        let truth = read_truth(&dir)?;
        Ok(Recording { dir, frames, truth })
    }

    pub fn rig_path(&self) -> Option<PathBuf> {
        let p = self.dir.join("rig.yaml");
        p.exists().then_some(p)
    }
    pub fn robot_path(&self) -> Option<PathBuf> {
        let p = self.dir.join("robot.yaml");
        p.exists().then_some(p)
    }
}

fn read_timestamps(dir: &Path) -> Result<BTreeMap<usize, f64>, RecordingError> {
    let p = dir.join("timestamps.csv");
    let mut out = BTreeMap::new();
    let Ok(text) = std::fs::read_to_string(&p) else {
        return Ok(out);
    };
    for (ln, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let err = |reason: String| RecordingError::Csv {
            path: dir.display().to_string(),
            file: "timestamps.csv",
            line: ln + 1,
            reason,
        };
        if f.len() < 2 {
            return Err(err("expected frame,time_s".into()));
        }
        let i: usize = f[0]
            .trim()
            .parse()
            .map_err(|e| err(format!("frame: {e}")))?;
        let t: f64 = f[1]
            .trim()
            .parse()
            .map_err(|e| err(format!("time_s: {e}")))?;
        out.insert(i, t);
    }
    Ok(out)
}

fn read_truth(dir: &Path) -> Result<Option<Vec<Option<Configuration>>>, RecordingError> {
    let p = dir.join("truth.csv");
    let Ok(text) = std::fs::read_to_string(&p) else {
        return Ok(None);
    };
    let mut out = Vec::new();
    for (ln, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let err = |reason: String| RecordingError::Csv {
            path: dir.display().to_string(),
            file: "truth.csv",
            line: ln + 1,
            reason,
        };
        if f.len() < 5 {
            return Err(err(
                "expected frame,time_s,theta_deg,phi_deg,length_mm".into()
            ));
        }
        if f[2].is_empty() {
            out.push(None);
            continue;
        }
        let num =
            |i: usize, name: &str| f[i].parse::<f64>().map_err(|e| err(format!("{name}: {e}")));
        out.push(Some(Configuration::from_degrees(
            num(2, "theta_deg")?,
            num(3, "phi_deg")?,
            num(4, "length_mm")?,
        )));
    }
    Ok(Some(out))
}

/// A decoded grey image: bytes, width, height.
pub type Grey = (Vec<u8>, usize, usize);

/// Reads one image as grey, or the status that explains why it cannot be used.
pub fn read_grey(path: Option<&Path>) -> Result<Grey, Status> {
    read_grey_as(path, GreyFrom::Luminance)
}

/// [`read_grey`], the grey image made from the colour one as `how` says.
pub fn read_grey_as(path: Option<&Path>, how: GreyFrom) -> Result<Grey, Status> {
    let Some(path) = path else {
        return Err(Status::MissingImage);
    };
    if !path.exists() {
        return Err(Status::MissingImage);
    }
    let flags = if how.needs_colour() {
        imgcodecs::IMREAD_COLOR
    } else {
        imgcodecs::IMREAD_GRAYSCALE
    };
    let m = imgcodecs::imread(&path.display().to_string(), flags)
        .map_err(|_| Status::UnreadableImage)?;
    grey_from_mat(&m, how).ok_or(Status::UnreadableImage)
}

/// The grey image of a decoded frame (grey or BGR) made as `how` says; a grey frame
/// read by luminance is taken as it is (no conversion, one copy).
pub fn grey_from_mat(m: &Mat, how: GreyFrom) -> Option<Grey> {
    if how == GreyFrom::Luminance && m.channels() == 1 {
        return mat_to_grey(m);
    }
    mat_to_grey(&to_grey(m, how).ok()?)
}

/// Bytes of a grey `Mat` (copied when not continuous).
pub fn mat_to_grey(m: &Mat) -> Option<Grey> {
    if m.empty() || m.channels() != 1 {
        return None;
    }
    let m = if m.is_continuous() {
        m.clone()
    } else {
        m.try_clone().ok()?
    };
    Some((
        m.data_bytes().ok()?.to_vec(),
        m.cols() as usize,
        m.rows() as usize,
    ))
}

/// Reads both images of a frame.
pub fn read_pair(f: &FrameEntry) -> Result<(Grey, Grey), Status> {
    read_pair_as(f, GreyFrom::Luminance)
}

/// [`read_pair`] with the grey images made as `how` says.
pub fn read_pair_as(f: &FrameEntry, how: GreyFrom) -> Result<(Grey, Grey), Status> {
    let l = read_grey_as(Some(&f.left), how)?;
    let r = read_grey_as(f.right.as_deref(), how)?;
    Ok((l, r))
}
