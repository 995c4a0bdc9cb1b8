//! The tube's apparent width, free. Shading moves a tube's edges in or out by a
//! few tenths of a pixel (a limb turned from the light reads inside its outline, a
//! highlight hugging a limb or the shading correction's overshoot outside), and a
//! fit with the tube's fixed radius reads a tube that looks wider as one nearer the
//! cameras: a bend towards them. Across the two views and both sides one offset of
//! every edge outwards is taken out by variable projection, up to what shading can
//! do ([`WIDTH_REACH_PX`]), so the shape's depth comes from the disparity and the
//! outline's course, not from a width the light changed. The offset cannot move a
//! view's outline sideways, so it is no free disparity (which each side's own
//! shift, [`super::shift`], is unless held by a prior).
//!
//! When: asked for ([`super::PipelineOptions::free_width`]; off by default, as
//! through a base registered over clutter it measured mixed, docs/NOTES.md session
//! 32). Where: the frame's last fit, once its ends are placed and its rims are in
//! (and the fits that check it: the mirrored bend, the line of sight), and the base
//! registration's last solve. The ends are looked for along fits with the width
//! held: with it free, an end seen end-on slid along the line of sight while they
//! were chosen (docs/NOTES.md, session 31).

use super::measure::ViewMeasure;
use crate::fit::lsq::huber_weight;
use nalgebra::Vector3;

/// Reweighting passes of the robust mean (the fit's Huber loss, so that an edge
/// pushed by clutter moves the offset as little as it moves the fit).
const MEAN_PASSES: usize = 3;
/// Fewer edges than this keep their residuals as they are: too few to tell a width
/// from the shape.
const MIN_EDGES: usize = 16;
/// The largest offset taken out (px): what shading makes of a tube's edges on
/// average (a limb turned from the light, a highlight at the limb). Where the edges
/// need more the width holds the depth: unbounded, the test suite's other look
/// (edges 0.27 px inside its outline) drifted along the line of sight until they
/// lay 0.8 px inside, 4 → 70 gross errors of 199; at 0.3 / 0.2 / 0.15 px 31 / 9 / 2,
/// and seven tuning seeds 330 / 334 / 328 of 436 (docs/NOTES.md, session 30).
pub const WIDTH_REACH_PX: f64 = 0.15;

/// Each edge residual's index in the image model's order and its change per px of
/// outward offset (the edge's √weight, signed by its side: the residual is a signed
/// distance whose sense flips between the two silhouette lines).
pub struct WidthGroup {
    members: Vec<(usize, f64)>,
}

impl WidthGroup {
    /// The edges of `measures` (each view's edges, then its tip, as the image model
    /// orders them).
    pub fn of(measures: &[ViewMeasure]) -> WidthGroup {
        let mut members = Vec::new();
        let mut at = 0;
        for m in measures {
            for (k, e) in m.edges.iter().enumerate() {
                let outward = if e.side < 0.0 { -1.0 } else { 1.0 };
                members.push((at + k, outward * e.sqrt_weight));
            }
            at += m.edges.len() + usize::from(m.tip.is_some());
        }
        if members.len() < MIN_EDGES {
            members.clear();
        }
        WidthGroup { members }
    }
}

/// Takes the edges' common outward offset out of `residuals` (and, given, out of
/// the Jacobian's rows `jac`, with the robust weights held) and returns it (px).
pub fn remove_width_offset(
    group: &WidthGroup,
    residuals: &mut [f64],
    jac: Option<&mut [Vector3<f64>]>,
) -> f64 {
    if group.members.is_empty() {
        return 0.0;
    }
    // Minimises Σ h (r − s d)², h the Huber weights at the offset so far.
    let mut d = 0.0;
    let mut weights = vec![0.0; group.members.len()];
    for _ in 0..MEAN_PASSES {
        let (mut num, mut den) = (0.0, 0.0);
        for (w, &(i, s)) in weights.iter_mut().zip(&group.members) {
            let Some(r) = residuals.get(i) else { continue };
            *w = huber_weight(r - s * d);
            num += *w * s * r;
            den += *w * s * s;
        }
        if den <= 0.0 {
            return 0.0;
        }
        d = num / den;
    }
    // Beyond what shading does the width is the tube's depth again: the offset
    // stops there and no longer follows the shape.
    let held = d.abs() > WIDTH_REACH_PX;
    d = d.clamp(-WIDTH_REACH_PX, WIDTH_REACH_PX);
    if let Some(jac) = jac.filter(|_| !held) {
        let (mut g, mut den) = (Vector3::zeros(), 0.0);
        for (w, &(i, s)) in weights.iter().zip(&group.members) {
            if let Some(j) = jac.get(i) {
                g += j * (w * s);
                den += w * s * s;
            }
        }
        if den > 0.0 {
            let g = g / den;
            for &(i, s) in &group.members {
                if let Some(j) = jac.get_mut(i) {
                    *j -= g * s;
                }
            }
        }
    }
    for &(i, s) in &group.members {
        if let Some(r) = residuals.get_mut(i) {
            *r -= s * d;
        }
    }
    d
}
