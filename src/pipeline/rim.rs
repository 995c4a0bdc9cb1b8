//! The end face's rim as edges. Where a bend turns the end towards the cameras the
//! tube is foreshortened there, and sliding the end along the fitted circle moves
//! it mostly along the line of sight: its projection moves along the axis by a
//! small fraction of a pixel per millimetre, so the tip's position along the axis
//! hardly fixes the length. The face's outline does: its half ahead of the centre
//! is the silhouette's end, and where the face is seen open it places the end
//! across the axis too, in both views — the disparity, which is the depth.

use super::measure::{edge_sqrt_weight, RimEdge, ViewMeasure};
use super::Pipeline;
use crate::model::Configuration;
use crate::vision::centreline::{probe_edge, GreyView};
use crate::vision::rig::View;
use nalgebra::Vector2;

/// The face counts as open where its outline reaches this share of the rim's
/// radius (px) ahead of its centre (a face turned 17° or more from side-on): less
/// open, the outline's end is a short arc the tip already gives. At 0.3 / 0.5 / 0.7
/// tuning seeds 601 and 607 keep 87+76 / 88+77 / 92+79 gross errors (without rims
/// 107+97).
const MIN_OPEN_SHARE: f64 = 0.3;
/// An edge counts within this distance (px) of its predicted place, across the
/// outline: the fit that places the rim is within a pixel of it (2.5 px: as good).
const RIM_TOL_PX: f64 = 1.5;
/// A view's rim counts with at least this many edges found.
const MIN_RIM_EDGES: usize = 4;

impl Pipeline {
    /// `measures` with each view's rim edges at configuration `q`: the edges of the
    /// rim's half ahead of the face's centre (the outline's end, from whichever side
    /// the face is seen), where a view sees its face open. Only where both views'
    /// ends entered the fit: the rims' worth is their disparity, and one view's rim
    /// alone adds its size, which its shading biases (seed 607 look 7 frame 33: a
    /// 10 mm error at 1.3 mm SD). `None` where no view's rim counts, or the robot's
    /// end is capped (a cap's outline is no rim).
    pub(super) fn with_rims(
        &self,
        views: &[GreyView; 2],
        q: &Configuration,
        measures: &[ViewMeasure],
    ) -> Option<Vec<ViewMeasure>> {
        if self.model.robot().tip_cap_mm.is_some() {
            return None;
        }
        if measures.iter().filter(|m| m.tip.is_some()).count() < 2 {
            return None;
        }
        let poses = self.poses()?;
        let mut rims: [Vec<RimEdge>; 2] = Default::default();
        for ((view, m), rim_edges) in View::BOTH.into_iter().zip(measures).zip(rims.iter_mut()) {
            let k = view.index();
            let (Some(rim), Some(tip)) = (
                self.rim_outline(q, view, &poses[k]),
                self.tip_geometry(q, view, &poses[k]),
            ) else {
                continue;
            };
            let ring = &rim.points[..rim.points.len() - 1];
            let n = ring.len();
            let radius = ring
                .iter()
                .map(|p| (p - rim.centre_px).norm())
                .fold(0.0, f64::max);
            let ahead = ring
                .iter()
                .map(|p| (p - rim.centre_px).dot(&tip.along))
                .fold(0.0, f64::max);
            if !(ahead >= MIN_OPEN_SHARE * radius) {
                continue;
            }
            let mut found = Vec::new();
            for j in 0..n {
                let v = ring[j] - rim.centre_px;
                if v.dot(&tip.along) < 0.0 {
                    continue;
                }
                let t = ring[(j + 1) % n] - ring[(j + n - 1) % n];
                let Some(mut normal) = Vector2::new(-t.y, t.x).try_normalize(1e-9) else {
                    continue;
                };
                if normal.dot(&v) < 0.0 {
                    normal = -normal;
                }
                if let Some(e) = probe_edge(&views[k], ring[j], normal, RIM_TOL_PX) {
                    found.push(RimEdge {
                        px: e.px,
                        outward: normal,
                        sqrt_weight: edge_sqrt_weight(e.gradient, m.g90),
                    });
                }
            }
            if found.len() >= MIN_RIM_EDGES {
                *rim_edges = found;
            }
        }
        if rims.iter().all(Vec::is_empty) {
            return None;
        }
        let mut out = measures.to_vec();
        for (m, rim) in out.iter_mut().zip(rims) {
            m.rim = rim;
        }
        Some(out)
    }
}
