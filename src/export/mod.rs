//! Results written for other tools: the channels robotics viewers read (to an MCAP
//! file, or live through the server), annotated images.

pub mod foxglove;
pub mod mcap;
pub mod overlay;

pub use self::mcap::{ExportError, McapExport};
