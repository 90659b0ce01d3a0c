//! # exohal-frames
//!
//! Frame handling, pure, for whatever makes frames and whatever reads them:
//! [`mjpeg`] (webcam MJPEG, with the JPEG Annex K Huffman tables inserted
//! when a frame has none, decoded to RGB8), [`yuyv`] (YUYV 4:2:2 to RGB8),
//! [`resize`] (the centred crop of the output's aspect, fitted bilinearly)
//! and [`images`] (labelled folders of JPEG and PNG images). The cameras
//! (`exohal-c920`) and the classifier (`exohal-candle`) both use it; it
//! opens no device.

#[cfg(any(test, feature = "fuzzing"))]
pub mod fuzz;
pub mod images;
pub mod mjpeg;
pub mod resize;
pub mod yuyv;
