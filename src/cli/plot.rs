//! Plot files (SVG or PNG by extension) drawn with plotters, with a bundled font so
//! that no system font lookup is needed on a headless machine.

use anyhow::{anyhow, bail, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;
use tendonscope::model::{DesignRow, Robot};

static FONT: Once = Once::new();

/// DejaVu Sans (fonts-dejavu-core 2.37, licence beside it in assets/fonts).
fn ensure_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

/// Calls `draw` on an SVG or PNG drawing area chosen by the file's extension.
pub fn with_area(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<SVGBackend, Shift>) -> Result<()>,
    draw_png: impl FnOnce(&DrawingArea<BitMapBackend, Shift>) -> Result<()>,
) -> Result<()> {
    ensure_font();
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    match ext.as_str() {
        "svg" => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            draw(&root)?;
            root.present()
                .map_err(|e| anyhow!("cannot write {}: {e}", path.display()))
        }
        "png" => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            draw_png(&root)?;
            root.present()
                .map_err(|e| anyhow!("cannot write {}: {e}", path.display()))
        }
        _ => bail!("plot file {} must end in .svg or .png", path.display()),
    }
}

fn colour(i: usize) -> RGBColor {
    const C: [RGBColor; 11] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
        RGBColor(0, 0, 0),
    ];
    C[i % C.len()]
}

fn draw_design<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    robot: &Robot,
    rows: &[DesignRow],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing failed: {e:?}");
    root.fill(&WHITE).map_err(err)?;
    let gmax = rows.iter().map(|r| r.gamma).fold(0.0, f64::max) * 1.05;
    let pmax = rows.iter().map(|r| r.peak_tension_n).fold(0.0, f64::max) * 1.05;
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!("Peak-tension factor γ = (k−1)θ/n — {}", robot.name),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .right_y_label_area_size(60)
        .build_cartesian_2d(0.0..90.0, 0.0..gmax.max(1e-9))
        .map_err(err)?
        .set_secondary_coord(0.0..90.0, 0.0..pmax.max(1e-9));
    chart
        .configure_mesh()
        .x_desc("bending angle θ (deg)")
        .y_desc("γ (rad)")
        .draw()
        .map_err(err)?;
    chart
        .configure_secondary_axes()
        .y_desc("peak tension C_F·γ (N)")
        .draw()
        .map_err(err)?;
    let mut ns: Vec<usize> = rows.iter().map(|r| r.tendons).collect();
    ns.dedup();
    for (i, n) in ns.iter().enumerate() {
        let pts: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.tendons == *n)
            .map(|r| (r.theta_deg, r.gamma))
            .collect();
        let c = colour(i);
        // n = 2 drawn thick underneath so that n = 4 visibly lies on top of it.
        let width = if *n == 2 { 6 } else { 2 };
        let label = if *n == 2 || *n == 4 {
            format!("n = {n} (n = 2 and 4 coincide)")
        } else {
            format!("n = {n}")
        };
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(width)))
            .map_err(err)?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    Ok(())
}

pub fn design_plot(robot: &Robot, rows: &[DesignRow], path: &Path) -> Result<()> {
    with_area(
        path,
        (900, 600),
        |a| draw_design(a, robot, rows),
        |a| draw_design(a, robot, rows),
    )
}

/// One line of a time-series panel.
struct Line {
    label: String,
    points: Vec<(f64, f64)>,
    colour: RGBColor,
    /// The truth, drawn dashed under the measurement.
    truth: bool,
}

/// A panel: its axis name and lines.
struct Panel {
    axis: &'static str,
    lines: Vec<Line>,
}

/// The model's tensions at the true shape of each frame (`None` where there is no
/// truth or no tensions).
pub fn truth_tensions(
    model: &tendonscope::model::LoadModel,
    truth: &[Option<tendonscope::model::Configuration>],
) -> Vec<Option<(tendonscope::model::Configuration, Vec<f64>)>> {
    truth
        .iter()
        .map(|q| q.and_then(|q| model.tensions(&q).ok().map(|t| (q, t))))
        .collect()
}

/// The panels of θ, ϕ, Lc and tensions: measured solid, truth (when given) dashed.
fn panels(
    t: &[f64],
    res: &[tendonscope::pipeline::Estimate],
    truth: Option<&[Option<(tendonscope::model::Configuration, Vec<f64>)>]>,
    n: usize,
) -> Vec<Panel> {
    let measured = |f: &dyn Fn(&tendonscope::pipeline::Estimate) -> Option<f64>| {
        t.iter()
            .zip(res)
            .filter_map(|(t, e)| f(e).map(|v| (*t, v)))
            .collect::<Vec<_>>()
    };
    let true_line = |f: &dyn Fn(&tendonscope::model::Configuration, &[f64]) -> f64| {
        truth.map(|tr| {
            t.iter()
                .zip(tr)
                .filter_map(|(t, q)| q.as_ref().map(|(q, ten)| (*t, f(q, ten))))
                .collect::<Vec<_>>()
        })
    };
    let shape = |axis, label: &str, m: Vec<(f64, f64)>, tr: Option<Vec<(f64, f64)>>| {
        let mut lines = Vec::new();
        if let Some(points) = tr {
            lines.push(Line {
                label: format!("{label} truth"),
                points,
                colour: BLACK,
                truth: true,
            });
        }
        lines.push(Line {
            label: format!("{label} measured"),
            points: m,
            colour: colour(0),
            truth: false,
        });
        Panel { axis, lines }
    };
    let mut tensions = Vec::new();
    for i in 0..n {
        if let Some(points) = true_line(&|_, ten| ten[i]) {
            tensions.push(Line {
                label: format!("T{} truth", i + 1),
                points,
                colour: colour(i),
                truth: true,
            });
        }
        tensions.push(Line {
            label: format!("T{} (tendon {})", i + 1, i + 1),
            points: measured(&|e| e.tensions_n.as_ref().map(|v| v[i])),
            colour: colour(i),
            truth: false,
        });
    }
    vec![
        shape(
            "θ (deg)",
            "θ",
            measured(&|e| e.theta_deg),
            true_line(&|q, _| q.theta_deg()),
        ),
        shape(
            "ϕ (deg)",
            "ϕ",
            measured(&|e| e.phi_deg),
            true_line(&|q, _| q.phi_deg()),
        ),
        shape(
            "Lc (mm)",
            "Lc",
            measured(&|e| e.length_mm),
            true_line(&|q, _| q.length_mm),
        ),
        Panel {
            axis: "tension (N)",
            lines: tensions,
        },
    ]
}

fn draw_series<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    t: &[f64],
    panels: Vec<Panel>,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing failed: {e:?}");
    root.fill(&WHITE).map_err(err)?;
    let areas = root.split_evenly((panels.len().max(1), 1));
    let tmax = t.iter().cloned().fold(0.0, f64::max).max(1e-3);
    for (area, panel) in areas.iter().zip(panels) {
        let all: Vec<f64> = panel
            .lines
            .iter()
            .flat_map(|l| &l.points)
            .map(|p| p.1)
            .collect();
        let (lo, hi) = all
            .iter()
            .fold((f64::MAX, f64::MIN), |a, v| (a.0.min(*v), a.1.max(*v)));
        let (lo, hi) = if lo < hi {
            (lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
        } else {
            (lo - 1.0, lo + 1.0)
        };
        let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..tmax, lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .y_desc(panel.axis)
            .x_desc("time (s)")
            .draw()
            .map_err(err)?;
        for line in panel.lines {
            let c = line.colour;
            if line.truth {
                chart
                    .draw_series(DashedLineSeries::new(line.points, 6, 4, c.stroke_width(1)))
                    .map_err(err)?
                    .label(line.label)
                    .legend(move |(x, y)| {
                        PathElement::new(
                            vec![(x, y), (x + 6, y), (x + 10, y), (x + 16, y)],
                            c.stroke_width(1),
                        )
                    });
            } else {
                chart
                    .draw_series(LineSeries::new(line.points, c.stroke_width(2)))
                    .map_err(err)?
                    .label(line.label)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                    });
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 11))
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// θ, ϕ, Lc and the tensions over time, with a legend; the truth dashed when given.
pub fn time_series_plot(
    t: &[f64],
    res: &[tendonscope::pipeline::Estimate],
    truth: Option<&[Option<(tendonscope::model::Configuration, Vec<f64>)>]>,
    n: usize,
    path: &Path,
) -> Result<()> {
    with_area(
        path,
        (1000, 1000),
        |a| draw_series(a, t, panels(t, res, truth, n)),
        |a| draw_series(a, t, panels(t, res, truth, n)),
    )
}
