//! Where frames come from: recording folders, two-video recordings, live sources
//! (replayed recordings, the twin, cameras). A source reports its own
//! [`FrameError`]; the pipeline's [`Status`] takes it in as the frame's status.

pub mod bag;
pub mod live;
pub mod recording;
pub mod video;

use crate::pipeline::Status;
use crate::vision::io::ImageError;

/// Why a source has no usable stereo pair for a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("an image of the pair is missing")]
    MissingImage,
    #[error("an image of the pair cannot be decoded")]
    UnreadableImage,
    /// Larger than the rig's images (refused before decoding).
    #[error("an image of the pair is larger than the rig's")]
    TooLarge,
}

impl From<ImageError> for FrameError {
    fn from(e: ImageError) -> Self {
        match e {
            ImageError::Missing => FrameError::MissingImage,
            ImageError::TooLarge { .. } => FrameError::TooLarge,
            _ => FrameError::UnreadableImage,
        }
    }
}

impl From<FrameError> for Status {
    fn from(e: FrameError) -> Self {
        match e {
            FrameError::MissingImage => Status::MissingImage,
            FrameError::UnreadableImage => Status::UnreadableImage,
            FrameError::TooLarge => Status::SizeMismatch,
        }
    }
}
