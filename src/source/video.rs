//! A stereo recording stored as two video files, read with OpenCV's VideoCapture.

use super::FrameError;
use crate::vision::colour::GreyFrom;
use crate::vision::image::StereoFrame;
use crate::vision::io::grey_from_mat;
use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio::{VideoCapture, CAP_ANY, CAP_PROP_FPS, CAP_PROP_FRAME_COUNT};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    #[error("video {path}: {reason}")]
    Open { path: String, reason: String },
    #[error(
        "the videos differ in length: {left} has {left_frames} frames, {right} has {right_frames}"
    )]
    FrameCount {
        left: String,
        left_frames: i64,
        right: String,
        right_frames: i64,
    },
}

/// Two synchronised videos, read frame by frame.
pub struct VideoPair {
    left: VideoCapture,
    right: VideoCapture,
    pub frames: i64,
    pub fps: f64,
    next: i64,
    /// How each decoded (colour) frame becomes grey.
    pub grey_from: GreyFrom,
}

fn open(p: &Path) -> Result<(VideoCapture, i64, f64), VideoError> {
    let shown = p.display().to_string();
    let err = |reason: String| VideoError::Open {
        path: shown.clone(),
        reason,
    };
    if !p.exists() {
        return Err(err("no such file".into()));
    }
    let cap = VideoCapture::from_file(&shown, CAP_ANY).map_err(|e| err(e.to_string()))?;
    if !cap.is_opened().map_err(|e| err(e.to_string()))? {
        return Err(err(
            "OpenCV cannot open it (codec or format not supported)".into()
        ));
    }
    let n = cap
        .get(CAP_PROP_FRAME_COUNT)
        .map_err(|e| err(e.to_string()))? as i64;
    let fps = cap.get(CAP_PROP_FPS).map_err(|e| err(e.to_string()))?;
    Ok((cap, n, if fps > 0.0 { fps } else { 200.0 }))
}

impl VideoPair {
    pub fn open(left: &Path, right: &Path) -> Result<Self, VideoError> {
        let (l, ln, fps) = open(left)?;
        let (r, rn, _) = open(right)?;
        if ln != rn {
            return Err(VideoError::FrameCount {
                left: left.display().to_string(),
                left_frames: ln,
                right: right.display().to_string(),
                right_frames: rn,
            });
        }
        Ok(VideoPair {
            left: l,
            right: r,
            frames: ln,
            fps,
            next: 0,
            grey_from: GreyFrom::Luminance,
        })
    }

    /// The next pair (frame index, time, images or the reason they are missing);
    /// `None` at the end of both videos.
    pub fn next_pair(&mut self) -> Option<(usize, f64, Result<StereoFrame, FrameError>)> {
        let (mut a, mut b) = (Mat::default(), Mat::default());
        let la = self.left.read(&mut a).unwrap_or(false) && !a.empty();
        let lb = self.right.read(&mut b).unwrap_or(false) && !b.empty();
        if !la && !lb {
            return None;
        }
        let i = self.next;
        self.next += 1;
        let how = self.grey_from;
        let grey = |m: &Mat| grey_from_mat(m, how);
        let pair = if !la || !lb {
            Err(FrameError::MissingImage)
        } else {
            grey(&a)
                .zip(grey(&b))
                .map(|(left, right)| StereoFrame { left, right })
                .ok_or(FrameError::UnreadableImage)
        };
        Some((i as usize, i as f64 / self.fps, pair))
    }
}
