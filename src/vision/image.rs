//! Grey images as the pipeline reads them: row-major bytes with their size.

/// A grey image borrowed (row-major, `width × height` bytes).
#[derive(Debug, Clone, Copy)]
pub struct GreyImage<'a> {
    pub data: &'a [u8],
    pub width: usize,
    pub height: usize,
}

/// A grey image owned.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GreyFrame {
    pub data: Vec<u8>,
    pub width: usize,
    pub height: usize,
}

impl GreyFrame {
    pub fn view(&self) -> GreyImage<'_> {
        GreyImage {
            data: &self.data,
            width: self.width,
            height: self.height,
        }
    }
}

/// The two images of one stereo frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StereoFrame {
    pub left: GreyFrame,
    pub right: GreyFrame,
}
