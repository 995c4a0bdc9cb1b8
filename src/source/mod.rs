//! Where frames come from: recorded folders (and, in the service, the live twin).

pub mod live;
pub mod recording;
pub mod video;
