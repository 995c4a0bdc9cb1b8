//! Results written for other tools: MCAP for robotics viewers, annotated images.

pub mod mcap;
pub mod overlay;

pub use self::mcap::{ExportError, McapExport};
