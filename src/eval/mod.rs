//! Evaluation against ground truth: the accuracy statistics shared by `process`, the
//! tests and `tendonscope eval` ([`accuracy`]), the randomised looks and rigs of
//! that benchmark ([`looks`]) and its run: render, register, measure ([`bench`]);
//! the tips' errors along and across the cameras' line of sight ([`sight`]).

mod accuracy;
pub mod bench;
pub mod looks;
pub mod sight;

pub use accuracy::{
    accuracy, read_results_csv, Accuracy, Distribution, EvalError, Measurement, GROSS_DEG,
    GROSS_MM, PHI_FROM_THETA_DEG,
};
