//! Conversions between nalgebra and OpenCV matrices (f64).

use nalgebra::{DMatrix, Matrix3, Vector3};
use opencv::core::{Mat, MatTraitConst, CV_64F};

pub fn mat_from_rows(rows: usize, cols: usize, data: &[f64]) -> opencv::Result<Mat> {
    let m = Mat::from_slice(data)?;
    m.reshape(1, rows as i32)?.try_clone().and_then(|m| {
        debug_assert_eq!(m.cols() as usize, cols);
        Ok(m)
    })
}

pub fn mat3(m: &Matrix3<f64>) -> opencv::Result<Mat> {
    let d: Vec<f64> = (0..3)
        .flat_map(|r| (0..3).map(move |c| m[(r, c)]))
        .collect();
    mat_from_rows(3, 3, &d)
}

pub fn vec3_col(v: &Vector3<f64>) -> opencv::Result<Mat> {
    mat_from_rows(3, 1, &[v.x, v.y, v.z])
}

/// Any numeric OpenCV matrix as a dense f64 nalgebra matrix.
pub fn to_dmatrix(m: &Mat) -> opencv::Result<DMatrix<f64>> {
    let mut f = Mat::default();
    m.convert_to(&mut f, CV_64F, 1.0, 0.0)?;
    let (r, c) = (f.rows() as usize, f.cols() as usize * f.channels() as usize);
    let mut out = DMatrix::zeros(r, c);
    for i in 0..r {
        for j in 0..c {
            out[(i, j)] = *f.at_2d::<f64>(i as i32, j as i32)?;
        }
    }
    Ok(out)
}
