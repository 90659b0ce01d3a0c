//! Decode plus fit of one 640x480 camera frame to the classifier's 400x400
//! RGB, as the capture thread does it per frame: an MJPEG frame without
//! Huffman tables (as the C920 sends them: tables inserted, zune-jpeg,
//! fast_image_resize bilinear), the same frame with its tables, and a YUYV
//! frame (BT.601 conversion, then the same fit).
//!
//!     cargo bench -p exohal-c920 --bench frame

use criterion::{Criterion, criterion_group, criterion_main};
use exohal_c920::caps::{Choice, FourCc};
use exohal_c920::device::decode_and_fit;
use exohal_frames::mjpeg::strip_huffman_tables;
use exohal_frames::resize::Fitter;
use std::hint::black_box;

/// A 640x480 picture with the texture of a real scene: gradients, edges
/// and noise, so that the entropy coder has work to do.
fn scene() -> Vec<u8> {
    let (w, h) = (640usize, 480usize);
    let mut rgb = Vec::with_capacity(w * h * 3);
    let mut seed = 0x2545_F491_4F6C_DD1Du64;
    for y in 0..h {
        for x in 0..w {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            let noise = (seed % 24) as usize;
            let tread = if (y / 40) % 2 == 0 { 60 } else { 0 };
            rgb.extend_from_slice(&[
                (x * 200 / w + noise) as u8,
                (y * 180 / h + tread + noise) as u8,
                (((x / 16) % 2) * 90 + noise) as u8,
            ]);
        }
    }
    rgb
}

fn bench(c: &mut Criterion) {
    let rgb = scene();
    let mut jpeg = Vec::new();
    jpeg_encoder::Encoder::new(&mut jpeg, 85)
        .encode(&rgb, 640, 480, jpeg_encoder::ColorType::Rgb)
        .unwrap();
    let webcam = strip_huffman_tables(&jpeg).unwrap();
    // YUYV of the same scene (luma only matters for the cost).
    let yuyv: Vec<u8> = rgb
        .chunks_exact(6)
        .flat_map(|p| [p[1], 128, p[4], 128])
        .collect();
    let mjpg = Choice {
        fourcc: FourCc::MJPG,
        width: 640,
        height: 480,
        fps: 30.0,
    };
    let yuyv_choice = Choice {
        fourcc: FourCc::YUYV,
        ..mjpg
    };
    let mut fitter = Fitter::new();
    let (mut scratch, mut out) = (Vec::new(), Vec::new());
    let mut group = c.benchmark_group("640x480 to 400x400 RGB");
    for (name, frame, choice) in [
        ("MJPEG without DHT (as the C920 sends it)", &webcam, &mjpg),
        ("MJPEG with DHT", &jpeg, &mjpg),
        ("YUYV", &yuyv, &yuyv_choice),
    ] {
        group.bench_function(name, |b| {
            b.iter(|| {
                decode_and_fit(
                    black_box(frame),
                    choice,
                    &mut fitter,
                    400,
                    400,
                    &mut scratch,
                    &mut out,
                )
                .unwrap()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
