//! Fitting a frame to the classifier's input: the largest centred crop of
//! the destination's aspect ratio, resized with a bilinear filter
//! (fast_image_resize, SIMD), so that nothing is stretched.
//!
//! The resize is called for RGB8 pixels only (`resize_typed::<U8x3>`):
//! the untyped `Resizer::resize` dispatches on the pixel type at run time,
//! which makes this crate compile the SIMD kernels of all thirteen pixel
//! types (about 3,200 functions, over a minute of every build of it); the
//! pixels it computes are the same.

use crate::mjpeg::FrameError;
use fast_image_resize::images::{TypedImage, TypedImageRef};
use fast_image_resize::pixels::U8x3;
use fast_image_resize::{FilterType, ResizeAlg, ResizeOptions, Resizer};

/// Resizes RGB8 frames, keeping its scratch buffers between calls.
pub struct Fitter {
    resizer: Resizer,
    options: ResizeOptions,
}

impl Default for Fitter {
    fn default() -> Self {
        Self::new()
    }
}

impl Fitter {
    /// A bilinear fitter with centred cropping.
    pub fn new() -> Self {
        Self {
            resizer: Resizer::new(),
            options: ResizeOptions::new()
                .resize_alg(ResizeAlg::Convolution(FilterType::Bilinear))
                .fit_into_destination(Some((0.5, 0.5))),
        }
    }

    /// `rgb` (`width` x `height`) fitted to `out_width` x `out_height`,
    /// into `out`. A frame already of that size is copied.
    pub fn fit(
        &mut self,
        rgb: &[u8],
        width: u32,
        height: u32,
        out_width: u32,
        out_height: u32,
        out: &mut Vec<u8>,
    ) -> Result<(), FrameError> {
        let len = out_width as usize * out_height as usize * 3;
        let expected = width as usize * height as usize * 3;
        if rgb.len() != expected {
            return Err(FrameError::Size {
                format: "RGB8",
                len: rgb.len(),
                expected,
                width,
                height,
            });
        }
        out.clear();
        if (width, height) == (out_width, out_height) {
            out.extend_from_slice(rgb);
            return Ok(());
        }
        out.resize(len, 0);
        let resize = |e: &dyn std::fmt::Display| FrameError::Resize {
            from: (width, height),
            to: (out_width, out_height),
            why: e.to_string(),
        };
        let src = TypedImageRef::<U8x3>::from_buffer(width, height, rgb).map_err(|e| resize(&e))?;
        let mut dst =
            TypedImage::<U8x3>::from_buffer(out_width, out_height, out).map_err(|e| resize(&e))?;
        self.resizer
            .resize_typed(&src, &mut dst, &self.options)
            .map_err(|e| resize(&e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flat_frame_stays_flat_and_the_crop_is_centred() {
        let mut f = Fitter::new();
        let mut out = Vec::new();
        f.fit(&[77; 640 * 480 * 3], 640, 480, 400, 400, &mut out)
            .unwrap();
        assert_eq!(out.len(), 400 * 400 * 3);
        assert!(out.iter().all(|&b| b == 77));
        // A 640x480 frame whose outer 80 columns on each side are black and
        // the middle 480x480 white: the square crop is all white.
        let mut frame = vec![0u8; 640 * 480 * 3];
        for y in 0..480 {
            for x in 80..560 {
                frame[(y * 640 + x) * 3..(y * 640 + x) * 3 + 3].copy_from_slice(&[255; 3]);
            }
        }
        f.fit(&frame, 640, 480, 400, 400, &mut out).unwrap();
        // The filter's support reaches one source pixel past the crop at
        // its edges: the outermost output columns may blend a little.
        for y in 0..400 {
            for x in 1..399 {
                let px = out[(y * 400 + x) * 3];
                assert!(
                    px >= 250,
                    "({x}, {y}) = {px}: the side bands are cropped away"
                );
            }
        }
    }

    #[test]
    fn a_horizontal_ramp_keeps_its_order_and_ends() {
        let (w, h) = (200u32, 100u32);
        let mut frame = Vec::new();
        for _ in 0..h {
            for x in 0..w {
                let v = (x * 255 / (w - 1)) as u8;
                frame.extend_from_slice(&[v, v, v]);
            }
        }
        let mut out = Vec::new();
        Fitter::new().fit(&frame, w, h, 50, 25, &mut out).unwrap();
        let row: Vec<u8> = out[..50 * 3].iter().step_by(3).copied().collect();
        assert!(row.windows(2).all(|p| p[0] <= p[1]), "{row:?}");
        assert!(row[0] < 8 && row[49] > 247, "{row:?}");
        assert!(
            Fitter::new()
                .fit(&frame[1..], w, h, 50, 25, &mut out)
                .is_err()
        );
    }
}
