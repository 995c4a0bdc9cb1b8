//! Image files and buffers decoded to grey (by luminance or by colour) — grey PNGs by
//! the `png` crate, everything else by OpenCV — and the annotated overlay the service
//! serves as JPEG.

use super::colour::{to_grey, GreyFrom};
use super::image::GreyFrame;
use nalgebra::Vector2;
use opencv::core::{Mat, Point, Scalar, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use std::path::Path;

/// Why an image cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ImageError {
    #[error("the image file is missing")]
    Missing,
    #[error("the image cannot be decoded")]
    Unreadable,
    #[error("not a PNG or JPEG image (the only formats whose size is checked before decoding)")]
    Unsupported,
    #[error("the image is {width}x{height}, larger than the rig's {max_width}x{max_height}")]
    TooLarge {
        width: u32,
        height: u32,
        max_width: u32,
        max_height: u32,
    },
}

/// Width and height from an encoded PNG or JPEG's header, without decoding it.
pub fn header_dimensions(bytes: &[u8]) -> Option<(u32, u32)> {
    image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .ok()?
        .into_dimensions()
        .ok()
}

/// [`decode_grey`] for untrusted bytes: the size is read from the header first and
/// anything larger than `max_width × max_height` is refused before a pixel is
/// decoded (a 1 MB PNG can decode to gigabytes).
pub fn decode_grey_bounded(
    bytes: &[u8],
    max_width: u32,
    max_height: u32,
) -> Result<GreyFrame, ImageError> {
    check_size(bytes, max_width, max_height)?;
    decode_grey(bytes)
}

/// Refuses, from its header alone, an encoded image larger than the bound.
fn check_size(bytes: &[u8], max_width: u32, max_height: u32) -> Result<(), ImageError> {
    let (width, height) = header_dimensions(bytes).ok_or(ImageError::Unsupported)?;
    within(width, height, max_width, max_height)
}

/// `TooLarge` when `width × height` exceeds the bound.
fn within(width: u32, height: u32, max_width: u32, max_height: u32) -> Result<(), ImageError> {
    if width > max_width || height > max_height {
        return Err(ImageError::TooLarge {
            width,
            height,
            max_width,
            max_height,
        });
    }
    Ok(())
}

/// [`decode_grey_bounded`] with the grey made from a colour image as `how` says.
pub fn decode_as(
    bytes: &[u8],
    how: GreyFrom,
    max_width: u32,
    max_height: u32,
) -> Result<GreyFrame, ImageError> {
    if how == GreyFrom::Luminance {
        return decode_grey_bounded(bytes, max_width, max_height);
    }
    check_size(bytes, max_width, max_height)?;
    let m = imgcodecs::imdecode(&Vector::<u8>::from_slice(bytes), imgcodecs::IMREAD_COLOR)
        .map_err(|_| ImageError::Unreadable)?;
    grey_from_mat(&m, how).ok_or(ImageError::Unreadable)
}

/// Reads an image file as grey, made from a colour one as `how` says.
pub fn read_grey(path: &Path, how: GreyFrom) -> Result<GreyFrame, ImageError> {
    if !path.exists() {
        return Err(ImageError::Missing);
    }
    if how == GreyFrom::Luminance {
        if let Some(grey) = read_grey_png(path)? {
            return Ok(grey);
        }
    }
    let flags = if how.needs_colour() {
        imgcodecs::IMREAD_COLOR
    } else {
        imgcodecs::IMREAD_GRAYSCALE
    };
    let m = imgcodecs::imread(&path.display().to_string(), flags)
        .map_err(|_| ImageError::Unreadable)?;
    grey_from_mat(&m, how).ok_or(ImageError::Unreadable)
}

/// [`read_grey`] that refuses, before decoding, a PNG or JPEG file larger than
/// `max_width × max_height` (other formats are decoded under OpenCV's own limit).
pub fn read_grey_within(
    path: &Path,
    how: GreyFrom,
    max_width: u32,
    max_height: u32,
) -> Result<GreyFrame, ImageError> {
    let dims = image::ImageReader::open(path)
        .ok()
        .and_then(|r| r.with_guessed_format().ok())
        .and_then(|r| r.into_dimensions().ok());
    if let Some((width, height)) = dims {
        within(width, height, max_width, max_height)?;
    }
    read_grey(path, how)
}

/// An 8-bit grey PNG decoded by the `png` crate (through `image`), which inflates
/// about twice as fast as OpenCV's libpng (1.35 against 3.0 ms for a 640×480 twin
/// frame); `None` for any other file, which OpenCV then reads. Lossless, so the
/// pixels are OpenCV's to the byte.
fn read_grey_png(path: &Path) -> Result<Option<GreyFrame>, ImageError> {
    let is_png = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !is_png {
        return Ok(None);
    }
    let bytes = std::fs::read(path).map_err(|_| ImageError::Unreadable)?;
    decode_grey_png(&bytes)
}

/// [`read_grey_png`] on bytes in memory.
fn decode_grey_png(bytes: &[u8]) -> Result<Option<GreyFrame>, ImageError> {
    use image::ImageDecoder;
    let Ok(decoder) = image::codecs::png::PngDecoder::new(std::io::Cursor::new(bytes)) else {
        return Ok(None);
    };
    if decoder.color_type() != image::ColorType::L8 {
        return Ok(None);
    }
    let (width, height) = decoder.dimensions();
    let mut data = vec![0u8; decoder.total_bytes() as usize];
    decoder
        .read_image(&mut data)
        .map_err(|_| ImageError::Unreadable)?;
    Ok(Some(GreyFrame {
        data,
        width: width as usize,
        height: height as usize,
    }))
}

/// Decodes an encoded image (PNG, JPEG, …) held in memory as grey.
pub fn decode_grey(bytes: &[u8]) -> Result<GreyFrame, ImageError> {
    if let Some(grey) = decode_grey_png(bytes)? {
        return Ok(grey);
    }
    let buf = Vector::<u8>::from_slice(bytes);
    let m = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_GRAYSCALE)
        .map_err(|_| ImageError::Unreadable)?;
    mat_to_grey(&m).ok_or(ImageError::Unreadable)
}

/// The grey image of a decoded frame (grey or BGR) made as `how` says; a grey frame
/// read by luminance is taken as it is (no conversion, one copy).
pub fn grey_from_mat(m: &Mat, how: GreyFrom) -> Option<GreyFrame> {
    if how == GreyFrom::Luminance && m.channels() == 1 {
        return mat_to_grey(m);
    }
    mat_to_grey(&to_grey(m, how).ok()?)
}

/// Bytes of a grey `Mat` (copied when not continuous).
pub fn mat_to_grey(m: &Mat) -> Option<GreyFrame> {
    if m.empty() || m.channels() != 1 {
        return None;
    }
    let m = if m.is_continuous() {
        m.clone()
    } else {
        m.try_clone().ok()?
    };
    Some(GreyFrame {
        data: m.data_bytes().ok()?.to_vec(),
        width: m.cols() as usize,
        height: m.rows() as usize,
    })
}

/// A polyline to draw on an overlay, in BGR.
pub struct OverlayLine<'a> {
    pub points_px: &'a [Vector2<f64>],
    pub bgr: [f64; 3],
}

/// The grey image in colour with the given polylines drawn on it, as JPEG.
pub fn overlay_jpeg(grey: &GreyFrame, lines: &[OverlayLine]) -> opencv::Result<Vec<u8>> {
    let m = Mat::new_rows_cols_with_data(grey.height as i32, grey.width as i32, &grey.data)?
        .try_clone()?;
    let mut img = Mat::default();
    imgproc::cvt_color_def(&m, &mut img, imgproc::COLOR_GRAY2BGR)?;
    for l in lines.iter().filter(|l| l.points_px.len() >= 2) {
        let v: Vector<Point> = l
            .points_px
            .iter()
            .map(|p| Point::new(p.x.round() as i32, p.y.round() as i32))
            .collect();
        let all: Vector<Vector<Point>> = Vector::from_iter([v]);
        let c = Scalar::new(l.bgr[0], l.bgr[1], l.bgr[2], 0.0);
        imgproc::polylines(&mut img, &all, false, c, 1, imgproc::LINE_AA, 0)?;
    }
    let mut out = Vector::<u8>::new();
    imgcodecs::imencode(
        ".jpg",
        &img,
        &mut out,
        &Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 85]),
    )?;
    Ok(out.to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_png_round_trips_and_garbage_is_unreadable() {
        let frame = GreyFrame {
            data: (0..64 * 48).map(|i| (i % 251) as u8).collect(),
            width: 64,
            height: 48,
        };
        let m = Mat::new_rows_cols_with_data(48, 64, &frame.data)
            .unwrap()
            .try_clone()
            .unwrap();
        let mut png = Vector::<u8>::new();
        imgcodecs::imencode_def(".png", &m, &mut png).unwrap();
        assert_eq!(decode_grey(png.as_slice()).unwrap(), frame);
        assert_eq!(decode_grey(b"not an image"), Err(ImageError::Unreadable));
        assert_eq!(
            read_grey(Path::new("/nonexistent/x.png"), GreyFrom::Luminance),
            Err(ImageError::Missing)
        );
    }

    #[test]
    fn grey_pngs_decode_to_opencvs_pixels_and_others_fall_back() {
        let data: Vec<u8> = (0..97 * 31).map(|i| ((i * 7919) % 256) as u8).collect();
        let m = Mat::new_rows_cols_with_data(31, 97, &data)
            .unwrap()
            .try_clone()
            .unwrap();
        let mut png = Vector::<u8>::new();
        imgcodecs::imencode_def(".png", &m, &mut png).unwrap();
        let fast = decode_grey_png(png.as_slice()).unwrap().unwrap();
        let cv = imgcodecs::imdecode(&png, imgcodecs::IMREAD_GRAYSCALE).unwrap();
        assert_eq!(fast, mat_to_grey(&cv).unwrap());
        // A colour PNG is OpenCV's to convert (its luminance weights, not `image`'s).
        let mut bgr = Mat::default();
        imgproc::cvt_color_def(&m, &mut bgr, imgproc::COLOR_GRAY2BGR).unwrap();
        let mut colour = Vector::<u8>::new();
        imgcodecs::imencode_def(".png", &bgr, &mut colour).unwrap();
        assert_eq!(decode_grey_png(colour.as_slice()), Ok(None));
        assert_eq!(decode_grey(colour.as_slice()).unwrap(), fast);
        // Cut short: unreadable, not a panic and not a partial image.
        let cut = &png.as_slice()[..png.len() / 2];
        assert_eq!(decode_grey(cut), Err(ImageError::Unreadable));
    }

    #[test]
    fn oversized_and_unknown_images_are_refused_before_decoding() {
        let m = Mat::new_rows_cols_with_default(40, 60, opencv::core::CV_8U, 7.into()).unwrap();
        let mut png = Vector::<u8>::new();
        imgcodecs::imencode_def(".png", &m, &mut png).unwrap();
        assert_eq!(header_dimensions(png.as_slice()), Some((60, 40)));
        assert!(decode_grey_bounded(png.as_slice(), 60, 40).is_ok());
        assert_eq!(
            decode_grey_bounded(png.as_slice(), 59, 40),
            Err(ImageError::TooLarge {
                width: 60,
                height: 40,
                max_width: 59,
                max_height: 40
            })
        );
        assert_eq!(
            decode_grey_bounded(b"BM....", 640, 480),
            Err(ImageError::Unsupported)
        );
    }

    #[test]
    fn the_overlay_is_a_jpeg_of_the_frames_size() {
        let frame = GreyFrame {
            data: vec![90; 80 * 60],
            width: 80,
            height: 60,
        };
        let pts = [Vector2::new(10.0, 10.0), Vector2::new(70.0, 50.0)];
        let jpg = overlay_jpeg(
            &frame,
            &[OverlayLine {
                points_px: &pts,
                bgr: [0.0, 220.0, 0.0],
            }],
        )
        .unwrap();
        assert_eq!(&jpg[..2], &[0xFF, 0xD8]);
        let back = imgcodecs::imdecode(&Vector::from_slice(&jpg), imgcodecs::IMREAD_COLOR).unwrap();
        assert_eq!((back.cols(), back.rows()), (80, 60));
        // The green line passes through the middle: green well above red there.
        let px = back.at_2d::<opencv::core::Vec3b>(30, 40).unwrap();
        assert!(px[1] as i32 > px[2] as i32 + 60, "{px:?}");
    }
}
