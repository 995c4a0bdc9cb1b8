//! Chessboard stereo pairs at known poses, for calibration tests.

use super::appearance::Appearance;
use super::render::{adaptive_raster, finish_image, PixelBox, RenderError};
use crate::vision::rig::{pose, Pose, PoseExt, Rig, View};
use nalgebra::{Rotation3, Vector2, Vector3};
use opencv::core::Mat;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChessboardSpec {
    /// Inner corners per row and column (OpenCV's pattern size, e.g. 9 × 6).
    pub cols: usize,
    pub rows: usize,
    pub square_mm: f64,
}

impl Default for ChessboardSpec {
    fn default() -> Self {
        ChessboardSpec {
            cols: 9,
            rows: 6,
            square_mm: 20.0,
        }
    }
}

impl ChessboardSpec {
    /// Inner corners in the board frame (z = 0), row by row.
    pub fn corners_mm(&self) -> Vec<Vector3<f64>> {
        (0..self.rows)
            .flat_map(|j| (0..self.cols).map(move |i| (i, j)))
            .map(|(i, j)| Vector3::new(i as f64 * self.square_mm, j as f64 * self.square_mm, 0.0))
            .collect()
    }
}

/// A rendered chessboard pair with the true corner pixels.
pub struct ChessboardView {
    pub images: [Mat; 2],
    /// Board pose in the left camera frame.
    pub left_from_board: Pose,
    pub corners_px: [Vec<Vector2<f64>>; 2],
}

/// Random, well-spread board poses in front of the rig (seeded).
pub fn board_poses(spec: &ChessboardSpec, count: usize, seed: u64, distance_mm: f64) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (bw, bh) = (
        (spec.cols - 1) as f64 * spec.square_mm,
        (spec.rows - 1) as f64 * spec.square_mm,
    );
    (0..count)
        .map(|_| {
            let r = Rotation3::from_euler_angles(
                rng.gen_range(-0.6..0.6),
                rng.gen_range(-0.6..0.6),
                rng.gen_range(-0.4..0.4),
            );
            let centre = Vector3::new(
                rng.gen_range(-45.0..45.0),
                rng.gen_range(-35.0..35.0),
                distance_mm * rng.gen_range(0.8..1.2),
            );
            let r = r.into_inner();
            // Place the board centre at `centre`.
            let t = centre - r * Vector3::new(bw / 2.0, bh / 2.0, 0.0);
            pose(r, t)
        })
        .collect()
}

/// Renders both views of a board at `left_from_board`.
pub fn render_chessboard_pair(
    rig: &Rig,
    spec: &ChessboardSpec,
    left_from_board: &Pose,
    look: &Appearance,
    frame: u64,
) -> Result<ChessboardView, RenderError> {
    let (w, h) = (rig.image_width as usize, rig.image_height as usize);
    let sq = spec.square_mm;
    let margin = 0.8 * sq;
    let (xmin, xmax) = (-sq - margin, spec.cols as f64 * sq + margin);
    let (ymin, ymax) = (-sq - margin, spec.rows as f64 * sq + margin);
    let white = look.catheter_level;
    let black = 0.15 * look.catheter_level;
    let mut images: Vec<Mat> = Vec::with_capacity(2);
    let mut corners_px: Vec<Vec<Vector2<f64>>> = Vec::with_capacity(2);
    for view in View::BOTH {
        let cam = rig.camera(view);
        let cam_from_board = match view {
            View::Left => *left_from_board,
            View::Right => rig.right_from_left * left_from_board,
        };
        let board_from_cam = cam_from_board.inverse();
        let sample = |u: f64, v: f64| -> Option<(f64, u8)> {
            let n = cam.undistort(Vector2::new(u, v));
            let d = board_from_cam.rotation * Vector3::new(n.x, n.y, 1.0);
            let o = board_from_cam.translation.vector;
            if d.z.abs() < 1e-12 {
                return None;
            }
            let lambda = -o.z / d.z;
            if lambda <= 0.0 {
                return None;
            }
            let p = o + d * lambda;
            if p.x < xmin || p.x > xmax || p.y < ymin || p.y > ymax {
                return None;
            }
            let inside = p.x >= -sq
                && p.x < spec.cols as f64 * sq
                && p.y >= -sq
                && p.y < spec.rows as f64 * sq;
            if !inside {
                return Some((white, 2));
            }
            let (i, j) = (((p.x / sq).floor() as i64), ((p.y / sq).floor() as i64));
            if (i + j).rem_euclid(2) == 0 {
                Some((black, 1))
            } else {
                Some((white, 2))
            }
        };
        let mut img = vec![look.background_level as f32; w * h];
        let bg = img.clone();
        let all = PixelBox {
            x0: 0,
            y0: 0,
            x1: w - 1,
            y1: h - 1,
        };
        adaptive_raster(all, w, &mut img, &bg, &sample);
        images.push(finish_image(
            img,
            w,
            h,
            look,
            frame
                .wrapping_mul(31)
                .wrapping_add(view.index() as u64 + look.seed),
        )?);
        corners_px.push(
            spec.corners_mm()
                .iter()
                .filter_map(|c| cam.project(&cam_from_board.apply(c)))
                .collect(),
        );
    }
    let right = images
        .pop()
        .ok_or_else(|| RenderError::Config("no image".into()))?;
    let left = images
        .pop()
        .ok_or_else(|| RenderError::Config("no image".into()))?;
    let cr = corners_px.pop().unwrap_or_default();
    let cl = corners_px.pop().unwrap_or_default();
    Ok(ChessboardView {
        images: [left, right],
        left_from_board: *left_from_board,
        corners_px: [cl, cr],
    })
}
