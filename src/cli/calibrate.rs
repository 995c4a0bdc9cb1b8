use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tendonscope::vision::calibrate::calibrate_stereo;
use tendonscope::vision::Rig;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Glob of the left images, e.g. 'photos/left*.jpg' (quote it).
    #[arg(long)]
    left: String,
    /// Glob of the right images; pairs are matched by name (left01 ↔ right01).
    #[arg(long)]
    right: String,
    /// Inner corners of the board, COLSxROWS (e.g. 9x6).
    #[arg(long)]
    board: String,
    /// Square size in mm (sets the unit of T).
    #[arg(long)]
    square_mm: f64,
    #[arg(long)]
    out: PathBuf,
    /// Drop a base frame (base_R, base_t) already in the output file instead of keeping it.
    #[arg(long)]
    replace_base: bool,
    /// Skip images without a partner of the same name instead of refusing.
    #[arg(long)]
    allow_unpaired: bool,
}

pub fn parse_board(s: &str) -> Result<(usize, usize)> {
    let (c, r) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--board must be COLSxROWS like 9x6, got {s:?}"))?;
    let c: usize = c
        .trim()
        .parse()
        .with_context(|| format!("--board columns in {s:?}"))?;
    let r: usize = r
        .trim()
        .parse()
        .with_context(|| format!("--board rows in {s:?}"))?;
    Ok((c, r))
}

pub fn expand_glob(pattern: &str, what: &str) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = glob::glob(pattern)
        .with_context(|| format!("--{what}: bad glob {pattern:?}"))?
        .filter_map(|p| p.ok())
        .filter(|p| p.is_file())
        .collect();
    if v.is_empty() {
        bail!("--{what} {pattern:?} matches no file");
    }
    v.sort();
    Ok(v)
}

pub fn run(a: Args) -> Result<ExitCode> {
    let (cols, rows) = parse_board(&a.board)?;
    let left = expand_glob(&a.left, "left")?;
    let right = expand_glob(&a.right, "right")?;
    let bar = super::render::progress(left.len().min(right.len()) as u64);
    let report = calibrate_stereo(
        &left,
        &right,
        cols,
        rows,
        a.square_mm,
        a.allow_unpaired,
        &|| bar.inc(1),
    );
    bar.finish_and_clear();
    let report = report?;
    for (what, why) in &report.skipped {
        eprintln!("warning: skipped {what}: {why}");
    }
    let mut rig = report.rig.clone();
    if !a.replace_base && a.out.exists() {
        if let Ok(old) = Rig::load(&a.out) {
            if old.left_from_base.is_some() {
                rig.left_from_base = old.left_from_base;
                rig.base_covariance = old.base_covariance;
                eprintln!(
                    "kept the base frame already in {} (use --replace-base to drop it)",
                    a.out.display()
                );
            }
        }
    }
    rig.save(&a.out)?;
    print_report(&report, &a.out);
    Ok(ExitCode::SUCCESS)
}

fn print_report(r: &tendonscope::vision::calibrate::CalibReport, out: &Path) {
    println!("pairs used: {}, skipped: {}", r.used.len(), r.skipped.len());
    for (what, why) in &r.skipped {
        println!("  skipped {what}: {why}");
    }
    println!(
        "{:<24} {:>12} {:>12}",
        "pair", "left rms px", "right rms px"
    );
    for p in &r.used {
        println!(
            "{:<24} {:>12.4} {:>12.4}{}",
            p.key,
            p.rms_left_px,
            p.rms_right_px,
            if p.outlier { "  OUTLIER" } else { "" }
        );
    }
    let k = &r.rig;
    println!(
        "RMS reprojection: left {:.4} px, right {:.4} px, stereo {:.4} px",
        r.rms_left_px, r.rms_right_px, r.rms_stereo_px
    );
    println!(
        "focal lengths: left {:.2}/{:.2} px, right {:.2}/{:.2} px",
        k.left.fx(),
        k.left.fy(),
        k.right.fx(),
        k.right.fy()
    );
    let t = k.right_from_left.translation.vector;
    println!(
        "baseline {:.3} mm  (T = [{:.3}, {:.3}, {:.3}] mm)",
        k.baseline_mm(),
        t.x,
        t.y,
        t.z
    );
    println!("wrote {}", out.display());
}
