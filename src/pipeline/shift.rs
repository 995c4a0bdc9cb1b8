//! The common shift of each side of the outline. Shading moves one side's edges by
//! about the same amount all along the tube (a specular rim hugging the limb, a
//! limb turned from the light), which a fit with the tube's fixed radius would take
//! up by bending or shortening the tube. The frame fit takes it out by variable
//! projection: for every trial shape, each side's shift is the robust mean of its
//! residuals, subtracted from them, so the shape is what the outline's course says
//! whatever the light does to its sides.
//!
//! Both cameras look from nearly the same direction, so the light shifts a side
//! alike in both; only its specular part differs with the view. A difference
//! between the two views' shifts is a disparity, which is the depth of a bend
//! towards the cameras: it is allowed as far as its prior ([`VIEW_DIFFERENCE_PX`])
//! and the edges need it, and the prior is a residual of the fit.

use super::measure::ViewMeasure;
use crate::fit::lsq::huber_weight;

/// A side with fewer edges than this in a view keeps its residuals there as they
/// are: too few to tell a shift from the shape.
const MIN_SIDE_EDGES: usize = 8;
/// Reweighting passes of the robust mean (the fit's Huber loss, so that an edge
/// pushed by clutter moves the shift as little as it moves the fit).
const MEAN_PASSES: usize = 3;
/// SD of the difference between the two views' shifts of one side (px). Free
/// shifts per view (no prior) mend side-lit looks most (light sweep 16: θ mean
/// 0.53° → 0.19°) but cost the depth of bends towards the cameras (the default
/// look's sweep: 0.134° → 0.221°); one shift for both views keeps that (0.111°)
/// and mends less (0.31°). At 0.03 px: 0.127° and 0.24°, and the gross errors of
/// tuning seeds 601/607 fall the most (107/97 → 76/77; 0.05 px: 78/79).
pub const VIEW_DIFFERENCE_PX: f64 = 0.03;
/// Residuals [`remove_side_shifts`] appends: one prior per side.
pub const PRIOR_RESIDUALS: usize = 2;

/// The shift taken out of each view's (left, right) edges on each side (the
/// silhouette line with `side` < 0, then > 0), in the residuals' sense (px).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SideShifts {
    pub px: [[f64; 2]; 2],
}

/// Which residuals belong to each view's each side: (index, edge √weight), a side
/// with fewer than [`MIN_SIDE_EDGES`] edges in a view left empty. Fixed by the
/// measurements, so found once per fit rather than at every evaluation.
pub struct SideGroups {
    members: [[Vec<(usize, f64)>; 2]; 2],
}

impl SideGroups {
    /// The groups of `measures`' edges in the image model's residual order (each
    /// view's edges, then its tip).
    pub fn of(measures: &[ViewMeasure]) -> SideGroups {
        let mut members: [[Vec<(usize, f64)>; 2]; 2] = Default::default();
        let mut at = 0;
        for (m, view) in measures.iter().zip(members.iter_mut()) {
            for (k, e) in m.edges.iter().enumerate() {
                view[usize::from(e.side > 0.0)].push((at + k, e.sqrt_weight));
            }
            at += m.edges.len() + usize::from(m.tip.is_some());
        }
        for g in members.iter_mut().flatten() {
            if g.len() < MIN_SIDE_EDGES {
                g.clear();
            }
        }
        SideGroups { members }
    }
}

/// Takes each side's shift out of `residuals` (weighted, in the order `groups`
/// were found in; tips have no side and are left alone), appends the priors on the
/// views' differences ([`PRIOR_RESIDUALS`]) and returns the shifts. `noise_var` is
/// the edges' scatter variance (px²), which scales the prior against them.
pub fn remove_side_shifts(
    groups: &SideGroups,
    residuals: &mut Vec<f64>,
    noise_var: f64,
) -> SideShifts {
    let mu = noise_var / (VIEW_DIFFERENCE_PX * VIEW_DIFFERENCE_PX);
    let mut shifts = SideShifts::default();
    let mut priors = [0.0; PRIOR_RESIDUALS];
    for side in 0..2 {
        let groups = [&groups.members[0][side], &groups.members[1][side]];
        if groups.iter().all(|g| g.is_empty()) {
            continue;
        }
        // Minimises Σ_v Σ_k h (r_k + s_k b_v)² + μ (b_0 − b_1)², h the Huber weights.
        let mut b = [0.0; 2];
        for _ in 0..MEAN_PASSES {
            let mut a = [0.0; 2];
            let mut g = [0.0; 2];
            for v in 0..2 {
                for &(i, s) in groups[v].iter() {
                    let Some(r) = residuals.get(i) else { continue };
                    let h = huber_weight(r + s * b[v]);
                    a[v] += h * s * s;
                    g[v] -= h * s * r;
                }
            }
            let det = (a[0] + mu) * (a[1] + mu) - mu * mu;
            if det <= 0.0 {
                break;
            }
            b = [
                ((a[1] + mu) * g[0] + mu * g[1]) / det,
                (mu * g[0] + (a[0] + mu) * g[1]) / det,
            ];
        }
        for v in 0..2 {
            for &(i, s) in groups[v].iter() {
                if let Some(r) = residuals.get_mut(i) {
                    *r += s * b[v];
                }
            }
            shifts.px[v][side] = if groups[v].is_empty() { 0.0 } else { b[v] };
        }
        priors[side] = mu.sqrt() * (b[0] - b[1]);
    }
    residuals.extend(priors);
    shifts
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::WeightedEdge;
    use nalgebra::Vector2;

    /// A view's edges on the given sides at √weight 0.5, with or without a tip.
    fn view(sides: &[f64], tip: bool) -> ViewMeasure {
        ViewMeasure {
            edges: sides
                .iter()
                .map(|s| WeightedEdge {
                    px: Vector2::zeros(),
                    side: *s,
                    sqrt_weight: 0.5,
                })
                .collect(),
            tip: tip.then(Vector2::zeros),
            tip_near: false,
            tip_sw: 1.0,
            tip_faint: false,
            g90: 1.0,
            rim: Vec::new(),
        }
    }

    /// 20 edges per side, alternating − and +.
    fn both_sides() -> Vec<f64> {
        (0..40)
            .map(|k| if k % 2 == 0 { -1.0 } else { 1.0 })
            .collect()
    }

    /// Weighted residuals of `both_sides` edges off by `minus` / `plus` px.
    fn off(minus: f64, plus: f64) -> Vec<f64> {
        both_sides()
            .iter()
            .map(|s| 0.5 * if *s < 0.0 { minus } else { plus })
            .collect()
    }

    #[test]
    fn a_side_shifted_alike_in_both_views_is_taken_out_and_a_difference_only_in_part() {
        // The − side is 0.3 px off in both views: taken out whole, its prior 0. The
        // + side is 0.1 px off in one view and −0.1 in the other: with the prior as
        // strong as one view's edges (μ = 20 · 0.5² = 5), the shifts minimise
        // 5 (b₀ + 0.1)² + 5 (b₁ − 0.1)² + 5 (b₀ − b₁)²: b₀ = −b₁ = −1/30 px.
        let sides = both_sides();
        let measures = [view(&sides, true), view(&sides, false)];
        let mut r = off(0.3, 0.1);
        r.push(0.7);
        r.extend(off(0.3, -0.1));
        let mu = 5.0;
        let noise_var = mu * VIEW_DIFFERENCE_PX * VIEW_DIFFERENCE_PX;
        let shifts = remove_side_shifts(&SideGroups::of(&measures), &mut r, noise_var);
        for v in 0..2 {
            assert!((shifts.px[v][0] + 0.3).abs() < 1e-9, "{shifts:?}");
        }
        assert!((shifts.px[0][1] + 1.0 / 30.0).abs() < 1e-9, "{shifts:?}");
        assert!((shifts.px[1][1] - 1.0 / 30.0).abs() < 1e-9, "{shifts:?}");
        assert_eq!(r.len(), 81 + PRIOR_RESIDUALS);
        assert!(r[0].abs() < 1e-9, "a − edge keeps {}", r[0]);
        assert_eq!(r[40], 0.7, "the tip is left alone");
        assert!(r[81].abs() < 1e-9, "the − side's prior: {}", r[81]);
        assert!(
            (r[82] - mu.sqrt() * (-2.0 / 30.0)).abs() < 1e-9,
            "{}",
            r[82]
        );
    }

    #[test]
    fn an_outlier_barely_moves_a_shift_and_a_side_with_few_edges_keeps_its_residuals() {
        // Left: the + side 0.1 px off with one edge pushed 5 px by clutter; the
        // right view has 5 edges on the + side (too few) and none on the −.
        let sides = both_sides();
        let measures = [view(&sides, false), view(&[1.0; 5], false)];
        let mut r = off(0.0, -0.1);
        r[1] = 0.5 * 5.0;
        r.extend([0.2; 5]);
        let shifts = remove_side_shifts(&SideGroups::of(&measures), &mut r, 0.01);
        // The Huber mean: the outlier pulls it by ≈ 0.03 px (a plain mean, by 0.26).
        assert!((shifts.px[0][1] - 0.1).abs() < 0.04, "{shifts:?}");
        assert_eq!(shifts.px[1], [0.0, 0.0]);
        assert!(r[40..45].iter().all(|v| *v == 0.2));
        assert_eq!(
            r[45..],
            [0.0, 0.0],
            "no difference to a view without shifts"
        );
    }
}
