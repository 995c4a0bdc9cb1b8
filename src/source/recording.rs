//! A stereo recording folder (INTERFACES.md): `left/`, `right/` with the same names,
//! optional `timestamps.csv`, `truth.csv`, `rig.yaml`, `robot.yaml`.

use super::FrameError;
use crate::model::Configuration;
use crate::vision::colour::GreyFrom;
use crate::vision::image::StereoFrame;
use crate::vision::io::{read_grey, read_grey_within};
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

/// Reads a recording's CSV `file` (header row first) as rows of `T`, or `None`
/// where the file is absent. A bad row names its line and its column.
fn read_csv<T: serde::de::DeserializeOwned>(
    dir: &Path,
    file: &'static str,
) -> Result<Option<Vec<T>>, RecordingError> {
    let Ok(text) = std::fs::read_to_string(dir.join(file)) else {
        return Ok(None);
    };
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let names: Vec<String> = reader
        .headers()
        .map(|h| h.iter().map(str::to_string).collect())
        .unwrap_or_default();
    let mut rows = Vec::new();
    for (k, row) in reader.deserialize::<T>().enumerate() {
        rows.push(row.map_err(|e| {
            let column = match e.kind() {
                csv::ErrorKind::Deserialize { err, .. } => err
                    .field()
                    .and_then(|i| names.get(i as usize))
                    .map(|n| format!("{n}: "))
                    .unwrap_or_default(),
                _ => String::new(),
            };
            let reason = match e.kind() {
                csv::ErrorKind::Deserialize { err, .. } => err.kind().to_string(),
                other => format!("{other:?}"),
            };
            RecordingError::Csv {
                path: dir.display().to_string(),
                file,
                line: e.position().map_or(k + 2, |p| p.line() as usize),
                reason: format!("{column}{reason}"),
            }
        })?);
    }
    Ok(Some(rows))
}

#[derive(serde::Deserialize)]
struct TimestampRow {
    frame: usize,
    time_s: f64,
}

/// A `truth.csv` row: the shape is empty for a frame without a catheter.
#[derive(serde::Deserialize)]
struct TruthRow {
    #[allow(dead_code)]
    frame: usize,
    #[allow(dead_code)]
    time_s: f64,
    theta_deg: Option<f64>,
    phi_deg: Option<f64>,
    length_mm: Option<f64>,
}

fn read_timestamps(dir: &Path) -> Result<BTreeMap<usize, f64>, RecordingError> {
    let rows: Vec<TimestampRow> = read_csv(dir, "timestamps.csv")?.unwrap_or_default();
    Ok(rows.into_iter().map(|r| (r.frame, r.time_s)).collect())
}

fn read_truth(dir: &Path) -> Result<Option<Vec<Option<Configuration>>>, RecordingError> {
    let Some(rows) = read_csv::<TruthRow>(dir, "truth.csv")? else {
        return Ok(None);
    };
    let mut out = Vec::with_capacity(rows.len());
    for (k, r) in rows.into_iter().enumerate() {
        out.push(match (r.theta_deg, r.phi_deg, r.length_mm) {
            (None, _, _) => None,
            (Some(th), Some(ph), Some(l)) => Some(Configuration::from_degrees(th, ph, l)),
            _ => {
                return Err(RecordingError::Csv {
                    path: dir.display().to_string(),
                    file: "truth.csv",
                    line: k + 2,
                    reason: "a frame with theta_deg needs phi_deg and length_mm".into(),
                })
            }
        });
    }
    Ok(Some(out))
}

/// Reads both images of a frame.
pub fn read_pair(f: &FrameEntry) -> Result<StereoFrame, FrameError> {
    read_pair_as(f, GreyFrom::Luminance)
}

/// [`read_pair`] with the grey images made as `how` says.
pub fn read_pair_as(f: &FrameEntry, how: GreyFrom) -> Result<StereoFrame, FrameError> {
    let left = read_grey(&f.left, how)?;
    let right = read_grey(f.right.as_deref().ok_or(FrameError::MissingImage)?, how)?;
    Ok(StereoFrame { left, right })
}

/// [`read_pair_as`] refusing, before decoding, images larger than `max` (w, h):
/// that frame's status is then `size_mismatch` (a small file can decode to GBs).
pub fn read_pair_within(
    f: &FrameEntry,
    how: GreyFrom,
    max: (u32, u32),
) -> Result<StereoFrame, FrameError> {
    let left = read_grey_within(&f.left, how, max.0, max.1)?;
    let right = f.right.as_deref().ok_or(FrameError::MissingImage)?;
    let right = read_grey_within(right, how, max.0, max.1)?;
    Ok(StereoFrame { left, right })
}

/// Reads the first `max_frames` readable pairs of a recording (a frame that cannot
/// be read is skipped: a caller that needs every frame reads them itself).
pub fn read_pairs(rec: &Recording, max_frames: usize) -> Vec<StereoFrame> {
    read_pairs_as(rec, max_frames, GreyFrom::Luminance)
}

/// As [`read_pairs`], each image made grey as `how` says.
pub fn read_pairs_as(rec: &Recording, max_frames: usize, how: GreyFrom) -> Vec<StereoFrame> {
    rec.frames
        .iter()
        .take(max_frames)
        .filter_map(|f| read_pair_as(f, how).ok())
        .collect()
}
