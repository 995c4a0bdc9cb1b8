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
