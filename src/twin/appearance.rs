//! Appearance options of the renderer: everything a test varies so that the pipeline
//! meets its bars on more than one look.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Background {
    /// A uniform level (for geometric tests).
    Plain,
    /// A linear gradient across the image.
    Gradient,
    /// Gradient, low-frequency texture and random clutter (blobs, bars, lines).
    Cluttered,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Appearance {
    /// Seed of every random choice (clutter, texture phase, noise).
    pub seed: u64,
    /// Light direction in the base frame: azimuth from x towards y, and elevation
    /// above the x–y plane towards −z (towards the mount).
    pub light_azimuth_deg: f64,
    pub light_elevation_deg: f64,
    /// Overall gain on every grey level.
    pub brightness: f64,
    /// Catheter-to-background contrast factor (1 = default).
    pub contrast: f64,
    /// Sensor noise, standard deviation in grey levels (8-bit).
    pub noise_sigma: f64,
    /// Optical blur, Gaussian sigma in pixels.
    pub blur_sigma_px: f64,
    pub background: Background,
    /// Mean background grey level (0–255).
    pub background_level: f64,
    /// Catheter grey level under full light (0–255).
    pub catheter_level: f64,
    /// Uniform catheter and mount colour: for geometric tests of edges.
    pub flat_shading: bool,
    /// Draw the catheter (false: an empty scene, only the mount).
    pub catheter: bool,
    /// A rigid tip cap this long (mm) past the bending section's end (0: none), of
    /// this grey level under full light (default: the catheter's).
    pub cap_length_mm: f64,
    pub cap_level: Option<f64>,
    /// The mount's (sheath's) grey level under full light (default: half the
    /// catheter's).
    pub mount_level: Option<f64>,
}

impl Default for Appearance {
    fn default() -> Self {
        Appearance {
            seed: 1,
            light_azimuth_deg: 240.0,
            light_elevation_deg: 35.0,
            brightness: 1.0,
            contrast: 1.0,
            noise_sigma: 2.0,
            blur_sigma_px: 0.7,
            background: Background::Cluttered,
            background_level: 70.0,
            catheter_level: 215.0,
            flat_shading: false,
            catheter: true,
            cap_length_mm: 0.0,
            cap_level: None,
            mount_level: None,
        }
    }
}

impl Appearance {
    /// A clean look for geometric tests: flat shading, plain background, no noise.
    pub fn flat() -> Self {
        Appearance {
            noise_sigma: 0.0,
            background: Background::Plain,
            flat_shading: true,
            ..Appearance::default()
        }
    }
}

/// The colours of a colour scene (RGB under full light, 0–255): rendered as one grey
/// scene per channel with these levels, merged. The light, clutter and noise are the
/// same in every channel (clutter is grey; noise is correlated across channels).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ColourScene {
    pub background_rgb: [f64; 3],
    pub catheter_rgb: [f64; 3],
    pub cap_rgb: [f64; 3],
    pub mount_rgb: [f64; 3],
}

impl ColourScene {
    /// A white bending section with a red tip cap leaving a green sheath in front of
    /// green cloth (the other lab's photographs, issue #8).
    pub const GREEN_LAB: ColourScene = ColourScene {
        background_rgb: [50.0, 125.0, 60.0],
        catheter_rgb: [230.0, 230.0, 225.0],
        cap_rgb: [210.0, 40.0, 35.0],
        mount_rgb: [35.0, 100.0, 45.0],
    };

    /// The grey look of channel `k` (0 red, 1 green, 2 blue).
    pub fn channel(&self, look: &Appearance, k: usize) -> Appearance {
        Appearance {
            background_level: self.background_rgb[k],
            catheter_level: self.catheter_rgb[k],
            cap_level: Some(self.cap_rgb[k]),
            mount_level: Some(self.mount_rgb[k]),
            ..look.clone()
        }
    }
}
