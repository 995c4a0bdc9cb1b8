//! # tendonscope
//!
//! Sensorless tendon-tension monitoring for tendon-driven continuum robots
//! (catheters): stereo cameras measure the constant-curvature shape (θ, ϕ, Lc), and
//! the closed-form load model of Dalvand, Nahavandi and Howe (IEEE T-RO 2018) turns it
//! into the tension of every tendon.
//!
//! ## Entry points
//! - [`model`]: robot parameters, tensions, forward statics, slack avoidance,
//!   Jacobian, kinematics, tendon-count design. Depends on nalgebra only.
//! - [`pipeline::Pipeline::process`]: one stereo pair of grey images → one
//!   [`pipeline::Estimate`] (status, shape, SDs, tensions, timings).
//! - [`vision::Rig::load`] / [`vision::calibrate::calibrate_stereo`]: rigs from files
//!   or chessboard photos; [`register::register_base`]: the catheter's base frame.
//! - [`source`]: recordings, videos and live sources of stereo frames.
//! - [`eval::accuracy`]: errors against ground truth, gross-error rate, SD coverage.
//! - [`twin::StereoRenderer`]: synthetic stereo recordings with exact truth.
//! - [`server::serve`]: the HTTP/WebSocket service. Layers: `ARCHITECTURE.md`.
//!
//! ## Conventions
//! - Base frame: origin at the centre of the base section, `z` along the rest axis
//!   towards the tip, `x` towards tendon 1, `y = z × x`. Cameras use OpenCV's frame
//!   (x right, y down, z forward).
//! - Units: millimetres, newtons, MPa, radians inside; user-facing names carry the
//!   unit (`theta_deg`, `length_mm`, `tension_n`).
//! - Tensions are positive when a tendon pulls; a configuration that needs a push is
//!   reported as slack, never clamped.

pub mod eval;
pub mod export;
pub mod fit;
pub mod model;
pub mod monitor;
pub mod pipeline;
pub mod register;
pub mod server;
pub mod source;
pub mod twin;
pub mod vision;
