//! Images and cameras: rig calibration files, camera models, image I/O through
//! OpenCV, chessboard calibration, centrelines, epipolar matching, triangulation.

pub mod calibrate;
pub mod camera;
pub mod centreline;
pub mod colour;
pub(crate) mod cvt;
pub mod image;
pub mod io;
pub mod rig;
pub mod ros_calib;
pub mod stereo;

pub use camera::Camera;
pub use image::{GreyFrame, GreyImage, StereoFrame};
pub use rig::{Pose, Rig, RigError, View};

/// OpenCV's own error, kept as text (its type is not `Clone`/`PartialEq`).
#[derive(Debug, thiserror::Error)]
#[error("OpenCV: {0}")]
pub struct CvError(pub String);

impl From<opencv::Error> for CvError {
    fn from(e: opencv::Error) -> Self {
        CvError(e.to_string())
    }
}
