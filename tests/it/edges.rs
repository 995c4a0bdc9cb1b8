//! Tube edges on synthetic profiles whose outline is known exactly: a vertical tube
//! whose cross-section is a step at the outline followed by shading inside it,
//! blurred and integrated over pixels, traced with the pipeline's own tracer.

use nalgebra::Vector2;
use tendonscope::vision::centreline::{trace, GreyView, Polarity};

const W: usize = 200;
const H: usize = 240;
const BG: f64 = 60.0;
const LEFT: f64 = 80.0;
const RIGHT: f64 = 120.0;

/// Unblurred grey level across the tube at `x`: `limb(t)` above the background at
/// depth `t` inside the left outline, mirrored plateau and a plain step on the right.
fn image(limb: impl Fn(f64) -> f64, blur_px: f64) -> Vec<u8> {
    const FINE: f64 = 0.02;
    let f = |x: f64| {
        if !(LEFT..=RIGHT).contains(&x) {
            BG
        } else {
            BG + limb((x - LEFT).min(20.0))
        }
    };
    // Blur (Gaussian) and integrate over each pixel (box of 1 px), numerically.
    let mut row = vec![0u8; W];
    for (i, v) in row.iter_mut().enumerate() {
        let (mut acc, mut wsum) = (0.0, 0.0);
        let mut u = -4.0 * blur_px - 0.5;
        while u <= 4.0 * blur_px + 0.5 {
            // Box ⊗ Gaussian weight at offset u, sampled finely.
            let g = |t: f64| (-0.5 * (t / blur_px).powi(2)).exp();
            let mut w = 0.0;
            let mut s = -0.5;
            while s <= 0.5 {
                w += g(u - s);
                s += 0.05;
            }
            acc += w * f(i as f64 + u);
            wsum += w;
            u += FINE;
        }
        *v = (acc / wsum).round().clamp(0.0, 255.0) as u8;
    }
    row.iter().copied().cycle().take(W * H).collect()
}

/// Median of the left edges' x over the traced stations.
fn left_edge_x(img: &[u8], width_guess_px: f64) -> f64 {
    let g = GreyView::new(img, W, H, Polarity::Bright, Default::default());
    let c = trace(
        &g,
        Vector2::new(100.0, 10.0),
        Vector2::new(0.0, 1.0),
        width_guess_px,
        3.0,
        200,
    )
    .unwrap();
    assert!(
        c.points.len() > 40,
        "traced only {} stations",
        c.points.len()
    );
    let mut xs: Vec<f64> = c.edges.iter().map(|e| e[0].px.x.min(e[1].px.x)).collect();
    xs.sort_by(f64::total_cmp);
    eprintln!(
        "left edge median x {:.3} over {} stations",
        xs[xs.len() / 2],
        xs.len()
    );
    xs[xs.len() / 2]
}

/// A step of 30 grey levels then a ramp of 10 per px for 12 px (a limb darker than
/// the middle): the gradient peaks ≈ b σ² / a ≈ 0.5 px inside the outline (σ² ≈ 1.6
/// px² with the profile's own smoothing; 0.53 px measured without the correction);
/// corrected, within 0.2 px (0.13 measured: σ is taken as 1 px, not measured).
#[test]
fn a_shading_ramp_does_not_pull_the_edge_inside() {
    let img = image(|t| 30.0 + 10.0 * t.min(12.0), 1.0);
    let x = left_edge_x(&img, RIGHT - LEFT);
    assert!(
        (x - LEFT).abs() < 0.2,
        "left edge at {x}, outline at {LEFT}"
    );
}

/// A dim limb: a small step (20 grey levels) and a ramp whose slope grows to twice
/// its start 5 px inside, so that the strongest gradient lies inside the tube; with
/// the width guessed 15 % narrow, the edge predicted nearer to that inner peak. The
/// outline is the step: found within 0.35 px (0.15 measured), not at the inner peak
/// (4.8 px in, where the nearest extremum alone puts it).
#[test]
fn a_dim_limb_is_found_at_its_step_not_at_the_ramp_behind_it() {
    let slope = |t: f64| 6.0 + 6.0 * (-((t - 5.0) / 2.0).powi(2)).exp();
    let limb = |t: f64| {
        // ∫₀ᵗ slope, numerically, for t up to 14 px; flat beyond.
        let n = 200;
        let t = t.min(14.0);
        20.0 + (0..n)
            .map(|k| slope((k as f64 + 0.5) * t / n as f64) * t / n as f64)
            .sum::<f64>()
    };
    let img = image(limb, 1.0);
    let x = left_edge_x(&img, 0.85 * (RIGHT - LEFT));
    assert!(
        (x - LEFT).abs() < 0.35,
        "left edge at {x}, outline at {LEFT}"
    );
}
