//! How the images are read, shared by `process` and `serve`: which way the catheter
//! differs from its background, and which grey image to trace.

use tendonscope::pipeline::PipelineOptions;
use tendonscope::vision::centreline::Polarity;
use tendonscope::vision::colour::{GreyFrom, Rgb};

#[derive(clap::ValueEnum, Debug, Clone, Copy)]
pub enum PolarityArg {
    /// Catheter brighter than its background (default).
    Bright,
    Dark,
}

#[derive(clap::ValueEnum, Debug, Clone, Copy)]
pub enum ChannelArg {
    Red,
    Green,
    Blue,
}

/// `R,G,B` (0–255 each) as a colour.
fn parse_rgb(s: &str) -> Result<[u8; 3], String> {
    let v: Vec<&str> = s.split(',').map(str::trim).collect();
    let bad = || format!("--colour wants R,G,B with each 0–255 (e.g. 40,90,200), got {s:?}");
    if v.len() != 3 {
        return Err(bad());
    }
    let mut out = [0u8; 3];
    for (o, x) in out.iter_mut().zip(&v) {
        *o = x.parse().map_err(|_| bad())?;
    }
    Ok(out)
}

#[derive(clap::Args, Debug, Clone)]
pub struct ImageArgs {
    #[arg(long, value_enum, default_value_t = PolarityArg::Bright)]
    polarity: PolarityArg,
    /// Trace one colour channel instead of the luminance (images decoded in colour).
    #[arg(long, value_enum, conflicts_with = "colour")]
    channel: Option<ChannelArg>,
    /// Trace closeness to the catheter's colour `R,G,B` (255 minus the RGB distance):
    /// for a catheter that differs from its background in hue, not brightness.
    #[arg(long, value_parser = parse_rgb)]
    colour: Option<[u8; 3]>,
    /// Refit each frame with each side of the outline shifted by its own common
    /// amount (for a glossy tube lit from behind and aside; see README).
    #[arg(long)]
    side_shifts: bool,
    /// Fit each frame's last shape (and the base registration's last solve) with
    /// the tube's apparent width free, for light that widens or narrows the
    /// outline (see README; off by default).
    #[arg(long)]
    free_width: bool,
}

impl ImageArgs {
    pub fn grey_from(&self) -> GreyFrom {
        match (self.channel, self.colour) {
            (Some(ChannelArg::Red), _) => GreyFrom::Channel(Rgb::Red),
            (Some(ChannelArg::Green), _) => GreyFrom::Channel(Rgb::Green),
            (Some(ChannelArg::Blue), _) => GreyFrom::Channel(Rgb::Blue),
            (None, Some(c)) => GreyFrom::Near(c),
            (None, None) => GreyFrom::Luminance,
        }
    }

    /// The pipeline's options these flags ask for.
    pub fn pipeline_options(&self) -> PipelineOptions {
        PipelineOptions {
            polarity: self.polarity(),
            side_shifts: self.side_shifts,
            free_width: self.free_width,
        }
    }

    pub fn polarity(&self) -> Polarity {
        match self.polarity {
            PolarityArg::Bright => Polarity::Bright,
            PolarityArg::Dark => Polarity::Dark,
        }
    }
}
