//! How a colour image becomes the one grey image the tracer reads: luminance (the
//! default), one channel, or closeness to the catheter's colour — for a catheter that
//! differs from its background in hue more than in brightness.

use opencv::core::{self, Mat};
use opencv::imgproc;
use opencv::prelude::*;

/// The grey image the pipeline sees.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum GreyFrom {
    /// OpenCV's luminance (0.299 R + 0.587 G + 0.114 B).
    #[default]
    Luminance,
    /// One channel of an RGB image.
    Channel(Rgb),
    /// 255 minus the Euclidean RGB distance to this colour (clamped at 0): the
    /// catheter's colour comes out bright whatever its brightness.
    Near([u8; 3]),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rgb {
    Red,
    Green,
    Blue,
}

impl GreyFrom {
    /// Whether the image must be decoded in colour.
    pub fn needs_colour(&self) -> bool {
        *self != GreyFrom::Luminance
    }
}

/// A one-channel 8-bit image from `m` (BGR or already grey, as OpenCV decodes it).
/// A grey input cannot give a channel or a colour distance: that is an error, not a
/// silent luminance.
pub fn to_grey(m: &Mat, how: GreyFrom) -> opencv::Result<Mat> {
    let mut g = Mat::default();
    match (how, m.channels()) {
        (GreyFrom::Luminance, 1) => return Ok(m.clone()),
        (GreyFrom::Luminance, _) => imgproc::cvt_color_def(m, &mut g, imgproc::COLOR_BGR2GRAY)?,
        (_, c) if c < 3 => {
            return Err(opencv::Error::new(
                core::StsBadArg,
                "a colour option needs colour images; these are grey",
            ))
        }
        (GreyFrom::Channel(ch), _) => {
            let k = match ch {
                Rgb::Blue => 0,
                Rgb::Green => 1,
                Rgb::Red => 2,
            };
            core::extract_channel(m, &mut g, k)?;
        }
        (GreyFrom::Near([r, gr, b]), c) => {
            let src = if m.is_continuous() {
                m.clone()
            } else {
                m.try_clone()?
            };
            let bytes = src.data_bytes()?;
            let c = c as usize;
            let target = [b as f64, gr as f64, r as f64];
            let out: Vec<u8> = bytes
                .chunks_exact(c)
                .map(|px| {
                    let d2: f64 = (0..3).map(|k| (px[k] as f64 - target[k]).powi(2)).sum();
                    (255.0 - d2.sqrt()).clamp(0.0, 255.0) as u8
                })
                .collect();
            g = Mat::from_slice(&out)?.reshape(1, m.rows())?.try_clone()?;
        }
    }
    Ok(g)
}
