//! The trace: station after station along the tube from the projected base, each a
//! profile across the predicted axis whose two edges (or, where one is lost, one
//! edge) place the next centre; then the end search past the last station.

use super::edge::tube_edge;
use super::end::{find_end, EndSearch, TIP_REACH_WIDTHS};
use super::profile::{derivative, parabola_offset, GreyView, TubeEnd, PROFILE_STEP_PX};
use super::{BeyondStation, Centreline, Edge, TraceFailure};
use nalgebra::Vector2;

/// A pair is lopsided when its weaker edge has less than this fraction of the
/// stronger's gradient and lies more than this fraction of the width (and twice as
/// far as the stronger) off its predicted place: the stronger edge then places the
/// station alone.
const LOPSIDED_GRADIENT: f64 = 0.35;
const LOPSIDED_OFFSET: f64 = 0.1;
/// One-edge stations: at most this many in a row, the edge within this fraction of
/// the width of where it is predicted.
const MAX_SINGLE_RUN: usize = 100;
const SINGLE_EDGE_TOL_WIDTHS: f64 = 0.15;
/// Each edge of a pair within this fraction of the width of its predicted place.
const PAIR_EDGE_TOL_WIDTHS: f64 = 0.22;
/// Accepted width relative to the running width: a tube changes width slowly.
const WIDTH_RANGE: (f64, f64) = (0.6, 1.5);
/// Largest change of the running width per station (fraction).
const WIDTH_DRIFT: f64 = 0.01;
/// The walk from a gradient peak to the outline ends this far (tube widths) outside
/// the edge's predicted place.
const OUTER_REACH_WIDTHS: f64 = 0.1;
/// Stations near the base that set the tube's reference contrast, and the fraction of
/// it below which the tube's end is taken as faded.
const FADE_REFERENCE_STATIONS: usize = 10;
const FADE_FRACTION: f64 = 0.2;
/// A fall of the contrast below this fraction of the median over the paired
/// stations just before ends the tube ([`dim_run_start`]).
const DROP_FRACTION: f64 = 0.35;
const DROP_REFERENCE_STATIONS: usize = 5;
/// In a view read by its bands ([`GreyView::banded`]), a station where neither edge
/// reaches the image's threshold is still the tube's where a band of the running
/// width, placed where it best matches the profile ([`band_centre`]), stands clear
/// of both flanks by this many times the threshold (grey, per grey/px of it): noise
/// makes a weak edge alone, not a band whose mean over ≈ 100 pixels stands clear of
/// its flanks'.
const DIM_CONTRAST_GRADIENTS: f64 = 1.5;
/// … and with a contrast within this factor of the tube's recent one, either way.
const DIM_LIKE_THE_TUBE: f64 = 0.6;
/// Only on a tube that is dim: one whose paired stations so far (the last
/// [`DIM_REFERENCE_STATIONS`]) have a median contrast under this many times the
/// threshold. A blurred step's gradient peaks at about a third of its height, so a
/// brighter tube's edges clear the threshold, and a station where both fall short is
/// a crossing or a shadow, not the tube.
const DIM_TUBE_GRADIENTS: f64 = 4.0;
const DIM_REFERENCE_STATIONS: usize = 10;
/// Samples on either side of each edge that the band's match sums (1.5 px: the
/// blurred step's rise).
const BAND_EDGE_SAMPLES: usize = 3;
/// Stations without edges skipped in a row (the mount's face below the base, a
/// highlight or a crossing clutter edge along the body) before the trace ends.
const MAX_MISSES: usize = 2;
/// In a view read across gaps ([`GreyView::bridging`]): how far past the last
/// station (tube widths) the tube is looked for, how many stations in a row must
/// show it, and how many gaps one trace crosses.
const BRIDGE_WIDTHS: f64 = 4.0;
const BRIDGE_CONFIRM: usize = 3;
const MAX_BRIDGES: usize = 2;

/// An edge found in a profile: position (samples) and gradient (grey/px).
type Found = (f64, f64);

/// What one profile across the predicted axis shows.
enum Station {
    /// Both edges, each near its place, a tube's width apart: positions (samples),
    /// width (px) and gradients.
    Pair {
        a: f64,
        b: f64,
        width_px: f64,
        ga: f64,
        gb: f64,
    },
    /// One edge where predicted: position (samples), gradient, and its side (−1 the
    /// edge before the centre, +1 after).
    Single {
        at: f64,
        gradient: f64,
        side: f64,
    },
    /// Two edges a tube's width apart around something darker than its surround
    /// (for a bright tube): not tube but what lies past its end, a cap or marker of
    /// another colour.
    Reversed,
    Miss,
}

/// A profile's frame: where its samples lie and where the edges are predicted.
struct Profile {
    samples: Vec<f64>,
    /// Half its length (px): sample 0 lies `half` before the predicted centre.
    half: f64,
    /// The predicted centre and half-width (samples).
    mid: f64,
    half_w: f64,
}

/// The trace so far.
struct TraceState {
    points: Vec<Vector2<f64>>,
    widths: Vec<f64>,
    edges: Vec<[Edge; 2]>,
    /// Running tube width (px).
    width: f64,
    along: Vector2<f64>,
    /// The heading after the last station with both edges: the end search from that
    /// station looks along it, not along where one-edge stations turned after it.
    along_paired: Vector2<f64>,
    pos: Vector2<f64>,
    left_image: bool,
    misses: usize,
    last_bg: f64,
    /// Tube minus background grey at every station (NaN at one-edge stations).
    contrasts: Vec<f64>,
    singles_run: usize,
    /// Where the trailing run of stations read before a brighter ground (reversed
    /// edges) begins, and the background before it: a run the tube does not come
    /// out of may be clutter past the end, and is kept aside as one-edge stations
    /// are ([`Self::finish`]).
    reversed_from: Option<(usize, f64)>,
}

/// Traces from `start` (just below the base, px) along `dir` (unit) with the
/// expected tube width `width_px`; `step_px` between stations.
pub fn trace(
    img: &GreyView,
    start: Vector2<f64>,
    dir: Vector2<f64>,
    width_px: f64,
    step_px: f64,
    max_stations: usize,
) -> Result<Centreline, TraceFailure> {
    if img.sample(start).is_none() {
        return Err(TraceFailure::BaseNotInView);
    }
    let along = dir.normalize();
    let mut s = TraceState {
        points: Vec::new(),
        widths: Vec::new(),
        edges: Vec::new(),
        width: width_px,
        along,
        along_paired: along,
        pos: start,
        left_image: false,
        misses: 0,
        last_bg: f64::NAN,
        contrasts: Vec::new(),
        singles_run: 0,
        reversed_from: None,
    };
    let mut bridges = 0;
    for _ in 0..max_stations {
        let across = Vector2::new(-s.along.y, s.along.x);
        let Some(p) = s.profile_at(img, s.pos, across) else {
            s.left_image = true;
            break;
        };
        // A free end has nothing past it that a tube's width of darker ground
        // between brighter would be, a cap does (see `Station::Reversed`).
        let ground_may_reverse = img.tube_end == TubeEnd::Free;
        match s.classify(
            &p,
            img.min_edge_gradient,
            img.band_pairs,
            ground_may_reverse,
        ) {
            Station::Single { at, gradient, side } => {
                s.place_single(&p, across, at, gradient, side, step_px)
            }
            Station::Pair {
                a,
                b,
                width_px,
                ga,
                gb,
            } => s.place_pair(&p, across, (a, ga), (b, gb), width_px, step_px),
            // Past the first stations (the mount's face may look like anything) a
            // reversed pair is beyond the tube's end: going on through it would trace
            // whatever lies past the cap.
            Station::Reversed if s.points.len() >= 3 => break,
            Station::Reversed | Station::Miss => {
                s.misses += 1;
                s.pos += s.along * step_px;
                if s.misses > MAX_MISSES {
                    // The bridge's search is looked at only while gaps remain.
                    let resume = (bridges < MAX_BRIDGES)
                        .then(|| s.bridge(img, step_px))
                        .flatten();
                    let Some(resume) = resume else { break };
                    bridges += 1;
                    s.pos = resume;
                    s.misses = 0;
                }
            }
        }
    }
    s.finish(img, step_px)
}

impl TraceState {
    /// The profile across the heading at `pos`. Edges sit at ±w/2; ±0.85 w leaves
    /// room for the prediction to be off by a third of the width. `None` where it
    /// leaves the image.
    fn profile_at(
        &self,
        img: &GreyView,
        pos: Vector2<f64>,
        across: Vector2<f64>,
    ) -> Option<Profile> {
        let half = self.width * 0.85;
        let samples = img.profile(pos, self.along, across, half)?;
        Some(Profile {
            mid: (samples.len() / 2) as f64,
            half_w: self.width / 2.0 / PROFILE_STEP_PX,
            samples,
            half,
        })
    }

    /// Where the tube shows again past a stretch where it does not (only in a view
    /// that [`GreyView::bridging`] reads): within [`BRIDGE_WIDTHS`] along the
    /// heading, the first place from which [`BRIDGE_CONFIRM`] stations in a row show
    /// both edges, each where the running width and the heading put them. `None`
    /// before the tube is under way, or where nothing resumes it.
    fn bridge(&self, img: &GreyView, step_px: f64) -> Option<Vector2<f64>> {
        if !img.bridge_gaps || self.points.len() < 3 {
            return None;
        }
        let across = Vector2::new(-self.along.y, self.along.x);
        let pair_at = |pos: Vector2<f64>| -> Option<Vector2<f64>> {
            let p = self.profile_at(img, pos, across)?;
            let reverse = img.tube_end == TubeEnd::Free;
            match self.classify(&p, img.min_edge_gradient, img.band_pairs, reverse) {
                Station::Pair { a, b, .. } => {
                    Some(pos + across * (-p.half + (a + b) / 2.0 * PROFILE_STEP_PX))
                }
                _ => None,
            }
        };
        let reach = (BRIDGE_WIDTHS * self.width / step_px).ceil() as usize;
        (0..reach).find_map(|k| {
            let first = self.pos + self.along * (k as f64 * step_px);
            let mut at = pair_at(first)?;
            for _ in 1..BRIDGE_CONFIRM {
                at = pair_at(at + self.along * step_px)?;
            }
            Some(first)
        })
    }

    /// Reads one profile: a pair of edges where both are predicted (rising edge
    /// before the centre, falling after it for a bright tube; each the significant
    /// extremum nearest its place, so that a shading ramp inside a side-lit tube is
    /// not taken for its edge), else one edge where predicted, else nothing.
    /// `min_gradient` (grey/px) is the image's edge threshold.
    fn classify(
        &self,
        p: &Profile,
        min_gradient: f64,
        band_pairs: bool,
        ground_may_reverse: bool,
    ) -> Station {
        let d = derivative(&p.samples);
        let (mid, half_w, width) = (p.mid, p.half_w, self.width);
        // How far outside its predicted place an edge may be taken (samples).
        let reach = OUTER_REACH_WIDTHS * width / PROFILE_STEP_PX;
        let near_a = tube_edge(&d, mid - half_w, reach, true, min_gradient);
        let near_b = tube_edge(&d, mid + half_w, reach, false, min_gradient);
        let pair = near_a.zip(near_b).and_then(|((a, ga), (b, gb))| {
            let w = (b - a) * PROFILE_STEP_PX;
            // Once the trace is under way, each edge near where it is predicted: an
            // edge of clutter beside the tube would otherwise widen it step by step.
            let tol = PAIR_EDGE_TOL_WIDTHS * width / PROFILE_STEP_PX;
            let placed = self.points.len() < 3
                || ((a - (mid - half_w)).abs() <= tol && (b - (mid + half_w)).abs() <= tol);
            let good = ga >= min_gradient
                && gb >= min_gradient
                && placed
                && w >= WIDTH_RANGE.0 * width
                && w <= WIDTH_RANGE.1 * width;
            good.then_some((a, b, w, ga, gb))
        });
        if pair.is_some_and(|(a, b, ..)| pair_levels(&p.samples, a, b).reversed) {
            return Station::Reversed;
        }
        // No pair of the tube's polarity: the tube may pass before something
        // brighter than itself (a blob of clutter, a lit patch), its edges reversed
        // and its middle darker than both sides. Both edges must be at their
        // predicted places, a tube's width apart, once the trace is under way.
        if pair.is_none() && ground_may_reverse {
            if let Some(station) = self.reversed_ground_pair(p, &d, reach, min_gradient) {
                return station;
            }
        }
        let lopsided = pair.is_some_and(|(a, b, _, ga, gb)| lopsided(p, width, (a, ga), (b, gb)));
        match pair.filter(|_| !lopsided) {
            Some((a, b, width_px, ga, gb)) => Station::Pair {
                a,
                b,
                width_px,
                ga,
                gb,
            },
            None if self.singles_run < MAX_SINGLE_RUN => {
                match single(p, width, near_a, near_b, lopsided, min_gradient) {
                    Some((f, side)) => Station::Single {
                        at: f.0,
                        gradient: f.1,
                        side,
                    },
                    None if band_pairs => self.dim_pair(p, &d, min_gradient),
                    None => Station::Miss,
                }
            }
            None if band_pairs => self.dim_pair(p, &d, min_gradient),
            None => Station::Miss,
        }
    }

    /// Both edges reversed at their predicted places (see [`Self::classify`]).
    fn reversed_ground_pair(
        &self,
        p: &Profile,
        d: &[f64],
        reach: f64,
        min_gradient: f64,
    ) -> Option<Station> {
        if self.points.len() < 3 {
            return None;
        }
        let (mid, half_w, width) = (p.mid, p.half_w, self.width);
        let (a, ga) = tube_edge(d, mid - half_w, reach, false, min_gradient)?;
        let (b, gb) = tube_edge(d, mid + half_w, reach, true, min_gradient)?;
        let tol = PAIR_EDGE_TOL_WIDTHS * width / PROFILE_STEP_PX;
        let w = (b - a) * PROFILE_STEP_PX;
        let good = ga >= min_gradient
            && gb >= min_gradient
            && (a - (mid - half_w)).abs() <= tol
            && (b - (mid + half_w)).abs() <= tol
            && w >= WIDTH_RANGE.0 * width
            && w <= WIDTH_RANGE.1 * width
            && pair_levels(&p.samples, a, b).reversed;
        good.then_some(Station::Pair {
            a,
            b,
            width_px: w,
            ga,
            gb,
        })
    }

    /// A pair below the edge threshold read by the band between its edges
    /// ([`DIM_CONTRAST_GRADIENTS`]), or a miss.
    fn dim_pair(&self, p: &Profile, d: &[f64], min_gradient: f64) -> Station {
        let recent = self.recent_contrast();
        if recent.is_some_and(|c| c >= DIM_TUBE_GRADIENTS * min_gradient) {
            return Station::Miss;
        }
        let (mid, half_w, width) = (p.mid, p.half_w, self.width);
        let tol = PAIR_EDGE_TOL_WIDTHS * width / PROFILE_STEP_PX;
        let Some(centre) = band_centre(&p.samples, mid, half_w, tol) else {
            return Station::Miss;
        };
        let (a, b) = (centre - half_w, centre + half_w);
        let slope = |x: f64| d[(x.round().max(0.0) as usize).min(d.len() - 1)] / PROFILE_STEP_PX;
        let (ga, gb) = (slope(a), -slope(b));
        if ga >= min_gradient || gb >= min_gradient {
            // One edge is clear of the threshold and the other is not where a tube's
            // would be: a limb the light leaves dark, which the one-edge station reads.
            return Station::Miss;
        }
        let levels = pair_levels(&p.samples, a, b);
        // As bright as the tube so far: past its end, dimmer clutter would carry the
        // trace on, and brighter clutter touching it would too.
        let like_the_tube = recent.is_none_or(|c| {
            levels.contrast >= DIM_LIKE_THE_TUBE * c && levels.contrast * DIM_LIKE_THE_TUBE <= c
        });
        if like_the_tube && levels.above_both_flanks >= DIM_CONTRAST_GRADIENTS * min_gradient {
            Station::Pair {
                a,
                b,
                width_px: width,
                ga: ga.max(0.0),
                gb: gb.max(0.0),
            }
        } else {
            Station::Miss
        }
    }

    /// The median contrast of the last [`DIM_REFERENCE_STATIONS`] paired stations
    /// (grey), if any.
    fn recent_contrast(&self) -> Option<f64> {
        let mut recent: Vec<f64> = self
            .contrasts
            .iter()
            .rev()
            .filter(|c| !c.is_nan())
            .take(DIM_REFERENCE_STATIONS)
            .copied()
            .collect();
        if recent.is_empty() {
            return None;
        }
        let mid = recent.len() / 2;
        Some(*recent.select_nth_unstable_by(mid, f64::total_cmp).1)
    }

    /// A one-edge station: the centre half the running width inside the edge found;
    /// the lost edge is placed where the width puts it, with gradient 0.
    fn place_single(
        &mut self,
        p: &Profile,
        across: Vector2<f64>,
        t: f64,
        g: f64,
        side: f64,
        step_px: f64,
    ) {
        self.misses = 0;
        self.singles_run += 1;
        self.contrasts.push(f64::NAN);
        let at = -p.half + t * PROFILE_STEP_PX;
        let centre = self.pos + across * (at - side * self.width / 2.0);
        let found = Edge {
            px: self.pos + across * at,
            gradient: g,
            side,
        };
        let lost = Edge {
            px: centre + across * (-side * self.width / 2.0),
            gradient: 0.0,
            side: -side,
        };
        self.points.push(centre);
        self.edges.push(if side < 0.0 {
            [found, lost]
        } else {
            [lost, found]
        });
        self.widths.push(self.width);
        self.along = heading(&self.points, self.along);
        self.pos = centre + self.along * step_px;
    }

    /// A station with both edges: the centre at their midpoint; the local background
    /// and the tube's contrast are read off the profile; the running width follows
    /// the measured one slowly.
    fn place_pair(
        &mut self,
        p: &Profile,
        across: Vector2<f64>,
        (a, ga): Found,
        (b, gb): Found,
        w: f64,
        step_px: f64,
    ) {
        self.singles_run = 0;
        self.misses = 0;
        let c = -p.half + (a + b) / 2.0 * PROFILE_STEP_PX;
        let centre = self.pos + across * c;
        let levels = pair_levels(&p.samples, a, b);
        if !levels.reversed {
            self.reversed_from = None;
        } else if self.reversed_from.is_none() {
            self.reversed_from = Some((self.points.len(), self.last_bg));
        }
        self.last_bg = levels.background;
        // Before a ground brighter than itself the tube stands out as much the
        // other way: its contrast's size is what a fade or a fall is judged by.
        self.contrasts.push(if levels.reversed {
            -levels.contrast
        } else {
            levels.contrast
        });
        self.points.push(centre);
        self.edges.push([
            Edge {
                px: self.pos + across * (-p.half + a * PROFILE_STEP_PX),
                gradient: ga,
                side: -1.0,
            },
            Edge {
                px: self.pos + across * (-p.half + b * PROFILE_STEP_PX),
                gradient: gb,
                side: 1.0,
            },
        ]);
        self.widths.push(w);
        // A tube's image width changes slowly (perspective only): clutter touching an
        // edge must not widen it step by step.
        self.width = (0.8 * self.width + 0.2 * w).clamp(
            self.width * (1.0 - WIDTH_DRIFT),
            self.width * (1.0 + WIDTH_DRIFT),
        );
        self.along = heading(&self.points, self.along);
        self.along_paired = self.along;
        self.pos = centre + self.along * step_px;
    }

    /// Takes the stations from index `from` on out of the trace, in order.
    fn split_off_stations(&mut self, from: usize) -> Vec<BeyondStation> {
        let centres = self.points.split_off(from);
        let edges = self.edges.split_off(from);
        let widths = self.widths.split_off(from);
        self.contrasts.truncate(from);
        centres
            .into_iter()
            .zip(edges)
            .zip(widths)
            .map(|((centre, edges), width_px)| BeyondStation {
                centre,
                edges,
                width_px,
            })
            .collect()
    }

    /// The trace ends on a station with both edges: one-edge stations after the last
    /// of those may follow clutter beyond the tip. They are kept aside: a limb the
    /// light leaves as dark as the background also ends in one-edge stations, and
    /// there they are the tube, with its end beyond them. Then the end face is
    /// searched past the last centre, and past the kept-aside stations.
    fn finish(mut self, img: &GreyView, step_px: f64) -> Result<Centreline, TraceFailure> {
        let one_edge = |e: &[Edge; 2]| e[0].gradient == 0.0 || e[1].gradient == 0.0;
        let paired_end = self
            .edges
            .iter()
            .rposition(|e| !one_edge(e))
            .map_or(0, |i| i + 1);
        let mut beyond = self.split_off_stations(paired_end);
        if let Some((k, bg)) = self.reversed_from.filter(|(k, _)| *k < self.points.len()) {
            let mut run = self.split_off_stations(k);
            run.append(&mut beyond);
            beyond = run;
            self.last_bg = bg;
        }
        // A sudden fall of the contrast to a fraction of the tube's is not tube but
        // what ends it: an end face seen from its front, dim, whose outline still
        // gives a pair of edges. Those stations are kept aside as well: the end is
        // searched past the bright body and past them, and the views decide.
        if let Some(j) = dim_run_start(&self.contrasts) {
            let mut dim = self.split_off_stations(j);
            dim.append(&mut beyond);
            beyond = dim;
        }
        if self.points.len() < 3 {
            return Err(TraceFailure::NoCatheter);
        }
        let last = self.points[self.points.len() - 1];
        let mut tip = None;
        let mut tip_beyond = None;
        // A tube that fades into its background towards the end (lit from behind, or
        // turning away from the light) has no end we can trust: its outline dissolves
        // before the tube does.
        let paired: Vec<f64> = self
            .contrasts
            .iter()
            .copied()
            .filter(|c| !c.is_nan())
            .collect();
        if !self.left_image && !faded(&paired) {
            let (width, bg) = (self.width, self.last_bg);
            let back = width * 0.8;
            let reach = width * TIP_REACH_WIDTHS + step_px;
            match find_end(img, last, self.along_paired, width, bg, back, reach) {
                EndSearch::Found(t) => tip = Some(t),
                EndSearch::OutOfImage => self.left_image = true,
                EndSearch::NotFound => {}
            }
            if let Some(b) = beyond.last() {
                if let EndSearch::Found(t) =
                    find_end(img, b.centre, self.along, width, bg, back, reach)
                {
                    tip_beyond = Some(t);
                }
            }
        }
        Ok(Centreline {
            points: self.points,
            widths_px: self.widths,
            edges: self.edges,
            beyond,
            tip_beyond,
            tip,
            left_image: self.left_image,
            background_grey: self.last_bg,
            width_px: self.width,
        })
    }
}

/// The grey levels a pair of edges encloses and lies in.
struct PairLevels {
    /// The middle's mean above the brighter of the two ends' (see `background`).
    above_both_flanks: f64,
    /// Mean of the profile's three outermost samples at each end.
    background: f64,
    /// Mean over the middle half between the edges (not its centre sample alone,
    /// which a specular highlight can dominate), minus the background.
    contrast: f64,
    /// The middle is darker than both sides: not a bright tube, whatever its edges
    /// (a tube crossing bright clutter is still brighter than one side).
    reversed: bool,
}

/// The centre (samples) within `tol` of `mid` where a band `2 half_w` wide best
/// matches the profile `prof`: the rise onto it and the fall off it, each summed
/// over [`BAND_EDGE_SAMPLES`] on either side of its edge, both at once — every
/// sample near both edges votes, where a gradient peak is one noisy sample.
/// `None` when the band's edges leave the profile.
fn band_centre(prof: &[f64], mid: f64, half_w: f64, tol: f64) -> Option<f64> {
    let n = prof.len() as isize;
    let k = BAND_EDGE_SAMPLES as isize;
    let score = |c: isize| -> Option<f64> {
        let (a, b) = (c - half_w.round() as isize, c + half_w.round() as isize);
        if a - k < 0 || b + k >= n {
            return None;
        }
        let s = |i: isize| prof[i as usize];
        Some(
            (1..=k)
                .map(|j| (s(a + j) - s(a - j)) + (s(b - j) - s(b + j)))
                .sum::<f64>(),
        )
    };
    let (lo, hi) = ((mid - tol).ceil() as isize, (mid + tol).floor() as isize);
    let mut best: Option<(isize, f64)> = None;
    for c in lo..=hi {
        if let Some(v) = score(c) {
            if best.is_none_or(|b| v > b.1) {
                best = Some((c, v));
            }
        }
    }
    let (c, v) = best?;
    let off = match (score(c - 1), score(c + 1)) {
        (Some(l), Some(r)) if c > lo && c < hi => parabola_offset(l, v, r),
        _ => 0.0,
    };
    Some(c as f64 + off)
}

/// The levels of a profile `prof` with edges at samples `a` < `b`.
fn pair_levels(prof: &[f64], a: f64, b: f64) -> PairLevels {
    let n = prof.len();
    let (before, after) = (
        prof[..3].iter().sum::<f64>() / 3.0,
        prof[n - 3..].iter().sum::<f64>() / 3.0,
    );
    let background = (before + after) / 2.0;
    let (ia, ib) = ((a + (b - a) * 0.25) as usize, (a + (b - a) * 0.75) as usize);
    let ib = ib.min(n - 1);
    let inner = &prof[ia.min(ib)..=ib];
    let mean = inner.iter().sum::<f64>() / inner.len() as f64;
    PairLevels {
        above_both_flanks: mean - before.max(after),
        background,
        contrast: mean - background,
        reversed: mean < before.min(after),
    }
}

/// A pair whose weak edge is a fraction of the strong one and lies off its
/// predicted place while the strong one does not: the weak edge is a shading ramp or
/// noise beside a limb the light leaves as dark as the background, and the midpoint
/// would drag the trace off the tube; the strong edge places the station alone.
/// (Both off alike: the width is still being learnt.)
fn lopsided(p: &Profile, width: f64, (a, ga): Found, (b, gb): Found) -> bool {
    let off_a = (a - (p.mid - p.half_w)).abs() * PROFILE_STEP_PX;
    let off_b = (b - (p.mid + p.half_w)).abs() * PROFILE_STEP_PX;
    let (weak_off, strong_off) = if ga < gb {
        (off_a, off_b)
    } else {
        (off_b, off_a)
    };
    ga.min(gb) < LOPSIDED_GRADIENT * ga.max(gb)
        && weak_off > LOPSIDED_OFFSET * width
        && weak_off > 2.0 * strong_off
}

/// No pair: one edge where predicted still places the station (the other lost
/// against clutter as bright as the tube, or reversed by it, or a limb the light
/// leaves as dark as the background) — from the first station on: there the
/// prediction is the calibrated base's own projection. Both there but not a tube's
/// width apart: the stronger of a lopsided pair, else the one nearer its place.
/// Returns the edge and its side (−1 before the centre, +1 after).
fn single(
    p: &Profile,
    width: f64,
    near_a: Option<Found>,
    near_b: Option<Found>,
    lopsided: bool,
    min_gradient: f64,
) -> Option<(Found, f64)> {
    let (mid, half_w) = (p.mid, p.half_w);
    let tol = SINGLE_EDGE_TOL_WIDTHS * width / PROFILE_STEP_PX;
    let a = near_a.filter(|(a, g)| *g >= min_gradient && (a - (mid - half_w)).abs() <= tol);
    let b = near_b.filter(|(b, g)| *g >= min_gradient && (b - (mid + half_w)).abs() <= tol);
    match (a, b) {
        (Some(a), Some(b)) => {
            let a_first = if lopsided {
                a.1 >= b.1
            } else {
                (a.0 - (mid - half_w)).abs() <= (b.0 - (mid + half_w)).abs()
            };
            Some(if a_first { (a, -1.0) } else { (b, 1.0) })
        }
        (Some(a), None) => Some((a, -1.0)),
        (None, Some(b)) => Some((b, 1.0)),
        (None, None) => None,
    }
}

/// Where the trace's last stations begin a sudden fall of the contrast: the first
/// paired station with less than [`DROP_FRACTION`] of the median of the
/// [`DROP_REFERENCE_STATIONS`] paired stations before it, after which no paired
/// station rises above that fraction again. A tube fading slowly (turning from the
/// light) never falls that far in a few stations: [`faded`] judges it.
fn dim_run_start(contrasts: &[f64]) -> Option<usize> {
    let paired: Vec<(usize, f64)> = contrasts
        .iter()
        .enumerate()
        .filter(|(_, c)| !c.is_nan())
        .map(|(k, c)| (k, *c))
        .collect();
    for (i, &(k, c)) in paired.iter().enumerate().skip(DROP_REFERENCE_STATIONS) {
        let mut before: Vec<f64> = paired[i - DROP_REFERENCE_STATIONS..i]
            .iter()
            .map(|p| p.1)
            .collect();
        let mid = before.len() / 2;
        let reference = *before.select_nth_unstable_by(mid, f64::total_cmp).1;
        let cut = DROP_FRACTION * reference;
        if reference > 0.0 && c < cut && paired[i..].iter().all(|p| p.1 < cut) {
            return Some(k);
        }
    }
    None
}

/// The tube's contrast at its last three paired stations has fallen below
/// [`FADE_FRACTION`] of its median over the first [`FADE_REFERENCE_STATIONS`].
fn faded(contrasts: &[f64]) -> bool {
    let k = contrasts.len();
    let mut first: Vec<f64> = contrasts[..k.min(FADE_REFERENCE_STATIONS)].to_vec();
    let mid = first.len() / 2;
    let reference = if first.is_empty() {
        0.0
    } else {
        *first.select_nth_unstable_by(mid, f64::total_cmp).1
    };
    let end = contrasts[k.saturating_sub(3)..].iter().sum::<f64>() / k.min(3).max(1) as f64;
    reference > 0.0 && end < FADE_FRACTION * reference
}

/// The trace's direction: from the centre three stations back to the newest one
/// (steadier than the last step), or `along` while there are too few.
fn heading(points: &[Vector2<f64>], along: Vector2<f64>) -> Vector2<f64> {
    let k = points.len();
    if k < 4 {
        return along;
    }
    (points[k - 1] - points[k - 4])
        .try_normalize(1e-9)
        .unwrap_or(along)
}

#[cfg(test)]
mod tests {
    use super::super::profile::{Polarity, TubeEnd};
    use super::*;

    #[test]
    fn a_tube_that_loses_its_contrast_towards_the_end_has_faded() {
        let steady: Vec<f64> = vec![40.0; 30];
        assert!(!faded(&steady));
        let mut fading = steady.clone();
        fading.extend([10.0, 6.0, 5.0, 4.0]);
        assert!(faded(&fading));
    }

    /// An end face seen from its front: the contrast falls from ≈ 130 to ≈ 10 within
    /// two stations; the run starts at the first dim station (one-edge stations in
    /// it included). A tube fading by 10 % a station is no such run.
    #[test]
    fn a_sudden_fall_of_the_contrast_starts_a_dim_run_and_a_slow_fade_does_not() {
        let mut face = vec![130.0, 128.0, 131.0, 129.0, 133.0, 127.0, 130.0, 61.0];
        face.extend([12.0, f64::NAN, 9.0, 9.0]);
        assert_eq!(dim_run_start(&face), Some(8));
        let fade: Vec<f64> = (0..30).map(|k| 130.0 * 0.9f64.powi(k)).collect();
        assert_eq!(dim_run_start(&fade), None);
        // A dim stretch the tube comes out of (bright clutter crossed) ends nothing.
        let crossing = [130.0, 130.0, 130.0, 130.0, 130.0, 20.0, 20.0, 130.0, 130.0];
        assert_eq!(dim_run_start(&crossing), None);
    }

    /// 60 × 140 px: a tube x 26–33 (230) down to y 79, a cap at `cap` grey to y 86,
    /// the background 110.
    fn capped_tube(cap: u8) -> Vec<u8> {
        let w = 60usize;
        (0..w * 140)
            .map(|i| match (i % w, i / w) {
                (26..=33, 0..=79) => 230,
                (26..=33, 80..=86) => cap,
                _ => 110,
            })
            .collect()
    }

    /// Traces down the test images' vertical tube from (30, 5), expecting it
    /// `width_px` wide.
    fn trace_from_top(view: &GreyView, width_px: f64) -> Result<Centreline, TraceFailure> {
        trace(
            view,
            Vector2::new(30.0, 5.0),
            Vector2::new(0.0, 1.0),
            width_px,
            3.0,
            100,
        )
    }

    fn trace_down(data: &[u8], tube_end: TubeEnd) -> Centreline {
        let view = GreyView::new(data, 60, 140, Polarity::Bright, tube_end);
        trace_from_top(&view, 8.0).unwrap()
    }

    /// A cap darker than the background: the trace stops at it, and with a declared
    /// cap the end is the tube–cap edge, not the cap's far end where the background
    /// resumes (where a free end's search waits for it).
    #[test]
    fn a_dark_cap_ends_the_trace_and_the_tube() {
        let data = capped_tube(30);
        let capped = trace_down(&data, TubeEnd::Cap);
        assert!(
            capped.points.iter().all(|p| p.y < 80.0),
            "{:?}",
            capped.points
        );
        let tip = capped.tip.unwrap();
        assert!((tip.y - 80.0).abs() < 1.5, "tip {tip:?}");
        let free = trace_down(&data, TubeEnd::Free);
        assert!(free.points.iter().all(|p| p.y < 80.0));
        assert!(free.tip.is_none_or(|t| t.y > 85.0), "{:?}", free.tip);
    }

    /// 60 × 140 px: a tube x 24–35 (160) down to y 119 on a background of 100,
    /// but of the background's own grey over y 40–69 (a gradient it crosses).
    fn tube_with_a_gap() -> Vec<u8> {
        (0..60 * 140)
            .map(|i| match (i % 60, i / 60) {
                (24..=35, 40..=69) => 100,
                (24..=35, 0..=119) => 160,
                _ => 100,
            })
            .collect()
    }

    /// Where the tube does not show for 30 px (2.5 widths), a trace ends there and
    /// finds no end; read across gaps it goes on past the gap and ends at the tube's
    /// end (y 119.5). Past the end, within the bridge's reach, nothing resumes it.
    #[test]
    fn a_trace_read_across_gaps_crosses_where_the_tube_does_not_show() {
        let data = tube_with_a_gap();
        let view = GreyView::new(&data, 60, 140, Polarity::Bright, TubeEnd::Free);
        let plain = trace_view(&view);
        assert!(
            plain.points.iter().all(|p| p.y < 45.0),
            "{:?}",
            plain.points
        );
        assert!(plain.tip.is_none_or(|t| t.y < 75.0), "{:?}", plain.tip);
        let bridged = trace_view(&view.bridging());
        let last = bridged.points.last().unwrap();
        assert!(last.y > 100.0 && last.y < 120.0, "last station {last:?}");
        assert!(
            bridged.points.iter().all(|p| (p.x - 30.0).abs() < 0.5),
            "{:?}",
            bridged.points
        );
        let tip = bridged.tip.unwrap();
        assert!((tip.y - 119.5).abs() < 1.0, "tip {tip:?}");
    }

    /// 60 × `h` px: a vertical tube x 24–35 of `tube` grey down to y 99 on a
    /// background of 100, with Gaussian noise of σ `noise` (seeded).
    fn noisy_tube(h: usize, tube: f64, noise: f64, seed: u64) -> Vec<u8> {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n = Normal::new(0.0, noise.max(1e-9)).unwrap();
        (0..60 * h)
            .map(|i| {
                let v = match (i % 60, i / 60) {
                    (24..=35, 0..=99) => tube,
                    _ => 100.0,
                };
                (v + n.sample(&mut rng)).round().clamp(0.0, 255.0) as u8
            })
            .collect()
    }

    fn trace_view(view: &GreyView) -> Centreline {
        trace_from_top(view, 12.0).unwrap()
    }

    /// A tube of 8 grey levels of contrast on a clean sensor (σ 0.5): below the
    /// fixed edge threshold, well above this image's noise. The sensitive view
    /// traces it to its end (y 99.5: the last row of tube is 99); the fixed
    /// threshold does not.
    #[test]
    fn a_dim_tube_on_a_clean_sensor_is_traced_to_its_end_by_its_noise() {
        let data = noisy_tube(160, 108.0, 0.5, 7);
        let fixed = GreyView::new(&data, 60, 160, Polarity::Bright, TubeEnd::Free);
        let view = fixed.sensitive();
        assert!(view.min_edge_gradient < 3.0, "{}", view.min_edge_gradient);
        let tip = trace_view(&view).tip.expect("tip");
        assert!((tip.y - 99.5).abs() < 1.0, "tip {tip:?}");
        let lost = trace_from_top(&fixed, 12.0);
        assert!(!lost.is_ok_and(|l| l.tip.is_some()));
    }

    /// A tube `contrast` grey above a background of 60, 12 px wide (columns 24–35)
    /// and 100 px long, its edges ramped over 2.6 px (a blur of ≈ 1.1 px), with
    /// Gaussian noise of σ `noise` grey.
    fn blurred_noisy_tube(contrast: f64, noise: f64, seed: u64) -> Vec<u8> {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n = Normal::new(0.0, noise.max(1e-9)).unwrap();
        let ramp = |d: f64| (d / 2.6 + 0.5).clamp(0.0, 1.0);
        (0..60 * 160)
            .map(|i| {
                let (x, y) = ((i % 60) as f64, (i / 60) as f64);
                let across = ramp(x - 23.5).min(ramp(35.5 - x));
                let v = 60.0 + contrast * across * ramp(99.5 - y);
                (v + n.sample(&mut rng)).round().clamp(0.0, 255.0) as u8
            })
            .collect()
    }

    #[test]
    fn a_dim_blurred_tube_under_the_edge_threshold_is_traced_by_its_band() {
        // 12 grey of contrast ramped over 2.6 px with noise σ 4 (eval seed 607's
        // look 7): edges peak at ≈ 4.5 grey/px against a threshold of 5 that the
        // noise does not let fall. The pairs the band confirms carry the trace to
        // the end; with every edge peak noise, the centre still stays on the tube.
        let (mut reached, mut reached_by_edges) = (0, 0);
        for seed in 0..8 {
            let data = blurred_noisy_tube(12.0, 4.0, seed);
            let edges = GreyView::new(&data, 60, 160, Polarity::Bright, TubeEnd::Free).sensitive();
            let view = edges.banded();
            assert!(
                view.min_edge_gradient >= 4.5,
                "seed {seed}: threshold {}",
                view.min_edge_gradient
            );
            let line = trace_from_top(&view, 12.0).expect("traced");
            let last = line.points.last().expect("stations");
            let mean = mean_off_axis_px(&line);
            assert!(mean < 0.7, "seed {seed}: centres {mean} px off on average");
            if last.y > 85.0 {
                reached += 1;
            }
            let by_edges = trace_from_top(&edges, 12.0)
                .ok()
                .and_then(|l| l.points.last().map(|p| p.y > 85.0));
            if by_edges == Some(true) {
                reached_by_edges += 1;
            }
        }
        assert!(reached >= 7, "{reached} of 8 traces reached 85 of 100 px");
        assert!(
            reached_by_edges <= 2,
            "{reached_by_edges} of 8 reached it by the edges alone"
        );
    }

    /// Noise of σ `noise` with no tube, read as `read` makes the view: no trace
    /// runs 5 stations.
    fn assert_noise_alone_is_no_tube(noise: f64, read: impl Fn(GreyView) -> GreyView) {
        for seed in 0..8 {
            let data = blurred_noisy_tube(0.0, noise, seed);
            let view = read(GreyView::new(
                &data,
                60,
                160,
                Polarity::Bright,
                TubeEnd::Free,
            ));
            let found = trace_from_top(&view, 12.0);
            assert!(
                found.as_ref().map_or(true, |l| l.points.len() < 5),
                "seed {seed}: {:?}",
                found.map(|l| l.points.len())
            );
        }
    }

    /// Mean distance (px) of a trace's centres from the synthetic tube's axis.
    fn mean_off_axis_px(line: &Centreline) -> f64 {
        line.points.iter().map(|p| (p.x - 29.5).abs()).sum::<f64>() / line.points.len() as f64
    }

    #[test]
    fn noise_alone_is_not_a_dim_tube() {
        // The same noise with no tube: no station pairs up around a band.
        assert_noise_alone_is_no_tube(4.0, |v| v.sensitive().banded());
    }

    #[test]
    fn a_tube_too_dim_for_its_bands_is_traced_by_longer_profiles() {
        // 7 grey of contrast with noise σ 3 (a look at contrast 0.5, brightness 0.74,
        // noise 3.1): the usual three-line profiles leave edges and band at the
        // noise, so neither reading reaches the end; averaged over 9 lines their
        // noise, and with it the threshold measured on them, falls by √3.
        let (mut reached, mut reached_before) = (0, 0);
        for seed in 0..8 {
            let data = blurred_noisy_tube(7.0, 3.0, seed);
            let fixed = GreyView::new(&data, 60, 160, Polarity::Bright, TubeEnd::Free);
            let (usual, longer) = (fixed.sensitive(), fixed.along_longer().sensitive());
            let ratio = usual.min_edge_gradient / longer.min_edge_gradient;
            assert!(
                (1.4..2.0).contains(&ratio),
                "seed {seed}: thresholds {} and {}",
                usual.min_edge_gradient,
                longer.min_edge_gradient
            );
            let reaches = |v: &GreyView| {
                trace_from_top(&v.banded(), 12.0)
                    .ok()
                    .filter(|l| l.points.last().is_some_and(|p| p.y > 85.0))
            };
            if reaches(&usual).is_some() {
                reached_before += 1;
            }
            if let Some(line) = reaches(&longer) {
                let mean = mean_off_axis_px(&line);
                assert!(mean < 0.7, "seed {seed}: centres {mean} px off on average");
                reached += 1;
            }
        }
        // Measured: 6 of 8 and 0 of 8.
        assert!(reached >= 5, "{reached} of 8 traces reached 85 of 100 px");
        assert!(
            reached_before <= 1,
            "{reached_before} of 8 reached it with the usual profiles"
        );
    }

    #[test]
    fn noise_alone_is_no_tube_in_longer_profiles_either() {
        assert_noise_alone_is_no_tube(3.0, |v| v.along_longer().sensitive().banded());
    }

    /// Noise of σ 6 keeps the threshold at its fixed value: no noise is an edge.
    #[test]
    fn a_noisy_image_keeps_the_fixed_edge_threshold() {
        let data = noisy_tube(160, 200.0, 6.0, 8);
        let view = GreyView::new(&data, 60, 160, Polarity::Bright, TubeEnd::Free);
        assert_eq!(
            view.sensitive().min_edge_gradient,
            crate::vision::centreline::MIN_EDGE_GRADIENT
        );
    }

    /// A tip 12 px from the image's bottom row, nearer than the end search's reach:
    /// the end is found where it is, not given up as out of the image.
    #[test]
    fn a_tip_near_the_image_border_is_found() {
        let data = noisy_tube(112, 200.0, 1.0, 9);
        let view = GreyView::new(&data, 60, 112, Polarity::Bright, TubeEnd::Free);
        let line = trace_view(&view);
        let tip = line.tip.expect("tip");
        assert!((tip.y - 99.5).abs() < 1.0, "tip {tip:?}");
        assert!(!line.left_image);
    }

    #[test]
    fn heading_is_the_direction_over_three_stations() {
        let pts: Vec<Vector2<f64>> = (0..5)
            .map(|i| Vector2::new(i as f64, 2.0 * i as f64))
            .collect();
        let h = heading(&pts, Vector2::new(1.0, 0.0));
        assert!((h - Vector2::new(1.0, 2.0).normalize()).norm() < 1e-12);
        assert_eq!(
            heading(&pts[..3], Vector2::new(1.0, 0.0)),
            Vector2::new(1.0, 0.0)
        );
    }
}
