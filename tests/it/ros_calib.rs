//! `tendonscope rig --camera-info` and `--kalibr`: a known rig written out the way
//! ROS's stereo calibration (rectification by OpenCV's own `stereoRectify`) and
//! Kalibr write it, read back to the same intrinsics and extrinsic.

use crate::cli::bin;
use opencv::core::{Mat, Size};
use opencv::prelude::*;
use std::path::Path;
use tendonscope::vision::Rig;

fn mat(rows: usize, cols: usize, v: &[f64]) -> Mat {
    Mat::new_rows_cols_with_data(rows as i32, cols as i32, v)
        .unwrap()
        .try_clone()
        .unwrap()
}

fn values(m: &Mat) -> Vec<f64> {
    m.data_typed::<f64>().unwrap().to_vec()
}

fn list(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:.17e}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn ros_matrix(rows: usize, cols: usize, v: &[f64]) -> String {
    format!("  rows: {rows}\n  cols: {cols}\n  data: [{}]\n", list(v))
}

fn rig_cli(args: &[&str], out: &Path) -> std::process::Output {
    bin()
        .arg("rig")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// The bar of #10: points in front of the rig, projected through the imported rig
/// (tendonscope's model), land within 1e-6 px of `cv::projectPoints` with the
/// original parameters.
fn assert_projects_like_opencv(original: &Rig, imported: &Rig) {
    use nalgebra::Vector3;
    use opencv::core::{Point2d, Point3d, Vector};
    use tendonscope::vision::rig::PoseExt;
    let points: Vec<Vector3<f64>> = (0..60)
        .map(|i| {
            let a = i as f64 * 0.37;
            Vector3::new(
                60.0 * a.sin(),
                40.0 * (1.3 * a).cos(),
                330.0 + 90.0 * (0.7 * a).sin(),
            )
        })
        .collect();
    let cv_points: Vector<Point3d> = points.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
    let mut worst: f64 = 0.0;
    for right in [false, true] {
        let (cam, imported_cam) = if right {
            (&original.right, &imported.right)
        } else {
            (&original.left, &imported.left)
        };
        let (rvec, tvec) = if right {
            let r = mat(
                3,
                3,
                original
                    .right_from_left
                    .rotation
                    .matrix()
                    .transpose()
                    .as_slice(),
            );
            let mut rv = Mat::default();
            opencv::calib3d::rodrigues_def(&r, &mut rv).unwrap();
            let t = original.right_from_left.translation.vector;
            (rv, mat(3, 1, &[t.x, t.y, t.z]))
        } else {
            (mat(3, 1, &[0.0; 3]), mat(3, 1, &[0.0; 3]))
        };
        let mut out = Vector::<Point2d>::new();
        opencv::calib3d::project_points_def(
            &cv_points,
            &rvec,
            &tvec,
            &mat(3, 3, cam.k.transpose().as_slice()),
            &mat(1, 8, &cam.dist),
            &mut out,
        )
        .unwrap();
        for (p, q) in points.iter().zip(out.iter()) {
            let x = if right {
                imported.right_from_left.apply(p)
            } else {
                *p
            };
            let px = imported_cam.project(&x).unwrap();
            worst = worst.max((px.x - q.x).abs().max((px.y - q.y).abs()));
        }
    }
    assert!(worst < 1e-6, "worst {worst:e} px from cv::projectPoints");
}

/// Both rigs agree: cameras exactly, the extrinsic to rounding.
fn assert_same_rig(a: &Rig, b: &Rig, dist_len: usize) {
    assert_eq!(
        (a.image_width, a.image_height),
        (b.image_width, b.image_height)
    );
    for (ca, cb) in [(&a.left, &b.left), (&a.right, &b.right)] {
        assert!((ca.k - cb.k).abs().max() < 1e-9, "{} vs {}", ca.k, cb.k);
        for i in 0..dist_len {
            assert!((ca.dist[i] - cb.dist[i]).abs() < 1e-12);
        }
    }
    let (ra, rb) = (
        a.right_from_left.rotation.matrix(),
        b.right_from_left.rotation.matrix(),
    );
    assert!((ra - rb).abs().max() < 1e-9, "{ra} vs {rb}");
    let (ta, tb) = (
        a.right_from_left.translation.vector,
        b.right_from_left.translation.vector,
    );
    assert!((ta - tb).norm() < 1e-6, "{ta} vs {tb} mm");
}

#[test]
fn camera_info_files_from_a_stereo_calibration_give_back_the_rig() {
    let tmp = crate::scratch();
    let rig = Rig::load(crate::crate_path("fixtures/sweep/rig.yaml")).unwrap();
    let k = |c: &tendonscope::vision::camera::Camera| mat(3, 3, c.k.transpose().as_slice());
    let d = |c: &tendonscope::vision::camera::Camera| mat(1, 5, &c.dist[..5]);
    let r = mat(
        3,
        3,
        rig.right_from_left.rotation.matrix().transpose().as_slice(),
    );
    let t = rig.right_from_left.translation.vector;
    let t = mat(3, 1, &[t.x, t.y, t.z]);
    let (mut r1, mut r2, mut p1, mut p2, mut q) = (
        Mat::default(),
        Mat::default(),
        Mat::default(),
        Mat::default(),
        Mat::default(),
    );
    let size = Size::new(rig.image_width as i32, rig.image_height as i32);
    opencv::calib3d::stereo_rectify_def(
        &k(&rig.left),
        &d(&rig.left),
        &k(&rig.right),
        &d(&rig.right),
        size,
        &r,
        &t,
        &mut r1,
        &mut r2,
        &mut p1,
        &mut p2,
        &mut q,
    )
    .unwrap();
    // ROS keeps the baseline in metres: OpenCV's P2 carries it in T's unit (mm).
    let mut p2v = values(&p2);
    p2v[3] *= 1e-3;
    let write = |name: &str, cam: &tendonscope::vision::camera::Camera, rect: &Mat, p: &[f64]| {
        let kk: Vec<f64> = cam.k.transpose().as_slice().to_vec();
        let text = format!(
            "image_width: {}\nimage_height: {}\ncamera_name: {name}\ncamera_matrix:\n{}distortion_model: plumb_bob\ndistortion_coefficients:\n{}rectification_matrix:\n{}projection_matrix:\n{}",
            rig.image_width,
            rig.image_height,
            ros_matrix(3, 3, &kk),
            ros_matrix(1, 5, &cam.dist[..5]),
            ros_matrix(3, 3, &values(rect)),
            ros_matrix(3, 4, p),
        );
        let path = tmp.path().join(format!("{name}.yaml"));
        std::fs::write(&path, text).unwrap();
        path
    };
    let left = write("left", &rig.left, &r1, &values(&p1));
    let right = write("right", &rig.right, &r2, &p2v);
    let out = tmp.path().join("rig.yaml");
    let o = rig_cli(
        &[
            "--camera-info",
            left.to_str().unwrap(),
            right.to_str().unwrap(),
        ],
        &out,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("register-base"));
    let back = Rig::load(&out).unwrap();
    assert_same_rig(&rig, &back, 5);
    assert_projects_like_opencv(&rig, &back);
    assert!(back.left_from_base.is_none());
    // The right file without a baseline is refused, naming the field.
    let flat = write("right", &rig.right, &r2, &values(&p1));
    let o = rig_cli(
        &[
            "--camera-info",
            left.to_str().unwrap(),
            flat.to_str().unwrap(),
        ],
        &out,
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("`projection_matrix`"),
        "{err}"
    );
}

#[test]
fn a_kalibr_camchain_gives_back_the_rig_and_fisheye_models_are_refused() {
    let tmp = crate::scratch();
    let mut rig = Rig::load(crate::crate_path("fixtures/sweep/rig.yaml")).unwrap();
    // Kalibr's radtan has four coefficients: the rig's k3 dropped on both sides.
    for c in [&mut rig.left, &mut rig.right] {
        c.dist[4] = 0.0;
    }
    let cam = |c: &tendonscope::vision::camera::Camera, model: &str, extra: &str| {
        format!(
            "  camera_model: pinhole\n  intrinsics: [{}]\n  distortion_model: {model}\n  distortion_coeffs: [{}]\n  resolution: [{}, {}]\n  rostopic: /cam/image_raw\n{extra}",
            list(&[c.k[(0, 0)], c.k[(1, 1)], c.k[(0, 2)], c.k[(1, 2)]]),
            list(&c.dist[..4]),
            rig.image_width,
            rig.image_height
        )
    };
    let (r, t) = (
        rig.right_from_left.rotation.matrix(),
        rig.right_from_left.translation.vector,
    );
    let rows: Vec<String> = (0..3)
        .map(|i| {
            format!(
                "  - [{}]",
                list(&[r[(i, 0)], r[(i, 1)], r[(i, 2)], t[i] * 1e-3])
            )
        })
        .chain(std::iter::once("  - [0.0, 0.0, 0.0, 1.0]".to_string()))
        .collect();
    let extrinsic = format!(
        "  T_cn_cnm1:\n{}\n",
        rows.join("\n").replace("  - ", "    - ")
    );
    // A zero skew in K: the fixture's K has none either.
    assert_eq!(rig.left.k[(0, 1)], 0.0);
    let text = format!(
        "cam0:\n{}cam1:\n{}",
        cam(&rig.left, "radtan", ""),
        cam(&rig.right, "radtan", &extrinsic)
    );
    let path = tmp.path().join("camchain.yaml");
    std::fs::write(&path, &text).unwrap();
    let out = tmp.path().join("rig.yaml");
    let o = rig_cli(&["--kalibr", path.to_str().unwrap()], &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let back = Rig::load(&out).unwrap();
    assert_same_rig(&rig, &back, 4);
    assert_projects_like_opencv(&rig, &back);
    std::fs::write(
        &path,
        text.replacen(
            "distortion_model: radtan",
            "distortion_model: equidistant",
            1,
        ),
    )
    .unwrap();
    let o = rig_cli(&["--kalibr", path.to_str().unwrap()], &out);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success()
            && err.contains("`cam0.distortion_model`")
            && err.contains("equidistant"),
        "{err}"
    );
}
