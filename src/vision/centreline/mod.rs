//! An ordered, sub-pixel centreline of a tube in one image, traced from the projected
//! base point: perpendicular intensity profiles ([`profile`]), edges at the gradient
//! extrema moved to the outline and corrected for shading ([`edge`]), centre =
//! midpoint of the two edges, so that a one-sided light shifts neither the centre
//! nor the width the way a threshold would ([`trace`]). The tip is found as its own
//! edge along the axis, the end face ([`end`]), not as a skeleton end; where the
//! face shows a level of its own, its rims from a model of the end ([`face`]).

mod edge;
mod end;
mod face;
mod noise;
mod probe;
mod profile;
mod trace;

pub use edge::MIN_EDGE_GRADIENT;
pub use end::{
    end_bulge_px, end_candidates, end_gradient, end_step_sigmas, face_levels, find_end, EndSearch,
    FaceLevels,
};
pub use face::{face_steps, FaceSteps};
pub use noise::{gradient_noise, min_edge_gradient};
pub use probe::{
    probe_edge, probe_section, section_contrast, PredictedSection, ProbedEdge, ProbedSection,
    SectionContrast,
};
pub use profile::{GreyView, Polarity, Reading, TubeEnd};
pub use trace::trace;

use nalgebra::Vector2;

/// One measured tube edge: where, how sharp, and on which side of the axis
/// (`side` = sign of `along × (edge − centre)`).
#[derive(Debug, Clone, Copy)]
pub struct Edge {
    pub px: Vector2<f64>,
    /// Gradient magnitude at the edge (grey levels per px): its localisation weight;
    /// 0 for an edge not found (a one-edge station), whose position is a guess.
    pub gradient: f64,
    pub side: f64,
}

/// A one-edge station traced past the last station with both edges: clutter
/// continuing the tube, or the tube itself where one limb is lost against its
/// background.
#[derive(Debug, Clone)]
pub struct BeyondStation {
    pub centre: Vector2<f64>,
    /// Both edges, the lost one with gradient 0.
    pub edges: [Edge; 2],
    pub width_px: f64,
}

#[derive(Debug, Clone)]
pub struct Centreline {
    /// Centre points from base to tip (px, distorted image coordinates).
    pub points: Vec<Vector2<f64>>,
    pub widths_px: Vec<f64>,
    /// Both tube edges at every station (same order as `points`).
    pub edges: Vec<[Edge; 2]>,
    /// One-edge stations traced past the last station with both edges.
    pub beyond: Vec<BeyondStation>,
    /// The end found past those stations, if any: a candidate the two views decide.
    pub tip_beyond: Option<Vector2<f64>>,
    /// The end-face edge on the axis, if seen.
    pub tip: Option<Vector2<f64>>,
    /// The trace ran into the image border before the tip.
    pub left_image: bool,
    /// Background grey level beside the tube near its end.
    pub background_grey: f64,
    /// Tube width near its end (px).
    pub width_px: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TraceFailure {
    /// No tube edges where the catheter leaves its mount.
    NoCatheter,
    /// The start point is outside the image.
    BaseNotInView,
}
