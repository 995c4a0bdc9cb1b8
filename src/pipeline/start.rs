//! Where the refinement starts: the arc through the triangulated centreline, unless
//! a coarse grid of bends fits the images better.

use super::image_model::to_params;
use super::measure::ViewMeasure;
use super::Pipeline;
use crate::fit::lsq::huber_cost;
use crate::fit::{fit_arc, ArcFit};
use crate::model::{Configuration, SlackRule};
use crate::vision::centreline::Centreline;
use crate::vision::rig::{PoseExt, View};
use crate::vision::stereo::{match_epipolar, normalise, triangulate};
use nalgebra::Vector3;

/// Starting bends tried besides the triangulated arc (cost evaluated, best refined).
const START_THETAS_DEG: [f64; 3] = [5.0, 35.0, 70.0];
const START_PHIS: usize = 6;
/// A triangulated start whose mean robust cost is below that of a residual this large
/// (px) is used directly.
const GOOD_START_PX: f64 = 1.5;

/// The triangulated centreline in the base frame and the arc fitted to it.
pub struct Triangulated {
    pub points: Vec<Vector3<f64>>,
    pub arc: Option<ArcFit>,
}

impl Pipeline {
    /// Correspondences along the two curves by the epipolar geometry, triangulated,
    /// in the base frame, and the closed-form arc through them.
    pub(super) fn triangulate_centreline(&self, lines: &[Centreline]) -> Option<Triangulated> {
        let base_from_left = self.rig.cam_from_base(View::Left).ok()?.inverse();
        let nl = normalise(&self.rig, View::Left, &lines[0].points);
        let nr = normalise(&self.rig, View::Right, &lines[1].points);
        let pairs = match_epipolar(&self.rig, &nl, &nr);
        let points: Vec<Vector3<f64>> = triangulate(&self.rig, &pairs)
            .unwrap_or_default()
            .iter()
            .map(|p| base_from_left.apply(p))
            .collect();
        let arc = fit_arc(&points, None);
        Some(Triangulated { points, arc })
    }

    /// The starting point of the refinement: the triangulated arc if it is plausible,
    /// and a coarse grid of bends at the no-slack length; the one with the lowest
    /// robust image cost wins. A wrong start (a bad triangulation where the curve runs
    /// along the epipolar lines) would otherwise end in a confident wrong minimum.
    pub(super) fn best_start(
        &self,
        triangulated: Option<Configuration>,
        measures: &[ViewMeasure],
    ) -> Configuration {
        let l0 = self.model.robot().length_mm;
        let mut r = Vec::new();
        let cost_of = |q: &Configuration, r: &mut Vec<f64>| -> Option<f64> {
            self.residuals(&to_params(q), measures, r)
                .then(|| r.iter().map(|v| huber_cost(*v)).sum::<f64>() / r.len().max(1) as f64)
        };
        // A plausible triangulated arc that already fits the images is start enough.
        let tri = triangulated.filter(|q| self.plausible(q));
        if let Some(q) = tri {
            if cost_of(&q, &mut r).is_some_and(|c| c < huber_cost(GOOD_START_PX)) {
                return q;
            }
        }
        let mut cands: Vec<Configuration> = tri.into_iter().collect();
        for th in START_THETAS_DEG {
            for k in 0..START_PHIS {
                let phi = (k as f64 * 360.0 / START_PHIS as f64).to_radians();
                let q = self
                    .model
                    .no_slack(th.to_radians(), phi, SlackRule::WorstCase)
                    .map(|n| n.configuration)
                    .unwrap_or(Configuration {
                        theta_rad: th.to_radians(),
                        phi_rad: phi,
                        length_mm: l0,
                    });
                cands.push(q);
            }
        }
        let mut best = (f64::MAX, cands[0]);
        for q in cands {
            if let Some(c) = cost_of(&q, &mut r) {
                if c < best.0 {
                    best = (c, q);
                }
            }
        }
        best.1
    }
}
