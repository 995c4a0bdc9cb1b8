//! What a registration reports: the frame found, its uncertainty, the residuals per
//! recording, how the solver stopped, and how well each bent recording alone agrees
//! with its tendon through the new frame.

use super::params::Params;
use super::solve::{median, wrap, Bend, Measured};
use super::BentFrames;
use crate::fit::lsq::{LsqReport, Termination};
use crate::model::{LoadModel, Robot};
use crate::pipeline::{Pipeline, PipelineOptions, ViewMeasure};
use crate::vision::rig::{BaseCovariance, Pose, Rig};
use nalgebra::{DMatrix, Dyn, Matrix6, Rotation3};
use serde::Serialize;

/// One bent recording's result.
#[derive(Debug, Clone, Serialize)]
pub struct BentReport {
    /// Its place among the bent recordings given (0-based).
    pub recording: usize,
    pub tendon: usize,
    pub frames: usize,
    pub rms_px: f64,
    /// Median |residual| (px): the fit's typical miss, clear of clutter's outliers.
    pub median_px: f64,
    /// Median miss of the ends read (px, NaN when none was): the edges cannot tell
    /// a frame slid along the axis, the ends can.
    pub tip_median_px: f64,
    /// Share of the edge residuals beyond [`OUTLIER_PX`]: clutter's edges (a few
    /// hundredths) or a tube the frame does not cover.
    pub edge_outlier_share: f64,
    pub theta_deg: f64,
    pub length_mm: f64,
    /// This recording fitted alone through the registered frame: its ϕ minus the
    /// pulled tendon's (deg), 0 when the recordings agree.
    pub phi_alone_deg: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Registration {
    #[serde(skip)]
    pub left_from_base: Pose,
    /// The fit's covariance of the base frame as a small motion of it
    /// ([`BaseCovariance`]): the rig file's `base_cov`, carried into each frame's SDs.
    #[serde(skip)]
    pub base_covariance: BaseCovariance,
    pub base_point_mm: [f64; 3],
    /// Columns of base_R: x (towards tendon 1), y, z (rest axis towards the tip).
    pub axes: [[f64; 3]; 3],
    pub rest_frames: usize,
    pub rest_rms_px: f64,
    pub rest_median_px: f64,
    pub rest_tip_median_px: f64,
    pub rest_edge_outlier_share: f64,
    pub rest_length_mm: f64,
    pub bent: Vec<BentReport>,
    /// 1σ of the base point (mm) and of the axes' directions (deg), from the fit: the
    /// residuals' scatter and the bias the edges and ends of one recording share.
    pub base_point_sd_mm: f64,
    pub axes_sd_deg: f64,
    /// Whether the solver's steps fell below their thresholds (else it ran out of
    /// iterations, and the frame may still be moving), and how many it took.
    pub converged: bool,
    pub iterations: usize,
    /// Whether the rotation about the rest axis was measured (bent recordings) or
    /// kept from the starting frame (a rest recording alone cannot see it).
    pub rotation_about_axis_measured: bool,
    /// Whether some recording's end was read, which places the base point along
    /// the rest axis (else it stayed as guessed, and the registration is refused).
    pub point_along_axis_measured: bool,
    /// Bent recordings left out, and why (the tube not found in any frame).
    pub left_out: Vec<String>,
}

/// An edge residual beyond this (px) is an outlier: good edges miss by tenths.
pub const OUTLIER_PX: f64 = 4.0;

/// One recording's residuals by kind: the edges' (weighted, px) and the ends'
/// misses (px, their weights divided out).
struct Misses {
    edges: Vec<f64>,
    tips_px: Vec<f64>,
}

impl Misses {
    /// Splits a recording's block of residuals as [`Pipeline`] laid it out: per
    /// frame and view, the edges, then the tip if one was read; after both views,
    /// each view's rim edges (counted with the edges).
    fn of(block: &[f64], frames: &[Vec<ViewMeasure>]) -> Misses {
        let mut m = Misses {
            edges: Vec::new(),
            tips_px: Vec::new(),
        };
        let mut at = 0;
        let edges = |at: &mut usize, n: usize, edges: &mut Vec<f64>| {
            let n = n.min(block.len().saturating_sub(*at));
            edges.extend_from_slice(&block[*at..*at + n]);
            *at += n;
        };
        for frame in frames {
            for v in frame.iter().take(2) {
                edges(&mut at, v.edges.len(), &mut m.edges);
                if v.tip.is_some() {
                    if let Some(r) = block.get(at) {
                        let scale = v.tip_residual_scale();
                        if scale > 0.0 {
                            m.tips_px.push(r / scale);
                        }
                    }
                    at += 1;
                }
            }
            for v in frame.iter().take(2) {
                edges(&mut at, v.rim.len(), &mut m.edges);
            }
        }
        m
    }

    fn tip_median_px(&self) -> f64 {
        median_abs(&self.tips_px)
    }

    fn edge_outlier_share(&self) -> f64 {
        let over = self.edges.iter().filter(|r| r.abs() > OUTLIER_PX).count();
        over as f64 / self.edges.len().max(1) as f64
    }
}

fn rms(s: &[f64]) -> f64 {
    (s.iter().map(|x| x * x).sum::<f64>() / s.len().max(1) as f64).sqrt()
}

fn median_abs(s: &[f64]) -> f64 {
    median(s.iter().map(|x| x.abs()).collect(), f64::NAN)
}

/// Each bent recording fitted alone through the registered frame: the median of
/// its ϕ minus its tendon's (deg), NaN where none of its frames is measured.
pub(super) fn agreement(
    rig: &Rig,
    robot: &Robot,
    base: &Pose,
    bends: &[Bend],
    bent: &[BentFrames],
    options: PipelineOptions,
) -> Vec<f64> {
    let mut rig2 = rig.clone();
    rig2.left_from_base = Some(*base);
    let alone = Pipeline::new(rig2, LoadModel::new(robot.clone()), options).ok();
    bends
        .iter()
        .map(|b| {
            let (Some(p), Some(frames)) = (alone.as_ref(), bent.get(b.index)) else {
                return f64::NAN;
            };
            let phis = frames
                .frames
                .iter()
                .filter_map(|f| p.process(f.left.view(), f.right.view()).phi_deg)
                .map(|ph| wrap(ph.to_radians() - b.phi_rad).to_degrees())
                .collect();
            median(phis, f64::NAN)
        })
        .collect()
}

impl Registration {
    /// `ends`: where each recording's block of residuals ends (rest first);
    /// `cov`: the parameters' covariance; `agree`: [`agreement`] per bend.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn new(
        base: Pose,
        params: &Params,
        report: &LsqReport<Dyn>,
        ends: &[usize],
        cov: &DMatrix<f64>,
        rest: &Measured,
        bends: &[Bend],
        agree: &[f64],
    ) -> Registration {
        let r = &report.residuals;
        let bent = bends
            .iter()
            .zip(&params.bends)
            .enumerate()
            .map(|(k, (b, bp))| {
                let block = &r[ends[k]..ends[k + 1]];
                let misses = Misses::of(block, &b.measured.views);
                BentReport {
                    recording: b.index,
                    tendon: b.tendon,
                    frames: b.frames(),
                    rms_px: rms(block),
                    median_px: median_abs(block),
                    tip_median_px: misses.tip_median_px(),
                    edge_outlier_share: misses.edge_outlier_share(),
                    theta_deg: bp.theta_rad.abs().to_degrees(),
                    length_mm: bp.length_mm,
                    phi_alone_deg: agree[k],
                }
            })
            .collect();
        let rest_misses = Misses::of(&r[..ends[0]], &rest.views);
        let t = base.translation.vector;
        let c = |i: usize| base.rotation.matrix().column(i).into_owned();
        let (x, y, z) = (c(0), c(1), c(2));
        let var = |range: std::ops::Range<usize>| range.map(|k| cov[(k, k)]).sum::<f64>();
        Registration {
            left_from_base: base,
            base_covariance: base_covariance(params, cov),
            base_point_mm: [t.x, t.y, t.z],
            axes: [[x.x, x.y, x.z], [y.x, y.y, y.z], [z.x, z.y, z.z]],
            rest_frames: rest.views.len(),
            rest_rms_px: rms(&r[..ends[0]]),
            rest_median_px: median_abs(&r[..ends[0]]),
            rest_tip_median_px: rest_misses.tip_median_px(),
            rest_edge_outlier_share: rest_misses.edge_outlier_share(),
            rest_length_mm: params.rest_length_mm,
            bent,
            base_point_sd_mm: var(Params::TRANSLATION_RANGE).max(0.0).sqrt(),
            axes_sd_deg: var(Params::ROTATION_RANGE).max(0.0).sqrt().to_degrees(),
            converged: report.termination == Termination::Converged,
            iterations: report.iterations,
            rotation_about_axis_measured: true,
            point_along_axis_measured: true,
            left_out: Vec::new(),
        }
    }
}

/// The base's 6 × 6 block of the fit's covariance as a motion of the registered
/// frame: the fit moves the guessed frame by (r, t) with `base_R = G exp([r]×)`,
/// `base_t = G_t + G t`, so a step δt is `exp(−[r]×) δt` in the registered frame's
/// axes and a step δr a turn δr about them (to first order in the correction's
/// few degrees).
fn base_covariance(params: &Params, cov: &DMatrix<f64>) -> BaseCovariance {
    let mut to_base = Matrix6::identity();
    let back = Rotation3::new(params.rotation).inverse();
    to_base
        .fixed_view_mut::<3, 3>(3, 3)
        .copy_from(back.matrix());
    let block = Matrix6::from_fn(|i, k| {
        let at = |j: usize| {
            if j < 3 {
                Params::ROTATION_RANGE.start + j
            } else {
                Params::TRANSLATION_RANGE.start + j - 3
            }
        };
        cov.get((at(i), at(k))).copied().unwrap_or(0.0)
    });
    BaseCovariance(to_base * block * to_base.transpose())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::WeightedEdge;
    use nalgebra::Vector2;

    fn view(edges: usize, tip_sw: Option<f64>) -> ViewMeasure {
        ViewMeasure {
            edges: (0..edges)
                .map(|_| WeightedEdge {
                    px: Vector2::zeros(),
                    side: 1.0,
                    sqrt_weight: 1.0,
                })
                .collect(),
            tip: tip_sw.map(|_| Vector2::zeros()),
            tip_near: false,
            tip_sw: tip_sw.unwrap_or(1.0),
            tip_faint: false,
            g90: 10.0,
            rim: Vec::new(),
        }
    }

    #[test]
    fn a_recordings_residuals_split_into_edges_and_ends_in_pixels() {
        // Two frames: (3 edges + a tip of weight 0.5, 2 edges), (1 edge, 2 edges + a
        // sharp tip). Residual values name their place; ends carry √8 · sw.
        let frames = vec![
            vec![view(3, Some(0.5)), view(2, None)],
            vec![view(1, None), view(2, Some(1.0))],
        ];
        let (a, b) = (
            frames[0][0].tip_residual_scale(),
            frames[1][1].tip_residual_scale(),
        );
        assert!((a - 8f64.sqrt() * 0.5).abs() < 1e-12 && (b - 8f64.sqrt()).abs() < 1e-12);
        let block = [0.1, 0.2, 0.3, 4.0 * a, 0.4, 5.0, 0.6, 0.7, -0.8, -2.0 * b];
        let m = Misses::of(&block, &frames);
        assert_eq!(m.edges, vec![0.1, 0.2, 0.3, 0.4, 5.0, 0.6, 0.7, -0.8]);
        assert_eq!(m.tips_px.len(), 2);
        assert!((m.tips_px[0] - 4.0).abs() < 1e-12 && (m.tips_px[1] + 2.0).abs() < 1e-12);
        assert!(
            (m.tip_median_px() - 4.0).abs() < 1e-12,
            "{}",
            m.tip_median_px()
        );
        // One edge of eight beyond 4 px.
        assert!((m.edge_outlier_share() - 0.125).abs() < 1e-12);
        assert!(Misses::of(&[], &[]).tip_median_px().is_nan());
    }
}
