//! What the fit measures in one view: the traced tube edges, weighted by their
//! sharpness, and the end of the tube.

use crate::vision::centreline::Centreline;
use nalgebra::Vector2;

/// Centre points this close to the tip edge (in tube widths) see the end face, not
/// the body, and are left out of the fit.
const TIP_EXCLUSION_WIDTHS: f64 = 0.7;
/// Width outliers: neighbours on either side, and the departure (px, or fraction).
const ODD_WIDTH_WINDOW: usize = 12;
const ODD_WIDTH_PX: f64 = 0.7;
const ODD_WIDTH_FRACTION: f64 = 0.03;
/// Edge weights are (gradient / G)², G the 90th-percentile gradient of the view: an
/// edge's localisation error grows as its gradient falls, and the dim limb of a
/// side-lit tube is also the one that a shading ramp biases. Floor keeps it counted.
pub const EDGE_WEIGHT_FLOOR: f64 = 0.02;

/// One tube edge as the fit uses it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WeightedEdge {
    pub px: Vector2<f64>,
    /// Which silhouette line it belongs to: the sign of `along × (edge − centre)`.
    pub side: f64,
    /// √ of its weight, (gradient / G) clamped to [√floor, 1].
    pub sqrt_weight: f64,
}

/// One view's measurements for the fit: weighted tube edges and the tip edge.
#[derive(Debug, Clone)]
pub struct ViewMeasure {
    pub(crate) edges: Vec<WeightedEdge>,
    pub(crate) tip: Option<Vector2<f64>>,
    /// The tip measured is the near rim of an end face seen from its front (the
    /// body–face boundary), not the far rim where the outline ends.
    pub(crate) tip_near: bool,
    /// √ of the tip's weight relative to a sharp one's: (end gradient / G)² as for
    /// the edges — a dim end barely above the background is found where noise puts
    /// it, and in views that see the tip end-on such a misreading becomes depth.
    pub(crate) tip_sw: f64,
    /// The tube's grey just before the tip stands less than
    /// [`super::covariance::FAINT_END_SIGMAS`] noise σ above the ground's past it:
    /// the tube may go on unseen up to the rim's reach, which the tip's bias
    /// allowance then adds ([`super::covariance::FAINT_END_FACE_SHARE`]).
    pub(crate) tip_faint: bool,
    /// G: the view's 90th-percentile edge gradient (grey/px).
    pub(crate) g90: f64,
    /// Edges on the outline of the end face's rim, where the face is seen open
    /// enough for its outline to place the end across the axis as well as along it
    /// (see [`super::rim`]). Empty until a fit has placed the end.
    pub(crate) rim: Vec<RimEdge>,
}

/// One edge of the end face's rim as the fit uses it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RimEdge {
    pub px: Vector2<f64>,
    /// The outline's outward normal where it was probed (unit).
    pub outward: Vector2<f64>,
    /// √ of its weight, as an edge's ([`edge_sqrt_weight`]).
    pub sqrt_weight: f64,
}

impl ViewMeasure {
    /// Forgets this view's tip: the other view decides the length alone.
    pub(crate) fn drop_tip(&mut self) {
        self.tip = None;
        self.tip_near = false;
        self.tip_sw = 1.0;
        self.tip_faint = false;
        self.rim.clear();
    }

    /// This view's edges alone, without its tip.
    pub(crate) fn edges_only(&self) -> ViewMeasure {
        ViewMeasure {
            edges: self.edges.clone(),
            tip: None,
            tip_near: false,
            tip_sw: 1.0,
            tip_faint: false,
            g90: self.g90,
            rim: Vec::new(),
        }
    }

    /// The other view in a one-view diagnosis: nothing measured.
    pub(crate) fn nothing(&self) -> ViewMeasure {
        ViewMeasure {
            edges: Vec::new(),
            ..self.edges_only()
        }
    }
}

/// The fit's inputs from both traced centrelines.
pub fn measure(lines: &[Centreline]) -> Vec<ViewMeasure> {
    lines
        .iter()
        .map(|c| {
            let mut g: Vec<f64> = c
                .edges
                .iter()
                .flat_map(|e| [e[0].gradient, e[1].gradient])
                .filter(|g| *g > 0.0)
                .collect();
            let k90 = (g.len() as f64 * 0.9) as usize;
            let g90 = if k90 < g.len() {
                *g.select_nth_unstable_by(k90, f64::total_cmp).1
            } else {
                1.0
            }
            .max(1e-9);
            ViewMeasure {
                edges: view_edges(c, g90, c.tip, false),
                tip: c.tip,
                tip_near: false,
                tip_sw: 1.0,
                tip_faint: false,
                g90,
                rim: Vec::new(),
            }
        })
        .collect()
}

/// A view's weighted edges for the fit: of the stations up to the end `tip` (the
/// one nearest it, among the one-edge stations traced beyond the last paired one
/// too when `beyond`: a trace can run on along clutter continuing the tube past
/// its end, or along the tube where a limb is lost) and not within
/// [`TIP_EXCLUSION_WIDTHS`] of it (the end's outline is not the body's
/// silhouette), without stations of odd width.
pub fn view_edges(
    c: &Centreline,
    g90: f64,
    tip: Option<Vector2<f64>>,
    beyond: bool,
) -> Vec<WeightedEdge> {
    let extra = if beyond { c.beyond.len() } else { 0 };
    // The stations: the traced ones, then (with `beyond`) those kept aside.
    let stations = || {
        c.points
            .iter()
            .zip(&c.edges)
            .chain(c.beyond.iter().take(extra).map(|b| (&b.centre, &b.edges)))
    };
    let widths: Vec<f64> = c
        .widths_px
        .iter()
        .copied()
        .chain(c.beyond.iter().take(extra).map(|b| b.width_px))
        .collect();
    let w = c.widths_px.iter().rev().take(5).sum::<f64>() / c.widths_px.len().min(5) as f64;
    let last = tip
        .and_then(|t| {
            stations()
                .enumerate()
                .min_by(|a, b| (a.1 .0 - t).norm().total_cmp(&(b.1 .0 - t).norm()))
                .map(|(k, _)| k)
        })
        .unwrap_or(usize::MAX);
    let odd = odd_width_stations(&widths);
    stations()
        .zip(&odd)
        .enumerate()
        .filter(|(k, ((p, _), odd))| {
            !**odd && *k <= last && tip.is_none_or(|t| (*p - t).norm() > TIP_EXCLUSION_WIDTHS * w)
        })
        .flat_map(|(_, ((_, e), _))| {
            e.iter()
                .filter(|x| x.gradient > 0.0)
                .map(|x| WeightedEdge {
                    px: x.px,
                    side: x.side,
                    sqrt_weight: edge_sqrt_weight(x.gradient, g90),
                })
                .collect::<Vec<_>>()
        })
        .collect()
}

/// √ weight of an edge (or end) of gradient `g` in a view whose sharp edges have `g90`.
pub fn edge_sqrt_weight(g: f64, g90: f64) -> f64 {
    (g / g90).powi(2).clamp(EDGE_WEIGHT_FLOOR, 1.0).sqrt()
}

/// Stations whose width departs from the running median of their neighbours' (a
/// tube's width changes slowly): clutter touching the tube, or a limb lost against a
/// background as bright as itself, put one of their edges elsewhere.
fn odd_width_stations(widths: &[f64]) -> Vec<bool> {
    let n = widths.len();
    let mut window: Vec<f64> = Vec::with_capacity(2 * ODD_WIDTH_WINDOW + 1);
    (0..n)
        .map(|i| {
            window.clear();
            window.extend_from_slice(
                &widths[i.saturating_sub(ODD_WIDTH_WINDOW)..(i + ODD_WIDTH_WINDOW + 1).min(n)],
            );
            let mid = window.len() / 2;
            let med = *window.select_nth_unstable_by(mid, f64::total_cmp).1;
            (widths[i] - med).abs() > ODD_WIDTH_PX.max(ODD_WIDTH_FRACTION * med)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_width_outlier_is_flagged_and_a_slow_drift_is_not() {
        let mut w: Vec<f64> = (0..40).map(|i| 40.0 + 0.05 * i as f64).collect();
        w[17] += 3.0;
        let odd = odd_width_stations(&w);
        assert!(odd[17]);
        assert_eq!(odd.iter().filter(|o| **o).count(), 1);
    }

    #[test]
    fn edge_weights_fall_with_the_square_of_the_gradient_down_to_a_floor() {
        assert_eq!(edge_sqrt_weight(40.0, 40.0), 1.0);
        assert_eq!(edge_sqrt_weight(80.0, 40.0), 1.0);
        assert!((edge_sqrt_weight(20.0, 40.0) - 0.5).abs() < 1e-15);
        assert!((edge_sqrt_weight(0.1, 40.0) - EDGE_WEIGHT_FLOOR.sqrt()).abs() < 1e-15);
    }
}
