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

/// Files or pairs left out, with the reason.
type Skipped = Vec<(String, String)>;

/// A left/right pair matched by name.
struct NamedPair {
    key: String,
    left: PathBuf,
    right: PathBuf,
}

/// Both boards' corners, when both images show the board.
type Corners = Option<(Vector<Point2f>, Vector<Point2f>)>;

/// What detection found in one pair: its image size, the corners, and why not.
struct Detection {
    size: Size,
    corners: Corners,
    why_not: String,
}

/// The pairs with a board in both images, their corners and the common image size.
struct Boards {
    size: Size,
    used: Vec<PairReport>,
    left: Vector<Vector<Point2f>>,
    right: Vector<Vector<Point2f>>,
}

/// One camera's calibration: RMS, intrinsics, distortion and the board poses.
struct MonoCalibration {
    rms_px: f64,
    k: Mat,
    d: Mat,
    rvecs: Vector<Mat>,
    tvecs: Vector<Mat>,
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
    let (pairs, mut skipped) = match_pairs(left, right, allow_unpaired)?;
    let board = Size::new(cols as i32, rows as i32);
    let detected: Vec<Result<Detection, String>> = pairs
        .par_iter()
        .map(|p| {
            let out = detect(p, board);
            progress();
            out
        })
        .collect();
    let mut boards = collect_boards(&pairs, detected, &mut skipped)?;
    if boards.used.len() < MIN_PAIRS {
        return Err(CalibError::Input(format!(
            "only {} usable pair(s) (at least {MIN_PAIRS} needed); skipped: {}",
            boards.used.len(),
            skipped
                .iter()
                .map(|(a, b)| format!("{a} ({b})"))
                .collect::<Vec<_>>()
                .join("; ")
        )));
    }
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
    let objects: Vector<Vector<Point3f>> = (0..boards.used.len()).map(|_| object.clone()).collect();
    let crit = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        100,
        1e-9,
    )?;
    let mut mono_l = calibrate_mono(&objects, &boards.left, boards.size, crit)?;
    let mut mono_r = calibrate_mono(&objects, &boards.right, boards.size, crit)?;
    per_pair_rms(&mut boards, &object, &mono_l, &mono_r)?;
    flag_outliers(&mut boards.used);
    let (mut r, mut t, mut e, mut f) = (
        Mat::default(),
        Mat::default(),
        Mat::default(),
        Mat::default(),
    );
    let rms_s = calib3d::stereo_calibrate(
        &objects,
        &boards.left,
        &boards.right,
        &mut mono_l.k,
        &mut mono_l.d,
        &mut mono_r.k,
        &mut mono_r.d,
        boards.size,
        &mut r,
        &mut t,
        &mut e,
        &mut f,
        calib3d::CALIB_FIX_INTRINSIC,
        crit,
    )?;
    let rig = rig_from(boards.size, &mono_l, &mono_r, &r, &t, rms_s)?;
    Ok(CalibReport {
        rig,
        used: boards.used,
        skipped,
        rms_left_px: mono_l.rms_px,
        rms_right_px: mono_r.rms_px,
        rms_stereo_px: rms_s,
    })
}

/// The rig of two mono calibrations (after the stereo solve) and its R, T.
fn rig_from(
    size: Size,
    mono_l: &MonoCalibration,
    mono_r: &MonoCalibration,
    r: &Mat,
    t: &Mat,
    rms_stereo_px: f64,
) -> Result<Rig, CalibError> {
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
    let rr = m(r)?;
    let tt = m(t)?;
    Ok(Rig {
        image_width: size.width as u32,
        image_height: size.height as u32,
        left: camera(&mono_l.k, &mono_l.d)?,
        right: camera(&mono_r.k, &mono_r.d)?,
        right_from_left: pose(
            Matrix3::from_fn(|i, j| rr[(i, j)]),
            Vector3::new(tt[0], tt[1], tt[2]),
        ),
        left_from_base: None,
        base_covariance: None,
        rms_left_px: Some(mono_l.rms_px),
        rms_right_px: Some(mono_r.rms_px),
        rms_stereo_px: Some(rms_stereo_px),
    })
}

/// Left and right files paired by [`pair_key`]; unpaired names are refused unless
/// `allow_unpaired`, then listed as skipped.
fn match_pairs(
    left: &[PathBuf],
    right: &[PathBuf],
    allow_unpaired: bool,
) -> Result<(Vec<NamedPair>, Skipped), CalibError> {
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
    let pairs: Vec<NamedPair> = lmap
        .iter()
        .filter_map(|(k, l)| {
            rmap.get(k).map(|r| NamedPair {
                key: k.clone(),
                left: (*l).clone(),
                right: (*r).clone(),
            })
        })
        .collect();
    if pairs.is_empty() {
        return Err(CalibError::Input(format!(
            "no left/right pairs match by name ({} left, {} right images)",
            left.len(),
            right.len()
        )));
    }
    Ok((pairs, skipped))
}

/// Reads one pair and finds the board in both images.
fn detect(p: &NamedPair, board: Size) -> Result<Detection, String> {
    let (l, r) = (&p.left, &p.right);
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
    Ok(Detection {
        size: ls,
        corners: lc.zip(rc),
        why_not: why.to_string(),
    })
}

/// The pairs whose boards were found, all of one image size (a pair of two sizes,
/// or of a size other than the earlier pairs', is refused); the others skipped.
fn collect_boards(
    pairs: &[NamedPair],
    detected: Vec<Result<Detection, String>>,
    skipped: &mut Skipped,
) -> Result<Boards, CalibError> {
    let mut size: Option<Size> = None;
    let mut used = Vec::new();
    let (mut img_l, mut img_r): (Vector<Vector<Point2f>>, Vector<Vector<Point2f>>) =
        (Vector::new(), Vector::new());
    for (p, d) in pairs.iter().zip(detected) {
        let d = match d {
            Err(e) => {
                if e.contains(" is ") && e.contains(" but ") {
                    return Err(CalibError::Input(format!("images differ in size: {e}")));
                }
                skipped.push((p.key.clone(), e));
                continue;
            }
            Ok(d) => d,
        };
        if let Some(prev) = size {
            if prev != d.size {
                return Err(CalibError::Input(format!(
                    "images differ in size: {} is {}x{}, earlier images are {}x{}",
                    p.left.display(),
                    d.size.width,
                    d.size.height,
                    prev.width,
                    prev.height
                )));
            }
        }
        size = Some(d.size);
        match d.corners {
            Some((a, b)) => {
                img_l.push(a);
                img_r.push(b);
                used.push(PairReport {
                    key: p.key.clone(),
                    left: p.left.clone(),
                    right: p.right.clone(),
                    rms_left_px: 0.0,
                    rms_right_px: 0.0,
                    outlier: false,
                });
            }
            None => skipped.push((
                format!("{} / {}", p.left.display(), p.right.display()),
                d.why_not,
            )),
        }
    }
    Ok(Boards {
        size: size.unwrap_or_default(),
        used,
        left: img_l,
        right: img_r,
    })
}

fn calibrate_mono(
    objects: &Vector<Vector<Point3f>>,
    pts: &Vector<Vector<Point2f>>,
    size: Size,
    crit: TermCriteria,
) -> Result<MonoCalibration, opencv::Error> {
    let (mut k, mut d) = (Mat::default(), Mat::default());
    let (mut rvecs, mut tvecs): (Vector<Mat>, Vector<Mat>) = (Vector::new(), Vector::new());
    let rms_px = calib3d::calibrate_camera(
        objects, pts, size, &mut k, &mut d, &mut rvecs, &mut tvecs, 0, crit,
    )?;
    Ok(MonoCalibration {
        rms_px,
        k,
        d,
        rvecs,
        tvecs,
    })
}

/// Each pair's reprojection RMS in each camera from the mono solves.
fn per_pair_rms(
    boards: &mut Boards,
    object: &Vector<Point3f>,
    mono_l: &MonoCalibration,
    mono_r: &MonoCalibration,
) -> Result<(), opencv::Error> {
    let rms_of = |m: &MonoCalibration, pts: &Vector<Vector<Point2f>>, i: usize| {
        let mut proj: Vector<Point2f> = Vector::new();
        calib3d::project_points_def(
            object,
            &m.rvecs.get(i)?,
            &m.tvecs.get(i)?,
            &m.k,
            &m.d,
            &mut proj,
        )?;
        let meas = pts.get(i)?;
        let ss: f64 = proj
            .iter()
            .zip(meas.iter())
            .map(|(a, b)| ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)) as f64)
            .sum();
        Ok::<f64, opencv::Error>((ss / proj.len() as f64).sqrt())
    };
    for i in 0..boards.used.len() {
        boards.used[i].rms_left_px = rms_of(mono_l, &boards.left, i)?;
        boards.used[i].rms_right_px = rms_of(mono_r, &boards.right, i)?;
    }
    Ok(())
}

/// Flags pairs whose worse camera's RMS exceeds [`OUTLIER_FACTOR`] × the median.
fn flag_outliers(used: &mut [PairReport]) {
    let mut worst: Vec<f64> = used
        .iter()
        .map(|p| p.rms_left_px.max(p.rms_right_px))
        .collect();
    worst.sort_by(f64::total_cmp);
    let Some(median) = worst.get(worst.len() / 2).copied() else {
        return;
    };
    for p in used {
        p.outlier = p.rms_left_px.max(p.rms_right_px) > OUTLIER_FACTOR * median;
    }
}
