//! How strong a gradient must be to be an edge in this image: a multiple of the
//! noise of the profiles' own derivative, measured on the image itself, so that a
//! tube lit to a few grey levels of contrast on a clean sensor can still be traced,
//! and a noisy or textured image does not turn its noise into edges. The trace uses
//! it where the fixed threshold found no end ([`GreyView::sensitive`]).

use super::edge::MIN_EDGE_GRADIENT;
use super::profile::{derivative, GreyView, PROFILE_STEP_PX};
use nalgebra::Vector2;

/// An edge stands this many noise σ above the profile derivative's noise.
const EDGE_NOISE_SIGMAS: f64 = 4.0;
/// Never below this (grey/px): quantisation and compression are not Gaussian.
const MIN_EDGE_GRADIENT_FLOOR: f64 = 2.0;
/// Profiles on a grid of this many columns and rows, each this long (px) both ways:
/// the tube covers a small part of them, so the median is the background's noise.
const GRID: (usize, usize) = (8, 6);
const PROBE_HALF_PX: f64 = 8.0;

/// Robust σ (grey/px) of the derivative of [`GreyView::profile`] over the image:
/// 1.4826 × the median absolute derivative of horizontal and vertical profiles on a
/// grid. The operator is the trace's own, so blur, compression and sensor
/// correlations are all in it. `None` for an image too small for the grid.
pub fn gradient_noise(img: &GreyView) -> Option<f64> {
    let margin = PROBE_HALF_PX + 2.0;
    let (w, h) = (img.w as f64, img.h as f64);
    if w < 4.0 * margin || h < 4.0 * margin {
        return None;
    }
    let mut values = Vec::with_capacity(GRID.0 * GRID.1 * 2 * 32);
    let dirs = [Vector2::new(1.0, 0.0), Vector2::new(0.0, 1.0)];
    for i in 0..GRID.0 {
        for j in 0..GRID.1 {
            let c = Vector2::new(
                margin + (w - 2.0 * margin) * (i as f64 + 0.5) / GRID.0 as f64,
                margin + (h - 2.0 * margin) * (j as f64 + 0.5) / GRID.1 as f64,
            );
            for across in dirs {
                let along = Vector2::new(-across.y, across.x);
                let Some(p) = img.profile(c, along, across, PROBE_HALF_PX) else {
                    continue;
                };
                let d = derivative(&p);
                let n = d.len();
                values.extend(d[2..n - 2].iter().map(|v| (v / PROFILE_STEP_PX).abs()));
            }
        }
    }
    if values.is_empty() {
        return None;
    }
    let mid = values.len() / 2;
    let (_, median, _) = values.select_nth_unstable_by(mid, f64::total_cmp);
    Some(1.4826 * *median)
}

/// The smallest gradient (grey/px) that counts as an edge in `img`:
/// [`EDGE_NOISE_SIGMAS`] × its derivative noise, within
/// [[`MIN_EDGE_GRADIENT_FLOOR`], [`MIN_EDGE_GRADIENT`]] — never stricter than the
/// fixed threshold the trace was built with.
pub fn min_edge_gradient(img: &GreyView) -> f64 {
    gradient_noise(img).map_or(MIN_EDGE_GRADIENT, |s| {
        (EDGE_NOISE_SIGMAS * s).clamp(MIN_EDGE_GRADIENT_FLOOR, MIN_EDGE_GRADIENT)
    })
}
