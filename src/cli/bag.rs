//! The bag flags `process` and `serve` share.

use anyhow::Result;

/// A bag source's topics and pairing, shared by `process` and `serve`.
#[derive(clap::Args, Debug, Clone)]
pub struct BagArgs {
    /// The bag's left image topic (default: of its two image topics, the one named
    /// `left`).
    #[arg(long)]
    pub left_topic: Option<String>,
    #[arg(long)]
    pub right_topic: Option<String>,
    /// Pair the bag's images to the nearest stamp within this (0: exact stamps).
    #[arg(long, default_value_t = 0.0)]
    pub pair_tolerance_ms: f64,
}

impl BagArgs {
    pub fn open(&self, path: &std::path::Path) -> Result<tendonscope::source::bag::Bag> {
        if !(self.pair_tolerance_ms.is_finite() && self.pair_tolerance_ms >= 0.0) {
            anyhow::bail!(
                "--pair-tolerance-ms must be ≥ 0, got {}",
                self.pair_tolerance_ms
            );
        }
        Ok(tendonscope::source::bag::open(
            path,
            self.left_topic.as_deref(),
            self.right_topic.as_deref(),
            self.pair_tolerance_ms,
        )?)
    }
}
