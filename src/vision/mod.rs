//! The only place that touches OpenCV: rig calibration files, camera models,
//! image I/O, chessboard calibration, segmentation, centrelines, triangulation.

pub mod calibrate;
pub mod camera;
pub mod centreline;
pub mod colour;
pub mod cvt;
pub mod rig;
pub mod stereo;

pub use camera::Camera;
pub use rig::{Rig, RigError};

/// OpenCV's own error, kept as text (its type is not `Clone`/`PartialEq`).
#[derive(Debug, thiserror::Error)]
#[error("OpenCV: {0}")]
pub struct CvError(pub String);

impl From<opencv::Error> for CvError {
    fn from(e: opencv::Error) -> Self {
        CvError(e.to_string())
    }
}
