//! The uncertainty of a fit: the residuals' scatter, which thousands of edges
//! average away, plus what a bias on one view's edges or on its tip would move the
//! solution by (shading leaves such a bias on the outline, and it does not average
//! away); and its propagation to (θ, ϕ, Lc) and to the tensions. A frame fit that
//! takes out each side's common shift ([`super::shift`]) allows for a bias that
//! changes along the tube instead of a common one.

use super::image_model::TIP_WEIGHT;
use super::measure::ViewMeasure;
use crate::model::{Configuration, LoadModel};
use nalgebra::{Matrix3, Vector3};

/// Edge (and tip) bias allowed for in the reported uncertainty (px): what the edge
/// model leaves of shading's pull on the outline (0.05–0.3 px on the twin's looks).
/// At 0.1 px, 2-SD intervals hold 90–100 % of the θ and Lc errors on all six
/// rendered recordings (without it: 15–63 %).
pub const EDGE_BIAS_PX: f64 = 0.1;
/// Edge bias allowed for in a frame's uncertainty once each side's common shift is
/// fitted (px): the shading's pull changes along a bent tube as its outline turns
/// to the light, by up to ± this much from the base to the end. At 0.1 px the 2-SD
/// θ intervals hold 99–100 % of the errors on the six light sweeps and 99.0–99.2 %
/// on tuning seeds 601 and 607; at 0.07–0.08 px, 98.1–98.8 %, with one more gross
/// error of 601 outside 3 SD.
pub const EDGE_BIAS_CHANGE_PX: f64 = 0.1;
/// Tip bias allowed for (px), beyond the end's noise ([`tip_noise`]): a traced end's
/// residual at the true shape has a 68th percentile of 0.10 px on the default look
/// (fixtures/sweep) and 0.2 px side-on over eval seed 601's twenty random looks,
/// their noise included; with the noise counted on its own, 0.12 px keeps the 2-SD
/// coverage of tuning seeds 601 and 602 where 0.2 px alone had it.
pub const TIP_BIAS_PX: f64 = 0.12;
/// Share of the end face's seen depth (the rim's reach past the face's centre) that
/// adds to the tip's bias: the outline ends at the rim, and the face's shading and
/// the blur leave its reading a few percent of that depth off. On seed 601 the 68th
/// percentile of the tip residual at the true shape grows from 0.20 px side-on to
/// 0.30 px at 9 px of depth and 0.59 px beyond 13 px; 2.5 % in quadrature with
/// [`TIP_BIAS_PX`] follows it.
pub const TIP_FACE_BIAS_SHARE: f64 = 0.025;

/// Bias of the end face's rim allowed for (px), inwards and as a shift of its
/// outline in each image direction: at the true shape the rim edges of four
/// looks of tuning seed 601 lie 0.12–0.15 px in or out (RMS of each view's mean)
/// and their outline is shifted 0.15–0.18 px (RMS per direction), heavy-tailed:
/// the face's shading and the blur of its rim; the rim's shift across is the
/// end's disparity. At 0.15 / 0.2 / 0.25 px, 79+64 / 82+65 / 82+67 of seeds
/// 601/607's 86+75 gross errors lie within 3 SD.
pub const RIM_BIAS_PX: f64 = 0.2;

/// An end is faint where the tube's grey just before it stands less than this many
/// noise σ above the ground's just past it ([`crate::vision::centreline::end_step_sigmas`]).
/// Over seven tuning seeds (13 679 `ok` frames, true base) frames with a faint end
/// were gross errors in 17.9 % (103 of 576), the others in 2.9 %.
pub const FAINT_END_SIGMAS: f64 = 2.0;
/// Share of the face's seen depth that a faint end's reading may lie off: the last
/// stretch before the outline's end (the face, or a side turned from the light) can
/// be the ground's grey, so the reading lies anywhere from about the face's centre
/// to the rim's reach, and the SD is that whole reach. On the tuning seeds half of
/// it left 13 gross errors outside 3 SD, the whole 11 (20 before).
pub const FAINT_END_FACE_SHARE: f64 = 1.0;

/// The tip bias allowed for (px) where the end face is seen `face_depth_px` deep.
pub fn tip_bias_px(face_depth_px: f64) -> f64 {
    TIP_BIAS_PX.hypot(TIP_FACE_BIAS_SHARE * face_depth_px)
}

/// The tip's bias pattern in its weighted residual (√[`TIP_WEIGHT`] · `tip_sw` ·
/// px): the shading's [`tip_bias_px`], which moves a dim end 1/`tip_sw` times as far
/// as a sharp one, and for a `faint` end the reach it may fall short of, a share
/// ([`FAINT_END_FACE_SHARE`]) of the face's depth in px whatever its weight.
fn tip_bias_residual(face_depth_px: f64, tip_sw: f64, faint: bool) -> f64 {
    let faint_px = if faint {
        FAINT_END_FACE_SHARE * face_depth_px
    } else {
        0.0
    };
    TIP_WEIGHT.sqrt() * tip_bias_px(face_depth_px).hypot(tip_sw * faint_px)
}

/// Covariance of the parameters (kx, ky, Lc) that a bias of one view's edges
/// (inwards, or to one side; shaped along them as `shape` says) or of
/// [`TIP_BIAS_PX`] to its tip would cause: each pattern
/// Δr moves the solution by (JᵀWJ)⁻¹ JᵀW Δr, and their spreads add.
/// `inverse_normal` is (JᵀWJ)⁻¹; `jacobian` and `weights` are per residual, in the
/// order the image model writes them (each view's edges, then its tip);
/// `face_depth_px` is each view's end face depth (see [`tip_bias_px`]).
pub fn systematic(
    inverse_normal: &Matrix3<f64>,
    jacobian: &[Vector3<f64>],
    weights: &[f64],
    measures: &[ViewMeasure],
    face_depth_px: &[f64; 2],
    shape: EdgeBias,
) -> Matrix3<f64> {
    let mut sys = Matrix3::zeros();
    let mut at = 0;
    let mut add = |p: &[(usize, f64)]| {
        let g: Vector3<f64> = p
            .iter()
            .filter_map(|(i, c)| Some(jacobian.get(*i)? * (weights.get(*i)? * c)))
            .sum();
        let dx = inverse_normal * g;
        sys += dx * dx.transpose();
    };
    for (m, face) in measures.iter().zip(face_depth_px) {
        let (patterns, next) = bias_patterns(m, *face, at, shape);
        at = next;
        for p in patterns.all() {
            add(p);
        }
    }
    // The rims' edges follow both views' edges and tips.
    for m in measures {
        let (patterns, next) = rim_bias_patterns(m, at);
        at = next;
        for p in &patterns {
            add(p);
        }
    }
    sys
}

/// How a bias of one view's rim edges (inwards, and a shift of the outline along
/// each image axis; [`RIM_BIAS_PX`]) moves each of its residuals, which start at
/// index `at`; and where the next view's rim starts. Empty patterns for a view
/// without rim edges.
pub(crate) fn rim_bias_patterns(m: &ViewMeasure, at: usize) -> ([Vec<(usize, f64)>; 3], usize) {
    let along = |f: &dyn Fn(&super::measure::RimEdge) -> f64| -> Vec<(usize, f64)> {
        m.rim
            .iter()
            .enumerate()
            .map(|(k, e)| (at + k, e.sqrt_weight * RIM_BIAS_PX * f(e)))
            .collect()
    };
    (
        [
            along(&|_| 1.0),
            along(&|e| e.outward.x),
            along(&|e| e.outward.y),
        ],
        at + m.rim.len(),
    )
}

/// How a bias common to one view's edges (inwards, or to one side) or to its end
/// moves each residual it touches: (residual index, weighted residual change) — the
/// change before the fit's robust weights.
pub(crate) struct BiasPatterns {
    pub inwards: Vec<(usize, f64)>,
    pub sideways: Vec<(usize, f64)>,
    pub tip: Vec<(usize, f64)>,
}

impl BiasPatterns {
    pub fn all(&self) -> [&[(usize, f64)]; 3] {
        [&self.inwards, &self.sideways, &self.tip]
    }
}

/// How an edge bias allowed for runs along one side of a view's outline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EdgeBias {
    /// The same all along: [`EDGE_BIAS_PX`].
    Common,
    /// From −[`EDGE_BIAS_CHANGE_PX`] at the side's first edge (the base's end of the
    /// trace) to + at its last: what is left where the fit took out each side's
    /// common shift.
    Changing,
}

/// The bias patterns of one view's residuals, which start at index `at` in the
/// image model's order (its edges, then its tip); and where the next view's start.
pub(crate) fn bias_patterns(
    m: &ViewMeasure,
    face_depth_px: f64,
    at: usize,
    shape: EdgeBias,
) -> (BiasPatterns, usize) {
    let mut p = BiasPatterns {
        inwards: Vec::with_capacity(m.edges.len()),
        sideways: Vec::with_capacity(m.edges.len()),
        tip: Vec::new(),
    };
    let outer = |e: &super::measure::WeightedEdge| usize::from(e.side > 0.0);
    let mut per_side = [0usize; 2];
    for e in &m.edges {
        per_side[outer(e)] += 1;
    }
    let mut seen = [0usize; 2];
    for (k, e) in m.edges.iter().enumerate() {
        let s = outer(e);
        let bias = match shape {
            EdgeBias::Common => EDGE_BIAS_PX,
            EdgeBias::Changing => {
                let span = per_side[s].saturating_sub(1).max(1) as f64;
                EDGE_BIAS_CHANGE_PX * (2.0 * seen[s] as f64 / span - 1.0)
            }
        };
        seen[s] += 1;
        let towards_axis = if e.side < 0.0 { 1.0 } else { -1.0 };
        p.inwards
            .push((at + k, towards_axis * e.sqrt_weight * bias));
        p.sideways.push((at + k, e.sqrt_weight * bias));
    }
    let mut next = at + m.edges.len();
    if m.tip.is_some() {
        p.tip.push((
            next,
            tip_bias_residual(face_depth_px, m.tip_sw, m.tip_faint),
        ));
        next += 1;
    }
    (p, next)
}

/// What the scatter covariance s² (JᵀWJ)⁻¹ leaves out of an end's noise (in the
/// fit's parameters). It takes every weighted residual's variance to be the edges'
/// s², but an end is one reading, as noisy as one edge reading of its gradient,
/// that the fit weighs as [`TIP_WEIGHT`] of them: its weighted residual varies
/// [`TIP_WEIGHT`] times as much. Where the edges scatter (a dim tube, noise, blur)
/// the length is then as uncertain as its one reading, not eight.
/// `s2` is the edges' scatter variance; the rest as for [`systematic`].
pub fn tip_noise(
    inverse_normal: &Matrix3<f64>,
    jacobian: &[Vector3<f64>],
    weights: &[f64],
    measures: &[ViewMeasure],
    s2: f64,
) -> Matrix3<f64> {
    let mut extra = Matrix3::zeros();
    let mut at = 0;
    for m in measures {
        at += m.edges.len();
        if m.tip.is_some() {
            if let (Some(j), Some(w)) = (jacobian.get(at), weights.get(at)) {
                extra += j * j.transpose() * (w * (TIP_WEIGHT - 1.0) * s2);
            }
            at += 1;
        }
    }
    inverse_normal * extra * inverse_normal
}

/// The Jacobian of (θ, ϕ, Lc) with respect to (kx, ky, Lc) = (θ cos ϕ, θ sin ϕ, Lc):
/// θ = |k|, ϕ = atan2(ky, kx).
pub fn polar_jacobian(x: &Vector3<f64>, q: &Configuration) -> Matrix3<f64> {
    let th = q.theta_rad.max(1e-9);
    Matrix3::new(
        x[0] / th,
        x[1] / th,
        0.0,
        -x[1] / (th * th),
        x[0] / (th * th),
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

/// Each tension's SD from the covariance of (θ, ϕ, Lc), through the load model's
/// Jacobian at `q`.
pub fn tension_sd_n(
    model: &LoadModel,
    q: &Configuration,
    cov: &Matrix3<f64>,
    tendons: usize,
) -> Vec<f64> {
    let j = model.jacobian(q);
    (0..tendons)
        .map(|i| {
            let g = Vector3::new(
                j.dtension_dtheta_n_per_rad[i],
                j.dtension_dphi_n_per_rad[i],
                j.dtension_dlength_n_per_mm[i],
            );
            (g.transpose() * cov * g)[(0, 0)].max(0.0).sqrt()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Robot;

    #[test]
    fn the_polar_jacobian_matches_numeric_differentiation() {
        let x = Vector3::new(0.3, -0.4, 150.0);
        let polar = |x: &Vector3<f64>| Vector3::new(x[0].hypot(x[1]), x[1].atan2(x[0]), x[2]);
        let q = Configuration {
            theta_rad: 0.5,
            phi_rad: (-0.4f64).atan2(0.3),
            length_mm: 150.0,
        };
        let j = polar_jacobian(&x, &q);
        for k in 0..3 {
            let mut xp = x;
            xp[k] += 1e-7;
            let col = (polar(&xp) - polar(&x)) / 1e-7;
            assert!(
                (col - j.column(k)).amax() < 1e-6,
                "column {k}: {col} vs {}",
                j.column(k)
            );
        }
    }

    #[test]
    fn tension_sds_follow_the_model_jacobian_numerically() {
        // The SD of a tension under a length-only variance is |∂T/∂L| · σ_L; check the
        // derivative against the model's own tensions differenced numerically.
        let model = LoadModel::new(Robot::paper(4));
        let q = Configuration::from_degrees(40.0, 20.0, 158.0);
        let sd_l = 0.2;
        let cov = Matrix3::from_diagonal(&Vector3::new(0.0, 0.0, sd_l * sd_l));
        let sd = tension_sd_n(&model, &q, &cov, 4);
        let h = 1e-4;
        let up = model
            .tensions(&Configuration {
                length_mm: q.length_mm + h,
                ..q
            })
            .unwrap();
        let down = model.tensions(&q).unwrap();
        for i in 0..4 {
            let want = ((up[i] - down[i]) / h).abs() * sd_l;
            assert!(
                (sd[i] - want).abs() < 1e-4 * want.max(1.0),
                "tendon {i}: {} vs {want}",
                sd[i]
            );
        }
    }

    /// One view's edges, all on one side, at full weight.
    fn one_sided_edges(n: usize) -> ViewMeasure {
        use super::super::measure::WeightedEdge;
        ViewMeasure {
            edges: (0..n)
                .map(|_| WeightedEdge {
                    px: nalgebra::Vector2::zeros(),
                    side: 1.0,
                    sqrt_weight: 1.0,
                })
                .collect(),
            tip: None,
            tip_near: false,
            tip_sw: 1.0,
            tip_faint: false,
            g90: 1.0,
            rim: Vec::new(),
        }
    }

    /// The systematic covariance of one view's edges for a Jacobian whose parameter
    /// 0 moves residual k by `column(k)`, parameters 1 and 2 seen by nothing else.
    fn systematic_for(column: impl Fn(usize) -> f64, n: usize) -> Matrix3<f64> {
        let jac: Vec<Vector3<f64>> = (0..n).map(|k| Vector3::new(column(k), 0.0, 0.0)).collect();
        let w = vec![1.0; n];
        let normal: Matrix3<f64> = jac.iter().map(|j| j * j.transpose()).sum::<Matrix3<f64>>()
            + Matrix3::from_diagonal(&Vector3::new(0.0, 1.0, 1.0));
        let inv = normal.try_inverse().unwrap();
        systematic(
            &inv,
            &jac,
            &w,
            &[one_sided_edges(n)],
            &[0.0; 2],
            EdgeBias::Changing,
        )
    }

    #[test]
    fn a_bias_changing_along_the_edges_moves_a_tilt_by_the_bias_and_a_shift_not_at_all() {
        // 51 edges on one side. A parameter that tilts them (residual k moves by
        // t_k = k/25 − 1, the pattern's own profile) is moved by the change's
        // amplitude, 0.1 px, by the inwards and the sideways patterns alike:
        // variance 2 · 0.01. One that shifts them all (the fitted common shift's
        // business) sees a pattern that sums to zero: variance 0.
        let n = 51;
        let tilt = systematic_for(|k| k as f64 / 25.0 - 1.0, n);
        assert!(
            (tilt[(0, 0)] - 2.0 * EDGE_BIAS_CHANGE_PX * EDGE_BIAS_CHANGE_PX).abs() < 1e-12,
            "{tilt}"
        );
        assert_eq!(tilt[(1, 1)], 0.0);
        let shift = systematic_for(|_| 1.0, n);
        assert!(shift[(0, 0)].abs() < 1e-24, "{shift}");
    }

    #[test]
    fn a_common_edge_bias_moves_an_offset_like_parameter_by_the_bias() {
        // The registration's patterns (no shift fitted): residuals that all move
        // one-for-one with a parameter and are on one side; a 0.1 px bias to that
        // side moves it by 0.1, inwards and sideways alike.
        let n = 50;
        let (p, next) = bias_patterns(&one_sided_edges(n), 0.0, 0, EdgeBias::Common);
        assert_eq!(next, n);
        for pattern in [&p.inwards, &p.sideways] {
            let moved: f64 = pattern.iter().map(|(_, c)| c).sum::<f64>() / n as f64;
            assert!((moved.abs() - EDGE_BIAS_PX).abs() < 1e-12, "{moved}");
        }
    }

    /// One view's measurement that is its tip alone.
    fn tip_only() -> ViewMeasure {
        ViewMeasure {
            edges: Vec::new(),
            tip: Some(nalgebra::Vector2::zeros()),
            tip_near: false,
            tip_sw: 1.0,
            tip_faint: false,
            g90: 1.0,
            rim: Vec::new(),
        }
    }

    #[test]
    fn a_deep_end_face_widens_the_tip_bias_in_quadrature() {
        // One view, a tip residual alone moving parameter 2 one-for-one: its SD term
        // is the tip bias, 0.12 px side-on and √(0.12² + (0.025 · 12)²) = 0.323 px
        // when the face is seen 12 px deep.
        let m = tip_only();
        let jac = vec![Vector3::new(0.0, 0.0, 1.0 / TIP_WEIGHT.sqrt())];
        let inv = Matrix3::identity();
        for (face, want) in [(0.0, 0.12), (12.0, 0.323_110)] {
            let sys = systematic(
                &inv,
                &jac,
                &[1.0],
                std::slice::from_ref(&m),
                &[face, 0.0],
                EdgeBias::Common,
            );
            assert!(
                (sys[(2, 2)].sqrt() - want).abs() < 1e-5,
                "face {face}: {sys}"
            );
        }
    }

    #[test]
    fn an_end_counts_as_noisy_as_one_edge_reading() {
        // A tip alone moving parameter 2 one-for-one, weighted as TIP_WEIGHT edges:
        // the scatter covariance gives it s² / TIP_WEIGHT; with its noise added, its
        // variance is one edge reading's, s².
        let m = tip_only();
        let jac = vec![Vector3::new(0.0, 0.0, TIP_WEIGHT.sqrt())];
        let normal = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, TIP_WEIGHT));
        let inv = normal.try_inverse().unwrap();
        let s2 = 0.09;
        let total =
            inv[(2, 2)] * s2 + tip_noise(&inv, &jac, &[1.0], std::slice::from_ref(&m), s2)[(2, 2)];
        assert!((total - s2).abs() < 1e-12, "{total}");
    }
}
