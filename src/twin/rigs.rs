//! Plausible stereo rigs built from a few physical numbers: two toe-in cameras looking
//! at the catheter from the side, the catheter hanging down the image.

use crate::vision::camera::Camera;
use crate::vision::rig::{pose, Pose, Rig};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RigSpec {
    pub image_width: u32,
    pub image_height: u32,
    pub focal_px: f64,
    pub baseline_mm: f64,
    /// Distance from the cameras' midpoint to the catheter axis.
    pub distance_mm: f64,
    /// Point on the rest axis (base z) both cameras aim at.
    pub aim_z_mm: f64,
    /// Azimuth of the viewing direction around the base z axis: 0 = cameras on the
    /// base −y side looking along +y.
    pub view_azimuth_deg: f64,
    /// Left and right distortion (k1 k2 p1 p2 k3).
    pub dist_left: [f64; 5],
    pub dist_right: [f64; 5],
    /// Cameras this far apart in azimuth around the aim point (deg), each at its own
    /// distance (`distance_mm` left, `distance_right_mm` right), instead of a
    /// side-by-side pair `baseline_mm` apart.
    pub separation_deg: Option<f64>,
    pub distance_right_mm: Option<f64>,
}

impl Default for RigSpec {
    fn default() -> Self {
        RigSpec {
            image_width: 640,
            image_height: 480,
            focal_px: 800.0,
            baseline_mm: 60.0,
            distance_mm: 400.0,
            aim_z_mm: 85.0,
            view_azimuth_deg: 0.0,
            dist_left: [-0.21, 0.12, 0.0006, -0.0004, -0.03],
            dist_right: [-0.19, 0.10, -0.0005, 0.0003, -0.02],
            separation_deg: None,
            distance_right_mm: None,
        }
    }
}

/// Camera pose (camera from base) of a camera at `centre` aiming at `aim`, image
/// down along base +z.
fn look_at(centre: Vector3<f64>, aim: Vector3<f64>) -> Pose {
    let f = (aim - centre).normalize();
    let down = (Vector3::z() - f * f.z).normalize();
    let x = down.cross(&f);
    // Rows: camera axes expressed in the base frame.
    let r = Matrix3::from_rows(&[x.transpose(), down.transpose(), f.transpose()]);
    pose(r, -(r * centre))
}

impl RigSpec {
    pub fn build(&self) -> Rig {
        let az = self.view_azimuth_deg.to_radians();
        // Viewing direction (horizontal) and the cameras' x axis (= −x_base at az 0).
        let view = Vector3::new(-az.sin(), az.cos(), 0.0);
        let cam_x = Vector3::z().cross(&view); // down × forward
        let mid = -view * self.distance_mm + Vector3::new(0.0, 0.0, self.aim_z_mm);
        let aim = Vector3::new(0.0, 0.0, self.aim_z_mm);
        let (c_left, c_right) = match self.separation_deg {
            None => (
                mid - cam_x * (self.baseline_mm / 2.0),
                mid + cam_x * (self.baseline_mm / 2.0),
            ),
            Some(sep) => {
                // On a circle around the aim point: the left camera turned by −sep/2
                // from the view direction, the right by +sep/2.
                let at = |da: f64, d: f64| {
                    let a = az + da.to_radians();
                    aim - Vector3::new(-a.sin(), a.cos(), 0.0) * d
                };
                (
                    at(-sep / 2.0, self.distance_mm),
                    at(
                        sep / 2.0,
                        self.distance_right_mm.unwrap_or(self.distance_mm),
                    ),
                )
            }
        };
        let left_from_base = look_at(c_left, aim);
        let right_from_base = look_at(c_right, aim);
        let right_from_left = right_from_base * left_from_base.inverse();
        let k = |dx: f64, dy: f64, df: f64| {
            Matrix3::new(
                self.focal_px * (1.0 + df),
                0.0,
                self.image_width as f64 / 2.0 + dx,
                0.0,
                self.focal_px * (1.0 + df) * 1.001,
                self.image_height as f64 / 2.0 + dy,
                0.0,
                0.0,
                1.0,
            )
        };
        Rig {
            image_width: self.image_width,
            image_height: self.image_height,
            // Slightly different, realistic intrinsics per camera.
            left: Camera {
                k: k(4.3, -3.1, 0.0),
                dist: pad(self.dist_left),
                dist_len: 5,
            },
            right: Camera {
                k: k(-2.7, 5.2, 0.004),
                dist: pad(self.dist_right),
                dist_len: 5,
            },
            right_from_left,
            left_from_base: Some(left_from_base),
            base_covariance: None,
            rms_left_px: None,
            rms_right_px: None,
            rms_stereo_px: None,
        }
    }
}

fn pad(d: [f64; 5]) -> [f64; 8] {
    let mut o = [0.0; 8];
    o[..5].copy_from_slice(&d);
    o
}
