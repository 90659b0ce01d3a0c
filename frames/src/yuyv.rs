//! YUYV (YUY2, packed 4:2:2) to RGB8, as webcams send it: BT.601 with
//! limited range (Y 16-235, Cb and Cr 16-240), two pixels per four bytes
//! `Y0 Cb Y1 Cr`.

use crate::mjpeg::FrameError;

/// Converts a `width` x `height` YUYV frame to packed RGB8 in `rgb`
/// (resized to fit). `width` must be even.
pub fn to_rgb(yuyv: &[u8], width: u32, height: u32, rgb: &mut Vec<u8>) -> Result<(), FrameError> {
    let expected = width as usize * height as usize * 2;
    if !width.is_multiple_of(2) || yuyv.len() < expected {
        return Err(FrameError::Size {
            format: "YUYV",
            len: yuyv.len(),
            expected,
            width,
            height,
        });
    }
    rgb.clear();
    rgb.reserve(width as usize * height as usize * 3);
    // Fixed point, 8 fractional bits: 1.164 = 298/256, 1.596 = 409/256,
    // 0.391 = 100/256, 0.813 = 208/256, 2.018 = 516/256.
    let clamp = |v: i32| ((v + 128) >> 8).clamp(0, 255) as u8;
    for quad in yuyv[..expected].chunks_exact(4) {
        let (u, v) = (quad[1] as i32 - 128, quad[3] as i32 - 128);
        for y in [quad[0], quad[2]] {
            let c = 298 * (y as i32 - 16);
            rgb.extend_from_slice(&[
                clamp(c + 409 * v),
                clamp(c - 100 * u - 208 * v),
                clamp(c + 516 * u),
            ]);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SMPTE 75 % colour bars in BT.601 8-bit YCbCr (limited range) and the
    /// RGB they stand for.
    const BARS: [([u8; 3], [u8; 3]); 8] = [
        ([180, 128, 128], [191, 191, 191]),
        ([162, 44, 142], [191, 191, 0]),
        ([131, 156, 44], [0, 191, 191]),
        ([112, 72, 58], [0, 191, 0]),
        ([84, 184, 198], [191, 0, 191]),
        ([65, 100, 212], [191, 0, 0]),
        ([35, 212, 114], [0, 0, 191]),
        ([16, 128, 128], [0, 0, 0]),
    ];

    #[test]
    fn colour_bars_convert_to_their_rgb() {
        let mut yuyv = Vec::new();
        for ([y, cb, cr], _) in BARS {
            yuyv.extend_from_slice(&[y, cb, y, cr]);
        }
        let mut rgb = Vec::new();
        to_rgb(&yuyv, 16, 1, &mut rgb).unwrap();
        for (i, (_, expected)) in BARS.iter().enumerate() {
            for px in [2 * i, 2 * i + 1] {
                let got = &rgb[px * 3..px * 3 + 3];
                for c in 0..3 {
                    assert!(
                        (got[c] as i32 - expected[c] as i32).abs() <= 2,
                        "bar {i}: {got:?} vs {expected:?}"
                    );
                }
            }
        }
        // 100 % white and super-white clamp at 255.
        to_rgb(&[235, 128, 255, 128], 2, 1, &mut rgb).unwrap();
        assert_eq!(rgb, [255; 6]);
    }

    #[test]
    fn short_or_odd_frames_are_errors_naming_the_size() {
        let mut rgb = Vec::new();
        let e = to_rgb(&[0; 10], 4, 2, &mut rgb).unwrap_err();
        assert!(
            e.to_string().contains("10 bytes, expected 16 for 4x2"),
            "{e}"
        );
        assert!(to_rgb(&[0; 12], 3, 2, &mut rgb).is_err());
    }
}
