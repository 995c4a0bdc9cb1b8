//! Intensity profiles of a grey image: bilinear samples, averaged lines across an
//! axis, binomial smoothing, central differences and sub-pixel extrema.

use nalgebra::Vector2;

/// Profile sample spacing (px).
pub(crate) const PROFILE_STEP_PX: f64 = 0.5;
/// Parallel profile lines averaged per station, 1 px apart along the axis.
const PROFILE_LINES: usize = 3;
/// … and in a view read [`GreyView::along_longer`]: ±4 px, √3 times less noise
/// (a bend's sagitta over it is under 0.1 px).
const LONG_PROFILE_LINES: usize = 9;

/// Which way the catheter differs from its background.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Polarity {
    #[default]
    Bright,
    Dark,
}

/// How the tube ends in the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TubeEnd {
    /// Its end face, then background.
    #[default]
    Free,
    /// A cap or marker of another colour or brightness: the tube ends where its
    /// level does, whatever follows.
    Cap,
}

/// A grey image borrowed as bytes (row-major, `w × h`), how the tube differs from
/// its background in it, and how strong a gradient must be to be an edge in it.
#[derive(Clone, Copy)]
pub struct GreyView<'a> {
    pub data: &'a [u8],
    pub w: usize,
    pub h: usize,
    pub polarity: Polarity,
    pub tube_end: TubeEnd,
    /// The smallest gradient (grey/px) that counts as an edge: the fixed
    /// [`super::edge::MIN_EDGE_GRADIENT`], or, in a [`Self::sensitive`] view, one
    /// from the image's own noise.
    pub min_edge_gradient: f64,
    /// A station whose edges both fall short of the threshold still counts when the
    /// band between them stands clear of its flanks ([`Self::banded`]).
    pub band_pairs: bool,
    /// A trace that loses the tube looks on along its heading for where it shows
    /// again ([`Self::bridging`]).
    pub bridge_gaps: bool,
    /// Parallel lines each profile averages ([`PROFILE_LINES`], or
    /// [`LONG_PROFILE_LINES`] in a view read [`Self::along_longer`]).
    profile_lines: usize,
}

/// How a view was read where the trace found the tube: the rest of the frame (its
/// ends, its checks against the image) reads the view the same way.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    pub min_edge_gradient: f64,
    profile_lines: usize,
}

impl<'a> GreyView<'a> {
    /// How this view reads profiles and edges (not whether it reads bands).
    pub fn reading(&self) -> Reading {
        Reading {
            min_edge_gradient: self.min_edge_gradient,
            profile_lines: self.profile_lines,
        }
    }

    /// The same image read as `r` says.
    pub fn read_as(&self, r: Reading) -> Self {
        GreyView {
            min_edge_gradient: r.min_edge_gradient,
            profile_lines: r.profile_lines,
            ..*self
        }
    }

    /// The same image read for a tube of the other polarity: where the tube passes
    /// before something brighter than itself (clutter, a lit patch), its edges there
    /// are those of a dark tube on a bright ground.
    pub fn reversed(&self) -> Self {
        GreyView {
            polarity: match self.polarity {
                Polarity::Bright => Polarity::Dark,
                Polarity::Dark => Polarity::Bright,
            },
            ..*self
        }
    }

    /// A view of `data` (`w × h`) with the fixed edge threshold.
    pub fn new(data: &'a [u8], w: usize, h: usize, polarity: Polarity, tube_end: TubeEnd) -> Self {
        GreyView {
            data,
            w,
            h,
            polarity,
            tube_end,
            min_edge_gradient: super::edge::MIN_EDGE_GRADIENT,
            band_pairs: false,
            bridge_gaps: false,
            profile_lines: PROFILE_LINES,
        }
    }

    /// The same image with every profile averaged over a longer stretch along the
    /// axis: for a tube too dim in a noisy image for the edges of the usual
    /// profiles. Its [`Self::sensitive`] threshold is measured with these profiles,
    /// so it falls with their noise.
    pub fn along_longer(&self) -> Self {
        GreyView {
            profile_lines: LONG_PROFILE_LINES,
            ..*self
        }
    }

    /// The same image read also by the band between two edges too weak to count
    /// alone: for a tube whose edges the noise hides, where the edges alone find no
    /// tube or no end.
    pub fn banded(&self) -> Self {
        GreyView {
            band_pairs: true,
            ..*self
        }
    }

    /// The same image traced across stretches where the tube does not show: a
    /// tube before a background of its own grey (a gradient it crosses, a blotch)
    /// vanishes there and shows again past it.
    pub fn bridging(&self) -> Self {
        GreyView {
            bridge_gaps: true,
            ..*self
        }
    }

    /// The same image with the edge threshold its own noise allows
    /// ([`super::noise::min_edge_gradient`]): never stricter than the fixed one.
    pub fn sensitive(&self) -> Self {
        GreyView {
            min_edge_gradient: super::noise::min_edge_gradient(self),
            ..*self
        }
    }

    /// Inside the area where a bilinear sample has all four neighbours.
    fn inside(&self, p: Vector2<f64>) -> bool {
        p.x >= 0.0 && p.y >= 0.0 && p.x < (self.w - 1) as f64 && p.y < (self.h - 1) as f64
    }

    /// The bilinear sample at `p`, which must be [`Self::inside`], in the
    /// polarity's sense (a dark tube reads bright).
    fn sample_inside(&self, p: Vector2<f64>) -> f64 {
        // Clamped: a sample between two inside corners can round a hair outside.
        let (x, y) = (
            (p.x as usize).min(self.w - 2),
            (p.y as usize).min(self.h - 2),
        );
        let (a, b) = (p.x - x as f64, p.y - y as f64);
        let i = y * self.w + x;
        let g = |k: usize| self.data[k] as f64;
        let v = g(i) * (1.0 - a) * (1.0 - b)
            + g(i + 1) * a * (1.0 - b)
            + g(i + self.w) * (1.0 - a) * b
            + g(i + self.w + 1) * a * b;
        if self.polarity == Polarity::Dark {
            255.0 - v
        } else {
            v
        }
    }

    pub fn sample(&self, p: Vector2<f64>) -> Option<f64> {
        self.inside(p).then(|| self.sample_inside(p))
    }

    /// Averaged, smoothed profile across `dir_across` at `centre`, from −half to +half.
    pub(crate) fn profile(
        &self,
        centre: Vector2<f64>,
        along: Vector2<f64>,
        across: Vector2<f64>,
        half: f64,
    ) -> Option<Vec<f64>> {
        let n = (2.0 * half / PROFILE_STEP_PX).round() as usize + 1;
        let at =
            |k: usize, o: f64| centre + across * (-half + k as f64 * PROFILE_STEP_PX) + along * o;
        // The samples fill a parallelogram: with its four corners inside the image,
        // every sample is (the hot loop of the trace then checks nothing).
        let last = (self.profile_lines - 1) as f64 / 2.0;
        let first = -last;
        if ![at(0, first), at(0, last), at(n - 1, first), at(n - 1, last)]
            .into_iter()
            .all(|p| self.inside(p))
        {
            return None;
        }
        let mut out = vec![0.0; n];
        for k in 0..self.profile_lines {
            self.add_line(&mut out, at(0, first + k as f64), across * PROFILE_STEP_PX);
        }
        let lines = self.profile_lines as f64;
        for v in out.iter_mut() {
            *v = match self.polarity {
                Polarity::Bright => *v / lines,
                Polarity::Dark => 255.0 - *v / lines,
            };
        }
        Some(smooth(&out))
    }
}

impl GreyView<'_> {
    /// Adds to `out[k]` the bilinear sample (as the image has it) at `first + k ·
    /// step`, every point of which must be [`Self::inside`]. The points step in
    /// fixed point (2⁻²⁴ px, far below any edge's precision), so that the loop
    /// the trace spends most of its time in converts no float to an index.
    fn add_line(&self, out: &mut [f64], first: Vector2<f64>, step: Vector2<f64>) {
        let fixed = |v: f64| (v * ONE as f64).round() as i64;
        let (x, y) = (fixed(first.x), fixed(first.y));
        let (dx, dy) = (fixed(step.x), fixed(step.y));
        let (max_x, max_y) = (self.w as i64 - 2, self.h as i64 - 2);
        // The points lie on a line: with both ends on pixels that have all four
        // neighbours, so has every point between, and none needs clamping.
        let steps = out.len().saturating_sub(1) as i64;
        let clear = |v: i64, d: i64, max: i64| {
            let end = v + d * steps;
            v.min(end) >= 0 && (v.max(end) >> FRACTION_BITS) <= max
        };
        if clear(x, dx, max_x) && clear(y, dy, max_y) {
            self.add_clear_line(out, (x, y), (dx, dy));
        } else {
            self.add_clamped_line(out, (x, y), (dx, dy));
        }
    }

    /// [`Self::add_line`] where every point's pixel has all four neighbours.
    fn add_clear_line(&self, out: &mut [f64], first: (i64, i64), step: (i64, i64)) {
        let ((mut x, mut y), (dx, dy)) = (first, step);
        for acc in out.iter_mut() {
            let (a, b) = (x & FRACTION_MASK, y & FRACTION_MASK);
            let i = (y >> FRACTION_BITS) as usize * self.w + (x >> FRACTION_BITS) as usize;
            if let (Some(&[g00, g01]), Some(&[g10, g11])) = (
                self.data.get(i..i + 2),
                self.data.get(i + self.w..i + self.w + 2),
            ) {
                *acc += bilinear([g00, g01, g10, g11], a, b);
            }
            x += dx;
            y += dy;
        }
    }

    /// [`Self::add_line`] where a point may round a hair outside the pixels that
    /// have all four neighbours: each is clamped back onto them.
    fn add_clamped_line(&self, out: &mut [f64], first: (i64, i64), step: (i64, i64)) {
        let ((mut x, mut y), (dx, dy)) = (first, step);
        let (max_x, max_y) = (self.w as i64 - 2, self.h as i64 - 2);
        for acc in out.iter_mut() {
            let (xi, yi) = (
                (x >> FRACTION_BITS).clamp(0, max_x),
                (y >> FRACTION_BITS).clamp(0, max_y),
            );
            let (a, b) = (x - (xi << FRACTION_BITS), y - (yi << FRACTION_BITS));
            let i = yi as usize * self.w + xi as usize;
            if let (Some(&[g00, g01]), Some(&[g10, g11])) = (
                self.data.get(i..i + 2),
                self.data.get(i + self.w..i + self.w + 2),
            ) {
                *acc += bilinear([g00, g01, g10, g11], a, b);
            }
            x += dx;
            y += dy;
        }
    }
}

/// The bilinear blend of a 2×2 neighbourhood (row-major) at fixed-point offsets
/// `a` across and `b` down it.
fn bilinear(g: [u8; 4], a: i64, b: i64) -> f64 {
    let g = g.map(i64::from);
    let upper = g[0] * (ONE - a) + g[1] * a;
    let lower = g[2] * (ONE - a) + g[3] * a;
    (upper * (ONE - b) + lower * b) as f64 * (1.0 / (ONE * ONE) as f64)
}

/// Fractional bits of [`GreyView::add_line`]'s fixed-point positions.
const FRACTION_BITS: u32 = 24;
/// One pixel in those fixed-point positions, and the mask of its fraction.
const ONE: i64 = 1 << FRACTION_BITS;
const FRACTION_MASK: i64 = ONE - 1;

/// [1 4 6 4 1]/16 binomial smoothing (σ ≈ 1 sample = 0.5 px).
pub(crate) fn smooth(v: &[f64]) -> Vec<f64> {
    let n = v.len();
    let tap = |a: f64, b: f64, c: f64, d: f64, e: f64| (a + 4.0 * b + 6.0 * c + 4.0 * d + e) / 16.0;
    // Ends replicated; the interior through windows (no index to clamp).
    let edge = |i: usize| {
        let g = |d: isize| v[(i as isize + d).clamp(0, n as isize - 1) as usize];
        tap(g(-2), g(-1), g(0), g(1), g(2))
    };
    if n < 5 {
        return (0..n).map(edge).collect();
    }
    let mut out = Vec::with_capacity(n);
    out.extend((0..2).map(edge));
    out.extend(v.windows(5).map(|w| tap(w[0], w[1], w[2], w[3], w[4])));
    out.extend((n - 2..n).map(edge));
    out
}

/// Index of the extreme of the derivative in `lo..hi`, refined by a parabola; returns
/// (position in samples, derivative per px).
pub(crate) fn extreme(d: &[f64], lo: usize, hi: usize, maximum: bool) -> Option<(f64, f64)> {
    if hi <= lo + 2 || hi > d.len() {
        return None;
    }
    let sign = if maximum { 1.0 } else { -1.0 };
    let (mut bi, mut bv) = (lo, f64::MIN);
    for (i, v) in d.iter().enumerate().take(hi).skip(lo) {
        if sign * v > bv {
            bv = sign * v;
            bi = i;
        }
    }
    if bi == 0 || bi + 1 >= d.len() {
        return Some((bi as f64, bv / PROFILE_STEP_PX));
    }
    let off = parabola_offset(sign * d[bi - 1], bv, sign * d[bi + 1]);
    Some((bi as f64 + off, bv / PROFILE_STEP_PX))
}

/// Sub-pixel offset (−0.5…0.5 samples) of the peak of `a, b, c` by a parabola.
pub(crate) fn parabola_offset(a: f64, b: f64, c: f64) -> f64 {
    let den = a - 2.0 * b + c;
    if den.abs() > 1e-12 {
        (0.5 * (a - c) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// Central differences (per sample); 0 at both ends.
pub(crate) fn derivative(p: &[f64]) -> Vec<f64> {
    let n = p.len();
    (0..n)
        .map(|i| {
            if i == 0 || i + 1 == n {
                0.0
            } else {
                (p[i + 1] - p[i - 1]) / 2.0
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn a_line_clear_of_the_border_reads_as_the_clamped_line_does() {
        let (w, h) = (64, 48);
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let data: Vec<u8> = (0..w * h).map(|_| rng.gen::<u8>()).collect();
        let img = GreyView::new(&data, w, h, Polarity::Bright, TubeEnd::Free);
        let fixed = |v: f64| (v * ONE as f64).round() as i64;
        for _ in 0..200 {
            let first = (
                fixed(rng.gen_range(5.0..55.0)),
                fixed(rng.gen_range(5.0..40.0)),
            );
            let a = rng.gen_range(0.0..std::f64::consts::TAU);
            let step = (fixed(0.5 * a.cos()), fixed(0.5 * a.sin()));
            let (mut clear, mut clamped) = (vec![0.0; 9], vec![0.0; 9]);
            img.add_clear_line(&mut clear, first, step);
            img.add_clamped_line(&mut clamped, first, step);
            assert_eq!(clear, clamped);
        }
        // A line on the last column, whose pixels have no right neighbour: clamped
        // onto the column before, with the full fraction it reads the last column.
        let mut out = vec![0.0; 5];
        let x = (w - 1) as f64;
        img.add_line(&mut out, Vector2::new(x, 3.0), Vector2::new(0.0, 1.0));
        for (k, v) in out.iter().enumerate() {
            let want = data[(3 + k) * w + w - 1] as f64;
            assert!((v - want).abs() < 1e-4, "{v} vs {want} at {k}");
        }
    }

    #[test]
    fn a_fixed_point_profile_matches_bilinear_samples_in_floating_point() {
        let (w, h) = (97, 61);
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let data: Vec<u8> = (0..w * h).map(|_| rng.gen::<u8>()).collect();
        for polarity in [Polarity::Bright, Polarity::Dark] {
            let img = GreyView::new(&data, w, h, polarity, TubeEnd::Free);
            for _ in 0..50 {
                let centre = Vector2::new(rng.gen_range(25.0..70.0), rng.gen_range(20.0..40.0));
                let a = rng.gen_range(0.0..std::f64::consts::TAU);
                let along = Vector2::new(a.cos(), a.sin());
                let across = Vector2::new(-along.y, along.x);
                let half = rng.gen_range(3.0..15.0);
                let got = img.profile(centre, along, across, half).unwrap();
                // The same profile from floating-point samples, averaged and smoothed.
                let n = (2.0 * half / PROFILE_STEP_PX).round() as usize + 1;
                let raw: Vec<f64> = (0..n)
                    .map(|k| {
                        // Three lines, 1 px apart along the axis.
                        [-1.0, 0.0, 1.0]
                            .iter()
                            .map(|o: &f64| {
                                let p = centre
                                    + across * (-half + k as f64 * PROFILE_STEP_PX)
                                    + along * *o;
                                img.sample(p).unwrap()
                            })
                            .sum::<f64>()
                            / 3.0
                    })
                    .collect();
                let want = smooth(&raw);
                // Rounding the start and the step to 2⁻²⁴ px moves the last of 61 samples by
                // under 31 · 2⁻²⁴ px: 5e-4 grey where the grey changes by 255 per px.
                for (g, e) in got.iter().zip(&want) {
                    assert!((g - e).abs() < 1e-3, "{g} vs {e}");
                }
            }
        }
    }
}
