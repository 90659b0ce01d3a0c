//! Hostile image files: decompression bombs, files too big to be images,
//! folder links that loop. Each is refused (or walked once) with the file
//! named, never an abort for an allocation or a walk that never ends.

use exohal_frames::images::{self, ImageError, ImageSet};
use exohal_frames::mjpeg::{self, FrameError};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

fn fresh(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("exohal-hostile-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    let mut out = (data.len() as u32).to_be_bytes().to_vec();
    out.extend_from_slice(kind);
    out.extend_from_slice(data);
    let mut crc = crc32fast::Hasher::new();
    crc.update(kind);
    crc.update(data);
    out.extend_from_slice(&crc.finalize().to_be_bytes());
    out
}

/// A valid PNG signature and IHDR claiming `width` x `height` RGB8, an
/// empty IDAT and IEND: 65 bytes.
fn png_claiming(width: u32, height: u32) -> Vec<u8> {
    let mut ihdr = width.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    out.extend(chunk(b"IHDR", &ihdr));
    // zlib of nothing.
    out.extend(chunk(
        b"IDAT",
        &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
    ));
    out.extend(chunk(b"IEND", &[]));
    out
}

/// A real 16x16 grey JPEG whose SOF0 claims `width` x `height`.
fn jpeg_claiming(width: u16, height: u16) -> Vec<u8> {
    let mut jpeg = Vec::new();
    jpeg_encoder::Encoder::new(&mut jpeg, 90)
        .encode(&[128u8; 256], 16, 16, jpeg_encoder::ColorType::Luma)
        .unwrap();
    let sof = jpeg
        .windows(2)
        .position(|w| w == [0xFF, 0xC0])
        .expect("a baseline SOF0");
    // FF C0, length (2), precision (1), height (2), width (2).
    jpeg[sof + 5..sof + 7].copy_from_slice(&height.to_be_bytes());
    jpeg[sof + 7..sof + 9].copy_from_slice(&width.to_be_bytes());
    jpeg
}

/// Runs `f` on a thread of its own, failing if it does not return in 60 s.
fn returns<T: Send + 'static>(what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(Duration::from_secs(60))
        .unwrap_or_else(|_| panic!("{what} never returned"))
}

#[test]
fn a_png_bomb_is_refused_before_its_pixels_are_allocated() {
    let bomb = png_claiming(100_000, 100_000);
    assert!(bomb.len() < 100, "{} bytes", bomb.len());
    let e = images::decode_png(&bomb).unwrap_err();
    assert!(
        matches!(
            e,
            FrameError::TooLarge {
                width: 100_000,
                height: 100_000,
                ..
            }
        ),
        "{e}"
    );
    // Through a file, the error names it.
    let dir = fresh("png");
    let path = dir.join("bomb.png");
    std::fs::write(&path, &bomb).unwrap();
    let e = images::load(&path).unwrap_err();
    let message = e.to_string();
    assert!(
        message.contains("bomb.png") && message.contains("100000x100000"),
        "{message}"
    );
    // A PNG within the caps still decodes as far as its data goes (here:
    // none, so an error of its own, not the size's).
    let small = images::decode_png(&png_claiming(4, 4)).unwrap_err();
    assert!(!matches!(small, FrameError::TooLarge { .. }), "{small}");
}

#[test]
fn a_jpeg_bomb_is_refused_and_a_real_jpeg_still_decodes() {
    let (w, h, rgb) = mjpeg::decode_rgb(&jpeg_claiming(16, 16)).unwrap();
    assert_eq!((w, h, rgb.len()), (16, 16, 16 * 16 * 3));
    for (width, height) in [(20_000, 20_000), (9000, 100), (6000, 6000)] {
        let e = mjpeg::decode_rgb(&jpeg_claiming(width, height)).unwrap_err();
        assert!(
            matches!(e, FrameError::TooLarge { .. }),
            "{width}x{height}: {e}"
        );
    }
}

#[test]
fn a_file_too_large_for_an_image_is_refused_unread() {
    let dir = fresh("large");
    let path = dir.join("huge.jpg");
    let file = std::fs::File::create(&path).unwrap();
    // Sparse: nothing of it is written to the disk.
    file.set_len(images::MAX_IMAGE_FILE_BYTES + 1).unwrap();
    let e = images::load(&path).unwrap_err();
    assert!(matches!(e, ImageError::Io { .. }), "{e}");
    assert!(e.to_string().contains("huge.jpg"), "{e}");
}

fn write_jpeg(path: &Path) {
    std::fs::write(path, jpeg_claiming(16, 16)).unwrap();
}

#[test]
fn folder_links_that_loop_list_each_image_once_and_end() {
    let dir = fresh("loops");
    for class in ["IS", "LG"] {
        std::fs::create_dir_all(dir.join(class)).unwrap();
        for k in 0..3 {
            write_jpeg(&dir.join(class).join(format!("{k}.jpg")));
        }
    }
    // One link to the root itself, one to a parent from inside a class
    // folder, one to a sibling: each would list the images again, and two
    // together never ended.
    std::os::unix::fs::symlink(".", dir.join("loop")).unwrap();
    std::os::unix::fs::symlink("..", dir.join("IS").join("up")).unwrap();
    std::os::unix::fs::symlink("../LG", dir.join("IS").join("lg")).unwrap();
    // A link to one image beside it names the same file again.
    std::os::unix::fs::symlink("0.jpg", dir.join("LG").join("again.jpg")).unwrap();
    let root = dir.clone();
    let set = returns("ImageSet::open over looping links", move || {
        ImageSet::open(&root, None)
    })
    .unwrap();
    assert_eq!(set.items.len(), 6, "{:#?}", set.items);
    let labelled = |t| set.items.iter().filter(|i| i.truth == Some(t)).count();
    assert_eq!(labelled(exohal_core::Terrain::InclineStairs), 3);
    assert_eq!(labelled(exohal_core::Terrain::LevelGround), 3);
}
