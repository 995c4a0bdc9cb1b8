//! The physics: robot parameters, the paper's load model, slack avoidance, tendon
//! elasticity, the Jacobian, constant-curvature kinematics and the tendon-count design
//! study.
//!
//! Depends on nalgebra only: nothing here knows about cameras, OpenCV or HTTP.
//!
//! Internal units are millimetres, newtons, megapascals (N/mm²) and radians, so that
//! `E·A` comes out in N and `E·I` in N·mm² without conversion factors. Tensions are
//! **positive when a tendon pulls** (the paper's `F_i` is `−T_i`).

mod design;
mod kinematics;
pub mod limits;
mod load;
mod robot;
mod slack;

pub use design::{design_gamma, design_table, DesignRow};
pub use kinematics::{arc_frame, arc_frames, arc_frames_array, arc_point, tip_pose, ArcFrame};
pub use limits::{LimitError, Limits, LimitsFile, TendonLimits};
pub use load::{Configuration, LoadModel, TensionReport};
pub use robot::{Robot, RobotError, TendonMaterial};
pub use slack::{NoSlack, SlackRule};

/// Errors of the load model (robot files have their own [`RobotError`]).
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum ModelError {
    /// The configuration cannot be held in equilibrium by this many tendons.
    #[error("unreachable configuration for n = {tendons}: {reason}")]
    Unreachable { tendons: usize, reason: String },
    /// An input value outside its domain (negative θ, non-finite numbers, …).
    #[error("invalid {field}: {reason}")]
    InvalidInput { field: &'static str, reason: String },
    /// The robot file has no `tendon:` block, which this computation needs.
    #[error(
        "the robot file has no `tendon` block (tendon modulus and diameter), needed for {what}"
    )]
    NoTendonMaterial { what: &'static str },
}
