//! The looks and rigs `tendonscope eval` draws at random, from documented ranges: a
//! user's light, camera and rig are not the ones the pipeline was tuned on.

use crate::model::{Configuration, LoadModel, SlackRule};
use crate::twin::{Appearance, Background, RigSpec};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// The ranges every look is drawn from (uniformly).
pub mod ranges {
    pub const LIGHT_AZIMUTH_DEG: (f64, f64) = (0.0, 360.0);
    pub const LIGHT_ELEVATION_DEG: (f64, f64) = (15.0, 75.0);
    pub const BRIGHTNESS: (f64, f64) = (0.7, 1.2);
    pub const CONTRAST: (f64, f64) = (0.5, 1.0);
    pub const NOISE_SIGMA: (f64, f64) = (1.0, 4.0);
    pub const BLUR_SIGMA_PX: (f64, f64) = (0.5, 1.2);
    pub const FOCAL_PX: (f64, f64) = (700.0, 1000.0);
    pub const BASELINE_MM: (f64, f64) = (50.0, 90.0);
    pub const DISTANCE_MM: (f64, f64) = (350.0, 500.0);
    pub const VIEW_AZIMUTH_DEG: (f64, f64) = (-40.0, 40.0);
    pub const THETA_DEG: (f64, f64) = (0.0, 90.0);
    pub const PHI_DEG: (f64, f64) = (0.0, 360.0);
    /// Around the no-slack length (mm).
    pub const LENGTH_OFFSET_MM: (f64, f64) = (-0.5, 0.5);
}

/// One look and rig.
#[derive(Debug, Clone, Serialize)]
pub struct Look {
    pub appearance: Appearance,
    pub rig: RigSpec,
}

fn draw(rng: &mut ChaCha8Rng, (lo, hi): (f64, f64)) -> f64 {
    rng.gen_range(lo..hi)
}

impl Look {
    /// A look drawn from [`ranges`]; every background kind equally often.
    pub fn random(rng: &mut ChaCha8Rng) -> Look {
        let appearance = Appearance {
            seed: rng.gen(),
            light_azimuth_deg: draw(rng, ranges::LIGHT_AZIMUTH_DEG),
            light_elevation_deg: draw(rng, ranges::LIGHT_ELEVATION_DEG),
            brightness: draw(rng, ranges::BRIGHTNESS),
            contrast: draw(rng, ranges::CONTRAST),
            noise_sigma: draw(rng, ranges::NOISE_SIGMA),
            blur_sigma_px: draw(rng, ranges::BLUR_SIGMA_PX),
            background: match rng.gen_range(0..3) {
                0 => Background::Plain,
                1 => Background::Gradient,
                _ => Background::Cluttered,
            },
            ..Appearance::default()
        };
        let rig = RigSpec {
            focal_px: draw(rng, ranges::FOCAL_PX),
            baseline_mm: draw(rng, ranges::BASELINE_MM),
            distance_mm: draw(rng, ranges::DISTANCE_MM),
            view_azimuth_deg: draw(rng, ranges::VIEW_AZIMUTH_DEG),
            ..RigSpec::default()
        };
        Look { appearance, rig }
    }
}

/// A shape drawn from [`ranges`]: θ and ϕ uniform, the length within
/// [`ranges::LENGTH_OFFSET_MM`] of the no-slack length.
pub fn random_shape(model: &LoadModel, rng: &mut ChaCha8Rng) -> Option<Configuration> {
    let theta = draw(rng, ranges::THETA_DEG).to_radians();
    let phi = draw(rng, ranges::PHI_DEG).to_radians();
    let offset = draw(rng, ranges::LENGTH_OFFSET_MM);
    let q = model
        .no_slack(theta, phi, SlackRule::WorstCase)
        .ok()?
        .configuration;
    Some(Configuration {
        length_mm: q.length_mm + offset,
        ..q
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Robot;
    use rand::SeedableRng;

    #[test]
    fn looks_and_shapes_stay_in_their_ranges_and_follow_the_seed() {
        let model = LoadModel::new(Robot::paper(4));
        let mut rng = ChaCha8Rng::seed_from_u64(10_001);
        let mut kinds = std::collections::HashSet::new();
        for _ in 0..60 {
            let l = Look::random(&mut rng);
            let a = &l.appearance;
            assert!((15.0..75.0).contains(&a.light_elevation_deg));
            assert!((0.5..1.0).contains(&a.contrast));
            assert!((700.0..1000.0).contains(&l.rig.focal_px));
            assert!((-40.0..40.0).contains(&l.rig.view_azimuth_deg));
            kinds.insert(format!("{:?}", a.background));
            let q = random_shape(&model, &mut rng).unwrap();
            assert!(q.theta_deg() < 90.0);
            let n = model
                .no_slack(q.theta_rad, q.phi_rad, SlackRule::WorstCase)
                .unwrap()
                .configuration;
            assert!((q.length_mm - n.length_mm).abs() <= 0.5);
        }
        assert_eq!(kinds.len(), 3);
        let again = Look::random(&mut ChaCha8Rng::seed_from_u64(10_001));
        let first = Look::random(&mut ChaCha8Rng::seed_from_u64(10_001));
        assert_eq!(again.appearance, first.appearance);
    }
}
