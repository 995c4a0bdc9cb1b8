//! The registration's unknowns and their packing into the solver's vector: the base
//! pose's correction (a rotation vector and a translation, both in the guessed base
//! frame), the rest length, and each bent recording's (θ, Lc).

use crate::vision::rig::{pose, Pose};
use nalgebra::{DVector, Rotation3, Vector3};

/// Forward-difference steps: rotation (rad), translation (mm), length (mm), bend θ (rad).
const ROTATION_STEP: f64 = 1e-5;
const LENGTH_STEP_MM: f64 = 1e-3;
/// The iterations stop when the rotation moves by less than this (rad) and every
/// other parameter by less than [`STOP_OTHER`] (mm or rad).
const STOP_ROTATION: f64 = 1e-7;
const STOP_OTHER: f64 = 1e-5;

/// One bent recording's shape: ϕ is its tendon's; θ and Lc are fitted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BendParams {
    /// Signed while solving; the bend is |θ|.
    pub theta_rad: f64,
    pub length_mm: f64,
}

/// What the fit holds as started, because nothing in its recordings measures it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Held {
    /// The rest length, when it is known (the robot's `L0`).
    pub rest_length: bool,
    /// The rotation about the rest axis: only a bend turns it.
    pub turn: bool,
    /// The base point along the rest axis: only an end read places it.
    pub along_axis: bool,
    /// Per bend, its length: only its end places it.
    pub bend_lengths: Vec<bool>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// Rotation vector applied after the guessed base rotation (rad).
    pub rotation: Vector3<f64>,
    /// Translation in the guessed base frame (mm).
    pub translation_mm: Vector3<f64>,
    pub rest_length_mm: f64,
    pub bends: Vec<BendParams>,
}

/// Index layout of the packed vector.
const ROTATION: usize = 0;
const TRANSLATION: usize = 3;
const REST_LENGTH: usize = 6;
const BENDS: usize = 7;

impl Params {
    pub fn pack(&self) -> DVector<f64> {
        let mut v = Vec::with_capacity(BENDS + 2 * self.bends.len());
        v.extend(self.rotation.iter());
        v.extend(self.translation_mm.iter());
        v.push(self.rest_length_mm);
        for b in &self.bends {
            v.push(b.theta_rad);
            v.push(b.length_mm);
        }
        DVector::from_vec(v)
    }

    pub fn unpack(v: &DVector<f64>) -> Params {
        let at = |k: usize| Vector3::new(v[k], v[k + 1], v[k + 2]);
        Params {
            rotation: at(ROTATION),
            translation_mm: at(TRANSLATION),
            rest_length_mm: v[REST_LENGTH],
            bends: (BENDS..v.len())
                .step_by(2)
                .map(|k| BendParams {
                    theta_rad: v[k],
                    length_mm: v[k + 1],
                })
                .collect(),
        }
    }

    /// The base pose: the guess corrected by these parameters.
    pub fn base(&self, guess: &Pose) -> Pose {
        let rot = Rotation3::new(self.rotation);
        let r = guess.rotation.matrix() * rot.matrix();
        pose(
            r,
            guess.translation.vector + guess.rotation * self.translation_mm,
        )
    }

    /// Forward-difference steps, per packed parameter.
    pub fn steps(bends: usize) -> Vec<f64> {
        let mut s = vec![ROTATION_STEP; 3];
        s.extend([LENGTH_STEP_MM; 4]);
        for _ in 0..bends {
            s.extend([ROTATION_STEP, LENGTH_STEP_MM]);
        }
        s
    }

    /// Stop thresholds, per packed parameter.
    pub fn stop(bends: usize) -> Vec<f64> {
        let mut s = vec![STOP_ROTATION; 3];
        s.resize(BENDS + 2 * bends, STOP_OTHER);
        s
    }

    /// Which packed parameters are held: those `held` names.
    pub fn held(held: &Held) -> Vec<bool> {
        let mut h = vec![false; BENDS + 2 * held.bend_lengths.len()];
        h[REST_LENGTH] = held.rest_length;
        h[ROTATION + 2] = held.turn;
        h[Self::ALONG_AXIS] = held.along_axis;
        for (k, unread) in held.bend_lengths.iter().enumerate() {
            h[BENDS + 2 * k + 1] = *unread;
        }
        h
    }

    /// Indices of the rotation and translation among the packed parameters, for
    /// reading their variances.
    pub const ROTATION_RANGE: std::ops::Range<usize> = ROTATION..ROTATION + 3;
    pub const TRANSLATION_RANGE: std::ops::Range<usize> = TRANSLATION..TRANSLATION + 3;
    /// Index of the translation along the rest axis.
    pub const ALONG_AXIS: usize = TRANSLATION + 2;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packing_round_trips_and_the_layout_matches_steps_and_holds() {
        let p = Params {
            rotation: Vector3::new(0.01, -0.02, 0.3),
            translation_mm: Vector3::new(1.0, 2.0, 3.0),
            rest_length_mm: 160.0,
            bends: vec![
                BendParams {
                    theta_rad: 0.7,
                    length_mm: 157.0,
                },
                BendParams {
                    theta_rad: -0.6,
                    length_mm: 158.0,
                },
            ],
        };
        let v = p.pack();
        assert_eq!(v.len(), 11);
        assert_eq!(Params::unpack(&v), p);
        assert_eq!(v[REST_LENGTH], 160.0);
        let steps = Params::steps(2);
        assert_eq!(steps.len(), 11);
        assert_eq!(
            (steps[2], steps[6], steps[7], steps[10]),
            (1e-5, 1e-3, 1e-5, 1e-3)
        );
        assert_eq!(Params::stop(2)[3], STOP_OTHER);
        let held = Params::held(&Held {
            rest_length: true,
            bend_lengths: vec![false, false],
            ..Held::default()
        });
        assert_eq!(held.len(), 11);
        assert_eq!(held.iter().filter(|h| **h).count(), 1);
        assert!(held[6]);
        let held = Params::held(&Held {
            turn: true,
            along_axis: true,
            bend_lengths: vec![false, true],
            ..Held::default()
        });
        assert_eq!(held.iter().filter(|h| **h).count(), 3);
        assert!(held[2] && held[5] && held[10]);
    }

    #[test]
    fn the_base_moves_by_the_correction_in_the_guessed_frame() {
        // Guess: base axes rotated 90° about the camera's z; a correction of 1 mm
        // along the base's x moves the base point along the camera's y.
        let guess = pose(
            *Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2).matrix(),
            Vector3::new(0.0, 0.0, 400.0),
        );
        let p = Params {
            rotation: Vector3::zeros(),
            translation_mm: Vector3::new(1.0, 0.0, 0.0),
            rest_length_mm: 160.0,
            bends: Vec::new(),
        };
        let b = p.base(&guess);
        assert!((b.translation.vector - Vector3::new(0.0, 1.0, 400.0)).norm() < 1e-12);
    }
}
