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

fn draw_series<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    t: &[f64],
    res: &[tendonscope::pipeline::Estimate],
    n: usize,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing failed: {e:?}");
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((4, 1));
    let tmax = t.iter().cloned().fold(0.0, f64::max).max(1e-3);
    let series: Vec<(&str, Vec<Vec<(f64, f64)>>)> = vec![
        (
            "θ (deg)",
            vec![t
                .iter()
                .zip(res)
                .filter_map(|(t, e)| e.theta_deg.map(|v| (*t, v)))
                .collect()],
        ),
        (
            "ϕ (deg)",
            vec![t
                .iter()
                .zip(res)
                .filter_map(|(t, e)| e.phi_deg.map(|v| (*t, v)))
                .collect()],
        ),
        (
            "Lc (mm)",
            vec![t
                .iter()
                .zip(res)
                .filter_map(|(t, e)| e.length_mm.map(|v| (*t, v)))
                .collect()],
        ),
        (
            "tension (N)",
            (0..n)
                .map(|i| {
                    t.iter()
                        .zip(res)
                        .filter_map(|(t, e)| e.tensions_n.as_ref().map(|v| (*t, v[i])))
                        .collect()
                })
                .collect(),
        ),
    ];
    for (panel, (name, lines)) in panels.iter().zip(series) {
        let all: Vec<f64> = lines.iter().flatten().map(|p| p.1).collect();
        let (lo, hi) = all
            .iter()
            .fold((f64::MAX, f64::MIN), |a, v| (a.0.min(*v), a.1.max(*v)));
        let (lo, hi) = if lo < hi {
            (lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
        } else {
            (lo - 1.0, lo + 1.0)
        };
        let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
        let mut chart = ChartBuilder::on(panel)
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..tmax, lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .y_desc(name)
            .x_desc("time (s)")
            .draw()
            .map_err(err)?;
        for (i, l) in lines.into_iter().enumerate() {
            chart
                .draw_series(LineSeries::new(l, colour(i).stroke_width(2)))
                .map_err(err)?;
        }
    }
    Ok(())
}

pub fn time_series_plot(
    t: &[f64],
    res: &[tendonscope::pipeline::Estimate],
    n: usize,
    path: &Path,
) -> Result<()> {
    with_area(
        path,
        (1000, 1000),
        |a| draw_series(a, t, res, n),
        |a| draw_series(a, t, res, n),
    )
}
