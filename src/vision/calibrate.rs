//! Stereo calibration from chessboard photos: OpenCV's findChessboardCorners +
//! cornerSubPix, calibrateCamera per camera, then stereoCalibrate with the
//! intrinsics fixed (as OpenCV's own stereo_calib sample reports them).

use super::camera::Camera;
use super::cvt::to_dmatrix;
use super::rig::{pose, Rig};
use nalgebra::{Matrix3, Vector3};
use opencv::calib3d;
use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::imgcodecs;
use opencv::imgproc;
use opencv::prelude::*;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Fewer usable pairs than this give an under-determined or fragile calibration.
pub const MIN_PAIRS: usize = 4;
/// A pair whose reprojection RMS exceeds this multiple of the median is flagged.
pub const OUTLIER_FACTOR: f64 = 2.5;

#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    #[error("{0}")]
    Input(String),
    #[error("OpenCV: {0}")]
    Cv(#[from] opencv::Error),
}

#[derive(Debug, Clone)]
pub struct PairReport {
    pub key: String,
    pub left: PathBuf,
    pub right: PathBuf,
    pub rms_left_px: f64,
    pub rms_right_px: f64,
    pub outlier: bool,
}

#[derive(Debug, Clone)]
pub struct CalibReport {
    pub rig: Rig,
    pub used: Vec<PairReport>,
    /// Skipped pairs or files, with the reason.
    pub skipped: Vec<(String, String)>,
    pub rms_left_px: f64,
    pub rms_right_px: f64,
    pub rms_stereo_px: f64,
}

/// The key that pairs a left file with its right file: the file stem with the words
/// `left`/`right` (and `_l`/`_r` style suffixes) removed, so `left01.jpg` ↔
/// `right01.jpg` and `left/000001.png` ↔ `right/000001.png`.
pub fn pair_key(path: &Path) -> String {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let s = stem.replace("left", "").replace("right", "");
    s.trim_matches(|c: char| c == '_' || c == '-' || c == '.')
        .to_string()
}

fn read_grey(path: &Path) -> Result<Mat, String> {
    let m = imgcodecs::imread(&path.display().to_string(), imgcodecs::IMREAD_GRAYSCALE)
        .map_err(|e| e.to_string())?;
    if m.empty() {
        return Err("unreadable image".into());
    }
    Ok(m)
}

fn find_corners(img: &Mat, board: Size) -> Result<Option<Vector<Point2f>>, opencv::Error> {
    let mut corners: Vector<Point2f> = Vector::new();
    let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH + calib3d::CALIB_CB_NORMALIZE_IMAGE;
    if !calib3d::find_chessboard_corners(img, board, &mut corners, flags)? {
        return Ok(None);
    }
    let crit = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        30,
        0.01,
    )?;
    imgproc::corner_sub_pix(
        img,
        &mut corners,
        Size::new(11, 11),
        Size::new(-1, -1),
        crit,
    )?;
    Ok(Some(corners))
}

/// Calibrates a stereo rig. `progress` is called once per image pair processed.
pub fn calibrate_stereo(
    left: &[PathBuf],
    right: &[PathBuf],
    cols: usize,
    rows: usize,
    square_mm: f64,
    allow_unpaired: bool,
    progress: &(dyn Fn() + Sync),
) -> Result<CalibReport, CalibError> {
    if left.is_empty() || right.is_empty() {
        return Err(CalibError::Input(format!(
            "no images: {} left, {} right",
            left.len(),
            right.len()
        )));
    }
    if cols < 2 || rows < 2 || !(square_mm > 0.0) {
        return Err(CalibError::Input(format!("board must be at least 2x2 inner corners with a positive square size, got {cols}x{rows}, {square_mm} mm")));
    }
    let mut skipped = Vec::new();
    let rmap: BTreeMap<String, &PathBuf> = right.iter().map(|p| (pair_key(p), p)).collect();
    let lmap: BTreeMap<String, &PathBuf> = left.iter().map(|p| (pair_key(p), p)).collect();
    for (k, p) in &lmap {
        if !rmap.contains_key(k) {
            skipped.push((
                p.display().to_string(),
                "no right image with the same name".into(),
            ));
        }
    }
    for (k, p) in &rmap {
        if !lmap.contains_key(k) {
            skipped.push((
                p.display().to_string(),
                "no left image with the same name".into(),
            ));
        }
    }
    if !skipped.is_empty() && !allow_unpaired {
        return Err(CalibError::Input(format!(
            "{} left and {} right images do not pair up by name: {} (pass --allow-unpaired to skip them)",
            left.len(),
            right.len(),
            skipped.iter().map(|(a, b)| format!("{a}: {b}")).collect::<Vec<_>>().join("; ")
        )));
    }
    let pairs: Vec<(String, PathBuf, PathBuf)> = lmap
        .iter()
        .filter_map(|(k, l)| rmap.get(k).map(|r| (k.clone(), (*l).clone(), (*r).clone())))
        .collect();
    if pairs.is_empty() {
        return Err(CalibError::Input(format!(
            "no left/right pairs match by name ({} left, {} right images)",
            left.len(),
            right.len()
        )));
    }
    let board = Size::new(cols as i32, rows as i32);
    type Detected = Result<(Size, Option<(Vector<Point2f>, Vector<Point2f>)>, String), String>;
    let detected: Vec<Detected> = pairs
        .par_iter()
        .map(|(_, l, r)| {
            let out = (|| -> Detected {
                let li = read_grey(l).map_err(|e| format!("{}: {e}", l.display()))?;
                let ri = read_grey(r).map_err(|e| format!("{}: {e}", r.display()))?;
                let (ls, rs) = (
                    li.size().map_err(|e| e.to_string())?,
                    ri.size().map_err(|e| e.to_string())?,
                );
                if ls != rs {
                    return Err(format!(
                        "{} is {}x{} but {} is {}x{}",
                        l.display(),
                        ls.width,
                        ls.height,
                        r.display(),
                        rs.width,
                        rs.height
                    ));
                }
                let lc = find_corners(&li, board).map_err(|e| e.to_string())?;
                let rc = find_corners(&ri, board).map_err(|e| e.to_string())?;
                let why = match (&lc, &rc) {
                    (None, None) => "board not found in either image",
                    (None, _) => "board not found in the left image",
                    (_, None) => "board not found in the right image",
                    _ => "",
                };
                Ok((ls, lc.zip(rc), why.to_string()))
            })();
            progress();
            out
        })
        .collect();
    let mut size: Option<Size> = None;
    let mut used = Vec::new();
    let (mut img_l, mut img_r): (Vector<Vector<Point2f>>, Vector<Vector<Point2f>>) =
        (Vector::new(), Vector::new());
    for ((key, l, r), d) in pairs.iter().zip(detected) {
        match d {
            Err(e) => {
                if e.contains(" is ") && e.contains(" but ") {
                    return Err(CalibError::Input(format!("images differ in size: {e}")));
                }
                skipped.push((key.clone(), e));
            }
            Ok((s, found, why)) => {
                if let Some(prev) = size {
                    if prev != s {
                        return Err(CalibError::Input(format!(
                            "images differ in size: {} is {}x{}, earlier images are {}x{}",
                            l.display(),
                            s.width,
                            s.height,
                            prev.width,
                            prev.height
                        )));
                    }
                }
                size = Some(s);
                match found {
                    Some((a, b)) => {
                        img_l.push(a);
                        img_r.push(b);
                        used.push(PairReport {
                            key: key.clone(),
                            left: l.clone(),
                            right: r.clone(),
                            rms_left_px: 0.0,
                            rms_right_px: 0.0,
                            outlier: false,
                        });
                    }
                    None => skipped.push((format!("{} / {}", l.display(), r.display()), why)),
                }
            }
        }
    }
    if used.len() < MIN_PAIRS {
        return Err(CalibError::Input(format!(
            "only {} usable pair(s) (at least {MIN_PAIRS} needed); skipped: {}",
            used.len(),
            skipped
                .iter()
                .map(|(a, b)| format!("{a} ({b})"))
                .collect::<Vec<_>>()
                .join("; ")
        )));
    }
    let size = size.ok_or_else(|| CalibError::Input("no image size".into()))?;
    let object: Vector<Point3f> = (0..rows)
        .flat_map(|j| {
            (0..cols).map(move |i| {
                Point3f::new(
                    (i as f64 * square_mm) as f32,
                    (j as f64 * square_mm) as f32,
                    0.0,
                )
            })
        })
        .collect();
    let objects: Vector<Vector<Point3f>> = (0..used.len()).map(|_| object.clone()).collect();
    let crit = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        100,
        1e-9,
    )?;
    let mono = |pts: &Vector<Vector<Point2f>>| -> Result<(f64, Mat, Mat, Vector<Mat>, Vector<Mat>), opencv::Error> {
        let (mut k, mut d) = (Mat::default(), Mat::default());
        let (mut rv, mut tv): (Vector<Mat>, Vector<Mat>) = (Vector::new(), Vector::new());
        let rms = calib3d::calibrate_camera(&objects, pts, size, &mut k, &mut d, &mut rv, &mut tv, 0, crit)?;
        Ok((rms, k, d, rv, tv))
    };
    let (rms_l, mut k1, mut d1, rv1, tv1) = mono(&img_l)?;
    let (rms_r, mut k2, mut d2, rv2, tv2) = mono(&img_r)?;
    // Per-pair reprojection errors from the mono solves.
    for (i, p) in used.iter_mut().enumerate() {
        for (side, (k, d, rv, tv, pts)) in [
            (&k1, &d1, &rv1, &tv1, &img_l),
            (&k2, &d2, &rv2, &tv2, &img_r),
        ]
        .into_iter()
        .enumerate()
        {
            let mut proj: Vector<Point2f> = Vector::new();
            calib3d::project_points_def(&object, &rv.get(i)?, &tv.get(i)?, k, d, &mut proj)?;
            let meas = pts.get(i)?;
            let ss: f64 = proj
                .iter()
                .zip(meas.iter())
                .map(|(a, b)| ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)) as f64)
                .sum();
            let rms = (ss / proj.len() as f64).sqrt();
            if side == 0 {
                p.rms_left_px = rms;
            } else {
                p.rms_right_px = rms;
            }
        }
    }
    let mut worst: Vec<f64> = used
        .iter()
        .map(|p| p.rms_left_px.max(p.rms_right_px))
        .collect();
    worst.sort_by(f64::total_cmp);
    let median = worst[worst.len() / 2];
    for p in &mut used {
        p.outlier = p.rms_left_px.max(p.rms_right_px) > OUTLIER_FACTOR * median;
    }
    let (mut r, mut t, mut e, mut f) = (
        Mat::default(),
        Mat::default(),
        Mat::default(),
        Mat::default(),
    );
    let rms_s = calib3d::stereo_calibrate(
        &objects,
        &img_l,
        &img_r,
        &mut k1,
        &mut d1,
        &mut k2,
        &mut d2,
        size,
        &mut r,
        &mut t,
        &mut e,
        &mut f,
        calib3d::CALIB_FIX_INTRINSIC,
        crit,
    )?;
    let m = |x: &Mat| to_dmatrix(x);
    let camera = |k: &Mat, d: &Mat| -> Result<Camera, CalibError> {
        let k = m(k)?;
        let d = m(d)?;
        Camera::new(
            Matrix3::from_fn(|i, j| k[(i, j)]),
            &d.iter().cloned().collect::<Vec<_>>(),
        )
        .map_err(CalibError::Input)
    };
    let rr = m(&r)?;
    let tt = m(&t)?;
    let rig = Rig {
        image_width: size.width as u32,
        image_height: size.height as u32,
        left: camera(&k1, &d1)?,
        right: camera(&k2, &d2)?,
        right_from_left: pose(
            Matrix3::from_fn(|i, j| rr[(i, j)]),
            Vector3::new(tt[0], tt[1], tt[2]),
        ),
        left_from_base: None,
        rms_left_px: Some(rms_l),
        rms_right_px: Some(rms_r),
        rms_stereo_px: Some(rms_s),
    };
    Ok(CalibReport {
        rig,
        used,
        skipped,
        rms_left_px: rms_l,
        rms_right_px: rms_r,
        rms_stereo_px: rms_s,
    })
}
