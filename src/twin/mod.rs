//! The digital twin: renders stereo recordings of the catheter (and chessboards) for a
//! given rig and robot, with exact ground truth. Geometry is ray-cast per pixel through
//! the rig's own lens model, so edges land where the geometry says to a small fraction
//! of a pixel; the look (light, background, noise, blur) varies by option and seed so
//! nothing downstream can rely on one look.

mod appearance;
mod chessboard;
mod raytrace;
pub mod recording;
mod render;
pub mod rigs;
pub mod trajectory;

pub use appearance::{Appearance, Background, ColourScene};
pub use chessboard::{board_poses, render_chessboard_pair, ChessboardSpec, ChessboardView};
pub use render::{render_pair, ColourRenderer, PairRenderer, RenderError, StereoRenderer};
pub use rigs::RigSpec;
