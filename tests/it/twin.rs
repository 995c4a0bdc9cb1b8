//! The digital twin: geometric accuracy of rendered images against OpenCV's own
//! projection, chessboards, determinism, and rig files through FileStorage.

use nalgebra::{Vector2, Vector3};
use opencv::core::{Mat, Point2f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;
use tendonscope::model::{arc_frame, Configuration, Robot};
use tendonscope::twin::{
    board_poses, render_chessboard_pair, Appearance, ChessboardSpec, RigSpec, StereoRenderer,
};
use tendonscope::vision::camera::project_points_cv;
use tendonscope::vision::rig::PoseExt;
use tendonscope::vision::{Rig, View};

fn bilinear(img: &Mat, p: Vector2<f64>) -> Option<f64> {
    let (w, h) = (img.cols() as f64, img.rows() as f64);
    if p.x < 0.0 || p.y < 0.0 || p.x >= w - 1.0 || p.y >= h - 1.0 {
        return None;
    }
    let (x, y) = (p.x.floor() as i32, p.y.floor() as i32);
    let (a, b) = (p.x - x as f64, p.y - y as f64);
    let g = |xx: i32, yy: i32| *img.at_2d::<u8>(yy, xx).unwrap() as f64;
    Some(
        g(x, y) * (1.0 - a) * (1.0 - b)
            + g(x + 1, y) * a * (1.0 - b)
            + g(x, y + 1) * (1.0 - a) * b
            + g(x + 1, y + 1) * a * b,
    )
}

/// Mean |centre offset| (px) and mean relative width error of the rendered tube.
fn tube_geometry_errors(rig: &Rig, robot: &Robot, q: &Configuration) -> Vec<(f64, f64)> {
    let look = Appearance::flat();
    let renderer = StereoRenderer::new(rig, robot, &look).unwrap();
    let imgs = renderer.render(Some(q), 0).unwrap();
    let mid = (look.background_level + look.catheter_level) / 2.0;
    let r = robot.outer_radius_mm;
    let mut out = Vec::new();
    for (side, view) in View::BOTH.into_iter().enumerate() {
        let pose = rig.cam_from_base(view).unwrap();
        let cam = rig.camera(view);
        let cam_centre_base = pose.inverse().translation.vector;
        let mut centre_err = Vec::new();
        let mut width_err = Vec::new();
        for k in 0..=40 {
            let s = q.length_mm * (0.15 + 0.7 * k as f64 / 40.0);
            let f = arc_frame(q, s);
            let side_dir = f.tangent.cross(&(f.point_mm - cam_centre_base)).normalize();
            let pts: Vec<Vector3<f64>> = [
                f.point_mm,
                f.point_mm + f.tangent * 0.5,
                f.point_mm + side_dir * r,
                f.point_mm - side_dir * r,
            ]
            .iter()
            .map(|p| pose.apply(p))
            .collect();
            let px =
                project_points_cv(cam, &nalgebra::Matrix3::identity(), &Vector3::zeros(), &pts)
                    .unwrap();
            let along = (px[1] - px[0]).normalize();
            let normal = Vector2::new(-along.y, along.x);
            let true_width = ((px[2] - px[3]).dot(&normal)).abs();
            // Walk out from the projected centre to the two mid-level crossings.
            let crossing = |sign: f64| -> Option<f64> {
                let step = 0.02;
                let mut prev = bilinear(&imgs[side], px[0])?;
                let mut d = 0.0;
                while d < 40.0 {
                    let next_d = d + step;
                    let v = bilinear(&imgs[side], px[0] + normal * (sign * next_d))?;
                    if prev >= mid && v < mid {
                        return Some(sign * (d + step * (prev - mid) / (prev - v)));
                    }
                    prev = v;
                    d = next_d;
                }
                None
            };
            let (Some(a), Some(b)) = (crossing(1.0), crossing(-1.0)) else {
                continue;
            };
            centre_err.push(((a + b) / 2.0).abs());
            width_err.push(((a - b).abs() - true_width).abs() / true_width);
        }
        assert!(
            centre_err.len() > 30,
            "too few profiles measured: {}",
            centre_err.len()
        );
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        out.push((mean(&centre_err), mean(&width_err)));
    }
    out
}

#[test]
fn rendered_tube_lies_on_projected_centreline() {
    let rig = Rig::load(crate::crate_path("calib/rig.yaml")).unwrap();
    let robot = Robot::paper(4);
    for q in [
        Configuration::from_degrees(0.0, 0.0, 160.0),
        Configuration::from_degrees(60.0, 30.0, 156.0),
        Configuration::from_degrees(80.0, 250.0, 155.0),
    ] {
        for (side, (centre, width)) in tube_geometry_errors(&rig, &robot, &q)
            .into_iter()
            .enumerate()
        {
            eprintln!(
                "q={:?} side {side}: mean centre offset {centre:.4} px, width error {:.3} %",
                q,
                width * 100.0
            );
            assert!(centre < 0.1, "centre line off by {centre} px");
            assert!(width < 0.02, "width off by {} %", width * 100.0);
        }
    }
}

#[test]
fn renderer_projection_is_opencvs() {
    let rig = Rig::load(crate::crate_path("calib/rig.yaml")).unwrap();
    let pose = rig.cam_from_base(View::Right).unwrap();
    let q = Configuration::from_degrees(70.0, 123.0, 157.0);
    let pts: Vec<Vector3<f64>> = (0..50)
        .map(|i| arc_frame(&q, 157.0 * i as f64 / 49.0).point_mm)
        .collect();
    let cv = project_points_cv(
        &rig.right,
        pose.rotation.matrix(),
        &pose.translation.vector,
        &pts,
    )
    .unwrap();
    for (p, c) in pts.iter().zip(&cv) {
        let ours = rig.right.project(&pose.apply(p)).unwrap();
        assert!((ours - c).norm() < 1e-9, "ours {ours} vs OpenCV {c}");
        // Undistortion inverts it.
        let n = rig.right.undistort(*c);
        let back = rig.right.project(&Vector3::new(n.x, n.y, 1.0)).unwrap();
        assert!((back - c).norm() < 1e-8);
    }
}

/// With every distortion model OpenCV reads (none, 4, 5 and 8 coefficients, the
/// last with the rational k4–k6 our projection divides by only when present), the
/// projection lands within 1e-9 px of `cv::projectPoints`.
#[test]
fn projection_is_opencvs_with_every_distortion_model() {
    use tendonscope::vision::camera::Camera;
    let k = nalgebra::Matrix3::new(810.0, 0.0, 322.0, 0.0, 805.0, 241.0, 0.0, 0.0, 1.0);
    let all = [-0.21, 0.12, 6e-4, -4e-4, -0.03, 0.05, -0.02, 0.01];
    let pts: Vec<Vector3<f64>> = (0..40)
        .map(|i| {
            let a = i as f64 * 0.41;
            Vector3::new(
                90.0 * a.sin(),
                70.0 * (1.7 * a).cos(),
                380.0 + 60.0 * a.cos(),
            )
        })
        .collect();
    for n in [0, 4, 5, 8] {
        let cam = Camera::new(k, &all[..n]).unwrap();
        let cv = project_points_cv(
            &cam,
            &nalgebra::Matrix3::identity(),
            &Vector3::zeros(),
            &pts,
        )
        .unwrap();
        for (p, c) in pts.iter().zip(&cv) {
            let ours = cam.project(p).unwrap();
            assert!(
                (ours - c).norm() < 1e-9,
                "{n} coefficients: ours {ours} vs OpenCV {c}"
            );
        }
    }
}

#[test]
fn chessboard_corners_found_where_rendered() {
    let rig = RigSpec::default().build();
    let spec = ChessboardSpec::default();
    let look = Appearance {
        background: tendonscope::twin::Background::Gradient,
        ..Appearance::default()
    };
    let mut all = Vec::new();
    for (i, pose) in board_poses(&spec, 3, 5, 400.0).iter().enumerate() {
        let v = render_chessboard_pair(&rig, &spec, pose, &look, i as u64).unwrap();
        for side in 0..2 {
            let mut corners: Vector<Point2f> = Vector::new();
            let found = opencv::calib3d::find_chessboard_corners(
                &v.images[side],
                Size::new(9, 6),
                &mut corners,
                opencv::calib3d::CALIB_CB_ADAPTIVE_THRESH
                    + opencv::calib3d::CALIB_CB_NORMALIZE_IMAGE,
            )
            .unwrap();
            assert!(found, "pair {i} side {side}: board not found");
            let crit = TermCriteria::new(
                TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
                50,
                1e-4,
            )
            .unwrap();
            opencv::imgproc::corner_sub_pix(
                &v.images[side],
                &mut corners,
                Size::new(5, 5),
                Size::new(-1, -1),
                crit,
            )
            .unwrap();
            for c in corners.iter() {
                let c = Vector2::new(c.x as f64, c.y as f64);
                let d = v.corners_px[side]
                    .iter()
                    .map(|t| (t - c).norm())
                    .fold(f64::MAX, f64::min);
                all.push(d);
            }
        }
    }
    let mean = all.iter().sum::<f64>() / all.len() as f64;
    let max = all.iter().cloned().fold(0.0, f64::max);
    eprintln!(
        "chessboard corners: mean {mean:.4} px, max {max:.4} px over {}",
        all.len()
    );
    assert!(mean < 0.1, "mean corner error {mean}");
    assert!(max < 0.3, "max corner error {max}");
}

#[test]
fn same_seed_same_images_other_seed_other_noise() {
    let rig = Rig::load(crate::crate_path("calib/rig.yaml")).unwrap();
    let robot = Robot::paper(4);
    let q = Configuration::from_degrees(40.0, 100.0, 157.0);
    let render = |seed| {
        StereoRenderer::new(
            &rig,
            &robot,
            &Appearance {
                seed,
                ..Appearance::default()
            },
        )
        .unwrap()
        .render(Some(&q), 3)
        .unwrap()
    };
    let a = render(5);
    let b = render(5);
    let c = render(6);
    for side in 0..2 {
        let (da, dc) = (a[side].data_bytes().unwrap(), c[side].data_bytes().unwrap());
        assert_eq!(
            da,
            b[side].data_bytes().unwrap(),
            "same seed must give identical images"
        );
        let differing = da.iter().zip(dc).filter(|(x, y)| x != y).count();
        assert!(
            differing > da.len() / 4,
            "another seed changed only {differing} pixels"
        );
    }
}

#[test]
fn rig_round_trip_through_filestorage() {
    let rig = Rig::load(crate::crate_path("calib/rig.yaml")).unwrap();
    assert!((rig.baseline_mm() - 60.0).abs() < 1e-9);
    let tmp = crate::scratch();
    let dir = tmp.path();
    let p = dir.join("rig.yaml");
    let mut r2 = rig.clone();
    r2.rms_stereo_px = Some(0.25);
    r2.save(&p).unwrap();
    let back = Rig::load(&p).unwrap();
    assert_eq!(back.rms_stereo_px, Some(0.25));
    assert!((back.left.k - rig.left.k).amax() < 1e-12);
    assert!(
        (back.right_from_left.translation.vector - rig.right_from_left.translation.vector).amax()
            < 1e-12
    );
    assert!(
        (back.left_from_base.unwrap().rotation.matrix()
            - rig.left_from_base.unwrap().rotation.matrix())
        .amax()
            < 1e-12
    );
    // The base frame is the documented one: the straight catheter's tip is below its base.
    let base_px = rig.project_base(View::Left, &Vector3::zeros()).unwrap();
    let tip_px = rig
        .project_base(View::Left, &Vector3::new(0.0, 0.0, 160.0))
        .unwrap();
    assert!(
        tip_px.y > base_px.y + 250.0,
        "catheter hangs down: base {base_px}, tip {tip_px}"
    );
    assert!((tip_px.x - 320.0).abs() < 20.0 && (base_px.x - 320.0).abs() < 20.0);
}

#[test]
fn file_written_by_opencv_loads() {
    // Literal file written by OpenCV's FileStorage from Python (tests/data).
    let rig = Rig::load(crate::crate_path("tests/data/opencv-written-rig.yaml")).unwrap();
    assert_eq!((rig.image_width, rig.image_height), (640, 480));
    assert!((rig.left.fx() - 812.5).abs() < 1e-12);
    assert!((rig.right_from_left.translation.vector.x + 59.7).abs() < 1e-12);
    assert_eq!(rig.rms_stereo_px, Some(0.31));
    assert!(rig.left_from_base.is_none());
}

#[test]
fn broken_rig_files_name_the_field() {
    let tmp = crate::scratch();
    let dir = tmp.path();
    let good = std::fs::read_to_string(crate::crate_path("calib/rig.yaml")).unwrap();
    let cut = |field: &str| {
        // Drop a top-level key and its indented block.
        let mut out = String::new();
        let mut skipping = false;
        for line in good.lines() {
            if line.starts_with(&format!("{field}:")) {
                skipping = true;
                continue;
            }
            if skipping && line.starts_with("   ") {
                continue;
            }
            skipping = false;
            out.push_str(line);
            out.push('\n');
        }
        out
    };
    for field in ["K1", "D2", "T", "image_width"] {
        let p = dir.join(format!("no-{field}.yaml"));
        std::fs::write(&p, cut(field)).unwrap();
        let e = Rig::load(&p).unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
    assert!(Rig::load(dir.join("absent.yaml"))
        .unwrap_err()
        .to_string()
        .contains("absent.yaml"));
}

/// A registered base's covariance (`base_cov`) is written with the rig and read back
/// as written; one that is not a covariance, or one without a base, names the field.
#[test]
fn a_base_covariance_round_trips_and_a_broken_one_names_its_field() {
    use tendonscope::vision::rig::BaseCovariance;
    let rig = Rig::load(crate::crate_path("calib/rig.yaml")).unwrap();
    let tmp = crate::scratch();
    let dir = tmp.path();
    // A covariance with correlations: A Aᵀ of a fixed, non-symmetric A.
    let a = nalgebra::Matrix6::from_fn(|i, k| {
        1e-3 * ((i * 7 + k * 3) % 5) as f64 + if i == k { 2e-3 } else { 0.0 }
    });
    let c = a * a.transpose();
    let mut with = rig.clone();
    with.base_covariance = Some(BaseCovariance(c));
    let p = dir.join("rig.yaml");
    with.save(&p).unwrap();
    let back = Rig::load(&p).unwrap().base_covariance.unwrap();
    assert!((back.0 - c).amax() < 1e-12 * c.amax(), "{}", back.0 - c);
    // Without one the rig has none.
    assert!(rig.base_covariance.is_none());
    let good = std::fs::read_to_string(&p).unwrap();
    let cov_at = good.find("base_cov:").unwrap();
    let head = &good[..cov_at];
    let tail_at = good[cov_at..]
        .find("\nrms_")
        .map(|k| cov_at + k + 1)
        .unwrap_or(good.len());
    let tail = &good[tail_at..];
    let values =
        |m: &nalgebra::Matrix6<f64>| -> Vec<f64> { (0..36).map(|k| m[(k / 6, k % 6)]).collect() };
    let mut asymmetric = c;
    asymmetric[(0, 5)] += 1e-3;
    let mut negative = c;
    negative[(2, 2)] = -1e-4;
    for (name, entry, says) in [
        (
            "asym",
            cv_matrix("base_cov", 6, 6, &values(&asymmetric)),
            "symmetric",
        ),
        (
            "neg",
            cv_matrix("base_cov", 6, 6, &values(&negative)),
            "negative",
        ),
        ("size", cv_matrix("base_cov", 3, 3, &[1.0; 9]), "6x6"),
    ] {
        let q = dir.join(format!("{name}.yaml"));
        std::fs::write(&q, format!("{head}{entry}{tail}")).unwrap();
        let e = Rig::load(&q).unwrap_err().to_string();
        assert!(e.contains("base_cov") && e.contains(says), "{name}: {e}");
    }
    // A covariance of a base the file does not have.
    let mut no_base = rig.clone();
    no_base.left_from_base = None;
    let q = dir.join("no-base.yaml");
    no_base.save(&q).unwrap();
    let text = std::fs::read_to_string(&q).unwrap() + &cv_matrix("base_cov", 6, 6, &values(&c));
    std::fs::write(&q, text).unwrap();
    let e = Rig::load(&q).unwrap_err().to_string();
    assert!(
        e.contains("base_cov") && e.contains("without a base"),
        "{e}"
    );
}

/// An OpenCV FileStorage matrix entry.
pub fn cv_matrix(name: &str, rows: usize, cols: usize, data: &[f64]) -> String {
    let v: Vec<String> = data.iter().map(|x| format!("{x:e}")).collect();
    format!(
        "{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]\n",
        v.join(", ")
    )
}

/// A lab's calibration as per-camera world→camera poses, one rotation stored at
/// float precision: `rig --from-poses` composes the stereo pose, puts the base at
/// the world origin, and re-orthonormalises the rotation with a warning; a matrix
/// far from a rotation is still refused, naming its field.
#[test]
fn a_rig_from_two_world_to_camera_poses() {
    use tendonscope::vision::rig::PoseExt;
    let truth = Rig::load(crate::crate_path("calib/rig.yaml")).unwrap();
    let left_from_world = truth.left_from_base.unwrap();
    let right_from_world = truth.right_from_left * left_from_world;
    let row_major =
        |m: &nalgebra::Matrix3<f64>| -> Vec<f64> { (0..9).map(|k| m[(k / 3, k % 3)]).collect() };
    let k = |c: &tendonscope::vision::Camera| row_major(&c.k);
    let d = |c: &tendonscope::vision::Camera| c.dist[..5].to_vec();
    let write = |r2: &[f64]| {
        let t1 = left_from_world.translation.vector;
        let t2 = right_from_world.translation.vector;
        let mut y = String::from("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n");
        y += &cv_matrix("K1", 3, 3, &k(&truth.left));
        y += &cv_matrix("D1", 1, 5, &d(&truth.left));
        y += &cv_matrix("R1", 3, 3, &row_major(left_from_world.rotation.matrix()));
        y += &cv_matrix("T1", 3, 1, &[t1.x, t1.y, t1.z]);
        y += &cv_matrix("K2", 3, 3, &k(&truth.right));
        y += &cv_matrix("D2", 1, 5, &d(&truth.right));
        y += &cv_matrix("R2", 3, 3, r2);
        y += &cv_matrix("T2", 3, 1, &[t2.x, t2.y, t2.z]);
        y
    };
    let tmp = crate::scratch();
    let poses = tmp.path().join("poses.yaml");
    let out = tmp.path().join("rig.yaml");
    // R2 at float precision: |RᵀR − I| ≈ 1e-7.
    let r2: Vec<f64> = row_major(right_from_world.rotation.matrix())
        .iter()
        .map(|v| *v as f32 as f64)
        .collect();
    let from_poses = || {
        super::cli::bin()
            .args(["rig", "--from-poses"])
            .arg(&poses)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    std::fs::write(&poses, write(&r2)).unwrap();
    let o = from_poses();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("nearest rotation"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let rig = Rig::load(&out).unwrap();
    // Float precision is ~6e-8 of a unit vector: the stereo pose to that order.
    let dr =
        (rig.right_from_left.rotation.matrix() - truth.right_from_left.rotation.matrix()).amax();
    let dt =
        (rig.right_from_left.translation.vector - truth.right_from_left.translation.vector).norm();
    assert!(dr < 1e-6 && dt < 1e-3, "R off by {dr}, T off by {dt} mm");
    // The base frame is the world frame: the world origin projects where the
    // truth's base does.
    let base = rig.left_from_base.unwrap();
    assert!((base.apply(&Vector3::zeros()) - left_from_world.translation.vector).norm() < 1e-9);
    // 5e-3 off a rotation: refused, naming R2.
    let mut bad = r2.clone();
    bad[0] += 5e-3;
    std::fs::write(&poses, write(&bad)).unwrap();
    let o = from_poses();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("`R2` is not a rotation"), "{e}");
}
