//! Frame sources for the live service: a recording replayed at its recorded timing
//! (looping), the synthetic twin rendering a trajectory on the fly, and live cameras
//! through OpenCV's VideoCapture (two devices, or one side-by-side device).

use super::recording::{read_pair_as, Recording};
use super::FrameError;
use crate::model::Robot;
use crate::twin::trajectory::Frame;
use crate::twin::{Appearance, StereoRenderer};
use crate::vision::colour::GreyFrom;
use crate::vision::image::StereoFrame;
use crate::vision::io::grey_from_mat;
use crate::vision::Rig;
use opencv::core::{Mat, Rect};
use opencv::prelude::*;
use opencv::videoio::{VideoCapture, CAP_ANY};
use std::sync::Arc;

/// One stereo frame from a source.
pub struct SourceFrame {
    /// Recording time of the frame (s); for paced sources the worker waits for it.
    pub time_s: f64,
    /// Shared, so a replayed frame is not copied for every lap.
    pub pair: Result<Arc<StereoFrame>, FrameError>,
}

#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("{0}")]
    Recording(#[from] super::recording::RecordingError),
    #[error("camera {device}: {reason}")]
    Camera { device: String, reason: String },
    #[error("synthetic source: {0}")]
    Synthetic(String),
}

pub enum Source {
    /// Frames decoded once into memory, replayed at their timestamps.
    Replay {
        frames: Vec<(f64, Result<Arc<StereoFrame>, FrameError>)>,
        period_s: f64,
        next: usize,
        lap: u64,
        looping: bool,
    },
    /// The twin rendering a trajectory as it goes (as fast as rendering allows).
    Synthetic {
        renderer: Box<StereoRenderer>,
        trajectory: Vec<Frame>,
        next: usize,
        lap: u64,
        period_s: f64,
    },
    /// Two cameras, or one side-by-side camera split in halves.
    Cameras {
        left: VideoCapture,
        right: Option<VideoCapture>,
        start: std::time::Instant,
        grey_from: GreyFrom,
    },
}

fn open_camera(device: &str) -> Result<VideoCapture, SourceError> {
    let err = |reason: String| SourceError::Camera {
        device: device.to_string(),
        reason,
    };
    let cap = match device.parse::<i32>() {
        Ok(i) => VideoCapture::new(i, CAP_ANY),
        Err(_) => VideoCapture::from_file(device, CAP_ANY),
    }
    .map_err(|e| err(e.to_string()))?;
    if !cap.is_opened().map_err(|e| err(e.to_string()))? {
        return Err(err(
            "cannot be opened (missing, busy, or no permission)".into()
        ));
    }
    Ok(cap)
}

impl Source {
    /// Decodes a recording into memory for replay.
    pub fn replay(rec: &Recording, looping: bool) -> Self {
        Self::replay_as(rec, looping, GreyFrom::Luminance)
    }

    /// [`Self::replay`], the grey images made as `how` says.
    pub fn replay_as(rec: &Recording, looping: bool, how: GreyFrom) -> Self {
        let frames: Vec<_> = rec
            .frames
            .iter()
            .map(|f| (f.time_s, read_pair_as(f, how).map(Arc::new)))
            .collect();
        Self::replay_frames(frames, looping)
    }

    /// Frames already decoded (a bag's), replayed at their times.
    pub fn replay_frames(
        frames: Vec<(f64, Result<Arc<StereoFrame>, FrameError>)>,
        looping: bool,
    ) -> Self {
        let dt = if frames.len() > 1 {
            (frames[frames.len() - 1].0 - frames[0].0) / (frames.len() - 1) as f64
        } else {
            0.005
        };
        let period_s = frames.last().map(|f| f.0).unwrap_or(0.0) + dt;
        Source::Replay {
            frames,
            period_s,
            next: 0,
            lap: 0,
            looping,
        }
    }

    pub fn synthetic(
        rig: &Rig,
        robot: &Robot,
        look: &Appearance,
        trajectory: Vec<Frame>,
        rate_hz: f64,
    ) -> Result<Self, SourceError> {
        if trajectory.is_empty() {
            return Err(SourceError::Synthetic("empty trajectory".into()));
        }
        let renderer = StereoRenderer::new(rig, robot, look)
            .map_err(|e| SourceError::Synthetic(e.to_string()))?;
        let period_s = trajectory.len() as f64 / rate_hz;
        Ok(Source::Synthetic {
            renderer: Box::new(renderer),
            trajectory,
            next: 0,
            lap: 0,
            period_s,
        })
    }

    /// `left` and `right` are device indices or paths/URLs; `right = None` means one
    /// side-by-side device whose left half is the left view.
    pub fn cameras(left: &str, right: Option<&str>, how: GreyFrom) -> Result<Self, SourceError> {
        let l = open_camera(left)?;
        let r = right.map(open_camera).transpose()?;
        Ok(Source::Cameras {
            left: l,
            right: r,
            start: std::time::Instant::now(),
            grey_from: how,
        })
    }

    /// Whether the worker should wait for each frame's time (recordings), or take
    /// frames as they come (cameras block on their own clock; the twin renders).
    pub fn paced(&self) -> bool {
        matches!(self, Source::Replay { .. })
    }

    /// The next frame, or `None` at the end of a non-looping source.
    pub fn next_frame(&mut self) -> Option<SourceFrame> {
        match self {
            Source::Replay {
                frames,
                period_s,
                next,
                lap,
                looping,
            } => {
                if *next >= frames.len() {
                    if !*looping || frames.is_empty() {
                        return None;
                    }
                    *next = 0;
                    *lap += 1;
                }
                let (t, pair) = &frames[*next];
                *next += 1;
                Some(SourceFrame {
                    time_s: *t + *lap as f64 * *period_s,
                    pair: pair.clone(),
                })
            }
            Source::Synthetic {
                renderer,
                trajectory,
                next,
                lap,
                period_s,
            } => {
                if *next >= trajectory.len() {
                    *next = 0;
                    *lap += 1;
                }
                let (t, q) = trajectory[*next];
                *next += 1;
                let pair = renderer
                    .render(q.as_ref(), *next as u64 + *lap * trajectory.len() as u64)
                    .ok()
                    .and_then(|[a, b]| grey_pair(&a, &b, GreyFrom::Luminance))
                    .ok_or(FrameError::UnreadableImage);
                Some(SourceFrame {
                    time_s: t + *lap as f64 * *period_s,
                    pair: pair.map(Arc::new),
                })
            }
            Source::Cameras {
                left,
                right,
                start,
                grey_from,
            } => Some(camera_frame(left, right.as_mut(), start, *grey_from)),
        }
    }
}

/// Both grey images of a decoded pair, or `None` when either cannot be made.
fn grey_pair(a: &Mat, b: &Mat, how: GreyFrom) -> Option<StereoFrame> {
    Some(StereoFrame {
        left: grey_from_mat(a, how)?,
        right: grey_from_mat(b, how)?,
    })
}

/// One frame from two cameras, or from one side-by-side camera split in halves.
fn camera_frame(
    left: &mut VideoCapture,
    right: Option<&mut VideoCapture>,
    start: &std::time::Instant,
    how: GreyFrom,
) -> SourceFrame {
    let mut a = Mat::default();
    let ok = left.read(&mut a).unwrap_or(false);
    let time_s = start.elapsed().as_secs_f64();
    if !ok || a.empty() {
        return SourceFrame {
            time_s,
            pair: Err(FrameError::UnreadableImage),
        };
    }
    let pair = match right {
        Some(r) => {
            let mut b = Mat::default();
            if !r.read(&mut b).unwrap_or(false) || b.empty() {
                Err(FrameError::MissingImage)
            } else {
                grey_pair(&a, &b, how).ok_or(FrameError::UnreadableImage)
            }
        }
        None => {
            let w = a.cols() / 2;
            let halves = Mat::roi(&a, Rect::new(0, 0, w, a.rows())).and_then(|l| {
                Ok((
                    l.try_clone()?,
                    Mat::roi(&a, Rect::new(w, 0, w, a.rows()))?.try_clone()?,
                ))
            });
            match halves {
                Ok((l, r)) => grey_pair(&l, &r, how).ok_or(FrameError::UnreadableImage),
                Err(_) => Err(FrameError::UnreadableImage),
            }
        }
    };
    SourceFrame {
        time_s,
        pair: pair.map(Arc::new),
    }
}
