//! MJPEG frames: webcams, the C920 among them, leave the Huffman tables out
//! of each frame (no DHT segment) and expect the decoder to use the
//! standard ones of JPEG Annex K.3. The pure-Rust decoders add them only
//! when an `AVI1` APP0 marker is present, so [`with_huffman_tables`]
//! inserts them before the first SOS when a frame has no DHT; then
//! [`decode_rgb`] decodes with zune-jpeg.

use std::borrow::Cow;
use zune_core::bytestream::ZCursor;
use zune_core::colorspace::ColorSpace;
use zune_core::options::DecoderOptions;
use zune_jpeg::JpegDecoder;

/// Why a frame did not decode.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Not a JPEG, or its markers do not hold together.
    #[error("not a JPEG frame: {0}")]
    Structure(String),
    /// The decoder refused it (truncated or corrupt entropy data).
    #[error("JPEG frame of {len} bytes does not decode: {why}")]
    Decode {
        /// The frame's length.
        len: usize,
        /// The decoder's reason.
        why: String,
    },
    /// A pixel format no decoder here reads (its four-character code).
    #[error("no decoder for {0}")]
    NoDecoder(String),
    /// Not a PNG, or a PNG that does not decode.
    #[error("{0}")]
    Png(String),
    /// The resizer refused the sizes (a side of zero).
    #[error("resizing {}x{} to {}x{}: {why}", from.0, from.1, to.0, to.1)]
    Resize {
        /// The frame's width and height.
        from: (u32, u32),
        /// The size asked for.
        to: (u32, u32),
        /// The resizer's reason.
        why: String,
    },
    /// An image whose header claims more pixels than any decoder here
    /// accepts ([`MAX_IMAGE_PIXELS`], [`MAX_IMAGE_SIDE`]): refused before
    /// anything of its size is allocated.
    #[error(
        "{width}x{height} image: larger than {max_side} pixels a side or {max_pixels} pixels in all"
    )]
    TooLarge {
        /// The width its header claims.
        width: u64,
        /// The height its header claims.
        height: u64,
        /// [`MAX_IMAGE_SIDE`].
        max_side: u32,
        /// [`MAX_IMAGE_PIXELS`].
        max_pixels: u64,
    },
    /// A raw frame of the wrong size for its format.
    #[error("{format} frame of {len} bytes, expected {expected} for {width}x{height}")]
    Size {
        /// The pixel format.
        format: &'static str,
        /// Bytes received.
        len: usize,
        /// Bytes expected.
        expected: usize,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
}

/// Number of codes of each length 1-16, then the values: JPEG Annex K.3,
/// tables K.3 (DC luminance), K.4 (DC chrominance), K.5 (AC luminance)
/// and K.6 (AC chrominance).
const DC_LUMA_BITS: [u8; 16] = [0, 1, 5, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0];
const DC_CHROMA_BITS: [u8; 16] = [0, 3, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0];
const DC_VALUES: [u8; 12] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11];
const AC_LUMA_BITS: [u8; 16] = [0, 2, 1, 3, 3, 2, 4, 3, 5, 5, 4, 4, 0, 0, 1, 0x7D];
const AC_LUMA_VALUES: [u8; 162] = [
    0x01, 0x02, 0x03, 0x00, 0x04, 0x11, 0x05, 0x12, 0x21, 0x31, 0x41, 0x06, 0x13, 0x51, 0x61, 0x07,
    0x22, 0x71, 0x14, 0x32, 0x81, 0x91, 0xA1, 0x08, 0x23, 0x42, 0xB1, 0xC1, 0x15, 0x52, 0xD1, 0xF0,
    0x24, 0x33, 0x62, 0x72, 0x82, 0x09, 0x0A, 0x16, 0x17, 0x18, 0x19, 0x1A, 0x25, 0x26, 0x27, 0x28,
    0x29, 0x2A, 0x34, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3A, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48, 0x49,
    0x4A, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5A, 0x63, 0x64, 0x65, 0x66, 0x67, 0x68, 0x69,
    0x6A, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7A, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88, 0x89,
    0x8A, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99, 0x9A, 0xA2, 0xA3, 0xA4, 0xA5, 0xA6, 0xA7,
    0xA8, 0xA9, 0xAA, 0xB2, 0xB3, 0xB4, 0xB5, 0xB6, 0xB7, 0xB8, 0xB9, 0xBA, 0xC2, 0xC3, 0xC4, 0xC5,
    0xC6, 0xC7, 0xC8, 0xC9, 0xCA, 0xD2, 0xD3, 0xD4, 0xD5, 0xD6, 0xD7, 0xD8, 0xD9, 0xDA, 0xE1, 0xE2,
    0xE3, 0xE4, 0xE5, 0xE6, 0xE7, 0xE8, 0xE9, 0xEA, 0xF1, 0xF2, 0xF3, 0xF4, 0xF5, 0xF6, 0xF7, 0xF8,
    0xF9, 0xFA,
];
const AC_CHROMA_BITS: [u8; 16] = [0, 2, 1, 2, 4, 4, 3, 4, 7, 5, 4, 4, 0, 1, 2, 0x77];
const AC_CHROMA_VALUES: [u8; 162] = [
    0x00, 0x01, 0x02, 0x03, 0x11, 0x04, 0x05, 0x21, 0x31, 0x06, 0x12, 0x41, 0x51, 0x07, 0x61, 0x71,
    0x13, 0x22, 0x32, 0x81, 0x08, 0x14, 0x42, 0x91, 0xA1, 0xB1, 0xC1, 0x09, 0x23, 0x33, 0x52, 0xF0,
    0x15, 0x62, 0x72, 0xD1, 0x0A, 0x16, 0x24, 0x34, 0xE1, 0x25, 0xF1, 0x17, 0x18, 0x19, 0x1A, 0x26,
    0x27, 0x28, 0x29, 0x2A, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3A, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48,
    0x49, 0x4A, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5A, 0x63, 0x64, 0x65, 0x66, 0x67, 0x68,
    0x69, 0x6A, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7A, 0x82, 0x83, 0x84, 0x85, 0x86, 0x87,
    0x88, 0x89, 0x8A, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99, 0x9A, 0xA2, 0xA3, 0xA4, 0xA5,
    0xA6, 0xA7, 0xA8, 0xA9, 0xAA, 0xB2, 0xB3, 0xB4, 0xB5, 0xB6, 0xB7, 0xB8, 0xB9, 0xBA, 0xC2, 0xC3,
    0xC4, 0xC5, 0xC6, 0xC7, 0xC8, 0xC9, 0xCA, 0xD2, 0xD3, 0xD4, 0xD5, 0xD6, 0xD7, 0xD8, 0xD9, 0xDA,
    0xE2, 0xE3, 0xE4, 0xE5, 0xE6, 0xE7, 0xE8, 0xE9, 0xEA, 0xF2, 0xF3, 0xF4, 0xF5, 0xF6, 0xF7, 0xF8,
    0xF9, 0xFA,
];

/// The DHT segment (marker included) holding the four standard tables.
pub fn standard_dht_segment() -> Vec<u8> {
    let tables: [(u8, &[u8; 16], &[u8]); 4] = [
        (0x00, &DC_LUMA_BITS, &DC_VALUES),
        (0x10, &AC_LUMA_BITS, &AC_LUMA_VALUES),
        (0x01, &DC_CHROMA_BITS, &DC_VALUES),
        (0x11, &AC_CHROMA_BITS, &AC_CHROMA_VALUES),
    ];
    let body: usize = tables.iter().map(|(_, _, v)| 1 + 16 + v.len()).sum();
    let length = (body + 2) as u16;
    let mut out = Vec::with_capacity(2 + length as usize);
    out.extend_from_slice(&[0xFF, 0xC4]);
    out.extend_from_slice(&length.to_be_bytes());
    for (class_and_id, bits, values) in tables {
        out.push(class_and_id);
        out.extend_from_slice(bits);
        out.extend_from_slice(values);
    }
    out
}

/// Where the markers of a JPEG are: whether it has a DHT, and the offset of
/// its first SOS.
fn scan_markers(jpeg: &[u8]) -> Result<(bool, usize), FrameError> {
    if jpeg.len() < 4 || jpeg[0] != 0xFF || jpeg[1] != 0xD8 {
        return Err(FrameError::Structure(format!(
            "{} bytes starting {:02X?}, not the SOI marker FF D8",
            jpeg.len(),
            &jpeg[..jpeg.len().min(4)]
        )));
    }
    let mut at = 2;
    let mut has_dht = false;
    loop {
        // Fill bytes (FF FF ...) may precede a marker.
        while at < jpeg.len() && jpeg[at] == 0xFF && jpeg.get(at + 1) == Some(&0xFF) {
            at += 1;
        }
        if at + 4 > jpeg.len() {
            return Err(FrameError::Structure(format!(
                "no start of scan (SOS) in {} bytes",
                jpeg.len()
            )));
        }
        if jpeg[at] != 0xFF {
            return Err(FrameError::Structure(format!(
                "byte {at} is {:02X}, expected a marker",
                jpeg[at]
            )));
        }
        let marker = jpeg[at + 1];
        match marker {
            0xDA => return Ok((has_dht, at)),
            0xC4 => has_dht = true,
            0xD9 => {
                return Err(FrameError::Structure(format!(
                    "end of image at byte {at} before any scan"
                )));
            }
            _ => {}
        }
        let length = u16::from_be_bytes([jpeg[at + 2], jpeg[at + 3]]) as usize;
        if length < 2 {
            return Err(FrameError::Structure(format!(
                "marker FF {marker:02X} at byte {at} has length {length}"
            )));
        }
        at += 2 + length;
    }
}

/// `jpeg` with the standard Huffman tables inserted before its first SOS
/// if it has no DHT segment of its own (borrowed as it is otherwise).
pub fn with_huffman_tables(jpeg: &[u8]) -> Result<Cow<'_, [u8]>, FrameError> {
    let (has_dht, sos) = scan_markers(jpeg)?;
    if has_dht {
        return Ok(Cow::Borrowed(jpeg));
    }
    let dht = standard_dht_segment();
    let mut out = Vec::with_capacity(jpeg.len() + dht.len());
    out.extend_from_slice(&jpeg[..sos]);
    out.extend_from_slice(&dht);
    out.extend_from_slice(&jpeg[sos..]);
    Ok(Cow::Owned(out))
}

/// The longest side of an image that decodes, pixels: a C920 frame is at
/// most 1920, a phone photo about 4000-6000.
pub const MAX_IMAGE_SIDE: u32 = 8192;

/// The most pixels an image may have: 24 MP (a 6000 x 4000 photo), 72 MB
/// as RGB8. A header claiming more (a decompression bomb: 69 bytes of PNG
/// can claim 10^10) is refused before its pixels are allocated.
pub const MAX_IMAGE_PIXELS: u64 = 24_000_000;

/// Refuses `width` x `height` beyond [`MAX_IMAGE_SIDE`] or
/// [`MAX_IMAGE_PIXELS`].
pub fn check_image_size(width: u64, height: u64) -> Result<(), FrameError> {
    if width > u64::from(MAX_IMAGE_SIDE)
        || height > u64::from(MAX_IMAGE_SIDE)
        || width * height > MAX_IMAGE_PIXELS
    {
        return Err(FrameError::TooLarge {
            width,
            height,
            max_side: MAX_IMAGE_SIDE,
            max_pixels: MAX_IMAGE_PIXELS,
        });
    }
    Ok(())
}

/// A decoded frame: width, height and packed RGB8.
pub type Rgb = (u32, u32, Vec<u8>);

/// Decodes a JPEG or MJPEG frame (tables inserted when missing) to packed
/// RGB8. Truncated or corrupt frames are errors, never panics.
pub fn decode_rgb(jpeg: &[u8]) -> Result<Rgb, FrameError> {
    let data = with_huffman_tables(jpeg)?;
    // A frame cut short on the USB link decodes, to grey, as far as it
    // went: a whole frame ends with EOI (some drivers pad it with zeros).
    let end = jpeg.iter().rposition(|&b| b != 0).unwrap_or(0);
    if end < 1 || jpeg[end - 1..=end] != [0xFF, 0xD9] {
        return Err(FrameError::Structure(format!(
            "{} bytes without the end-of-image marker FF D9: a truncated frame",
            jpeg.len()
        )));
    }
    let options = DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::RGB)
        .set_strict_mode(true)
        // JPEG's own limit: the size check below is the one that refuses,
        // with its message.
        .set_max_width(usize::from(u16::MAX))
        .set_max_height(usize::from(u16::MAX));
    let mut decoder = JpegDecoder::new_with_options(ZCursor::new(&data[..]), options);
    // The size from the header first: a bomb is refused before its pixels
    // are allocated.
    decoder.decode_headers().map_err(|e| FrameError::Decode {
        len: jpeg.len(),
        why: format!("{e:?}"),
    })?;
    if let Some(info) = decoder.info() {
        check_image_size(u64::from(info.width), u64::from(info.height))?;
    }
    let pixels = decoder.decode().map_err(|e| FrameError::Decode {
        len: jpeg.len(),
        why: format!("{e:?}"),
    })?;
    let info = decoder.info().ok_or_else(|| FrameError::Decode {
        len: jpeg.len(),
        why: "no image information after decoding".into(),
    })?;
    let (w, h) = (info.width as u32, info.height as u32);
    if pixels.len() != w as usize * h as usize * 3 {
        return Err(FrameError::Decode {
            len: jpeg.len(),
            why: format!("{} bytes of pixels for {w}x{h} RGB", pixels.len()),
        });
    }
    Ok((w, h, pixels))
}

/// Removes every DHT segment of `jpeg` (what a webcam sends), for tests and
/// fixtures.
pub fn strip_huffman_tables(jpeg: &[u8]) -> Result<Vec<u8>, FrameError> {
    let (_, sos) = scan_markers(jpeg)?;
    let mut out = jpeg[..2].to_vec();
    let mut at = 2;
    while at < sos {
        let length = u16::from_be_bytes([jpeg[at + 2], jpeg[at + 3]]) as usize;
        if jpeg[at + 1] != 0xC4 {
            out.extend_from_slice(&jpeg[at..at + 2 + length]);
        }
        at += 2 + length;
    }
    out.extend_from_slice(&jpeg[sos..]);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 64x48 test picture: gradients and edges, so that every table is
    /// used.
    fn picture(w: u16, h: u16) -> Vec<u8> {
        let mut rgb = Vec::with_capacity(w as usize * h as usize * 3);
        for y in 0..h {
            for x in 0..w {
                let edge = if (x / 8 + y / 8) % 2 == 0 { 200 } else { 30 };
                rgb.extend_from_slice(&[(x * 255 / w) as u8, (y * 255 / h) as u8, edge]);
            }
        }
        rgb
    }

    fn encode(w: u16, h: u16) -> Vec<u8> {
        let mut jpeg = Vec::new();
        let encoder = jpeg_encoder::Encoder::new(&mut jpeg, 90);
        encoder
            .encode(&picture(w, h), w, h, jpeg_encoder::ColorType::Rgb)
            .unwrap();
        jpeg
    }

    #[test]
    fn the_tables_hold_as_many_values_as_their_counts_say() {
        let sum = |b: &[u8; 16]| b.iter().map(|&n| n as usize).sum::<usize>();
        assert_eq!(sum(&DC_LUMA_BITS), DC_VALUES.len());
        assert_eq!(sum(&DC_CHROMA_BITS), DC_VALUES.len());
        assert_eq!(sum(&AC_LUMA_BITS), AC_LUMA_VALUES.len());
        assert_eq!(sum(&AC_CHROMA_BITS), AC_CHROMA_VALUES.len());
        // The segment every MJPEG-to-JPEG converter inserts: 0x01A2 long.
        let dht = standard_dht_segment();
        assert_eq!(&dht[..4], &[0xFF, 0xC4, 0x01, 0xA2]);
        assert_eq!(dht.len(), 2 + 0x01A2);
    }

    #[test]
    fn a_frame_without_tables_decodes_as_the_same_frame_with_them() {
        // jpeg-encoder writes the Annex K tables; a webcam would leave them
        // out. Both must decode to the same pixels: a wrong table value
        // here would garble the image or fail it.
        let full = encode(64, 48);
        let stripped = strip_huffman_tables(&full).unwrap();
        assert!(stripped.len() < full.len());
        assert!(!scan_markers(&stripped).unwrap().0, "no DHT left");
        let a = decode_rgb(&full).unwrap();
        let b = decode_rgb(&stripped).unwrap();
        assert_eq!((a.0, a.1), (64, 48));
        assert_eq!(a, b);
        // And close to what was encoded.
        let original = picture(64, 48);
        let err =
            a.2.iter()
                .zip(&original)
                .map(|(&x, &y)| (x as i32 - y as i32).abs())
                .max()
                .unwrap();
        assert!(err < 60, "max channel error {err}");
    }

    #[test]
    fn truncated_and_corrupt_frames_are_errors() {
        let full = encode(64, 48);
        for cut in [0, 1, 3, 20, full.len() / 3, full.len() / 2, full.len() - 3] {
            assert!(decode_rgb(&full[..cut]).is_err(), "cut at {cut}");
        }
        let e = decode_rgb(b"\x89PNG\r\n\x1a\n....").unwrap_err();
        assert!(e.to_string().contains("SOI"), "{e}");
        let mut flipped = full.clone();
        let (_, sos) = scan_markers(&full).unwrap();
        for b in flipped[sos + 20..full.len() - 2].iter_mut().step_by(7) {
            *b = 0xFF;
        }
        // Corrupt entropy data: an error, or (strict decoders aside) a
        // picture; never a panic.
        let _ = decode_rgb(&flipped);
    }
}
