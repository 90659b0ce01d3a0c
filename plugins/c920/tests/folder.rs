//! The image-folder camera: labels from sub-folders and CSV indexes, PNG
//! and JPEG files of every common kind, bad files reported and skipped,
//! frames played at the rate with their labels.

use exohal_c920::folder::{FolderCamera, FolderConfig};
use exohal_core::{Camera, Terrain};
use exohal_frames::images::{ImageError, ImageSet, load};
use exohal_frames::mjpeg::FrameError;
use exohal_hal::RunClock;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn fresh(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("exohal-c920-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn jpeg(path: &Path, w: u16, h: u16, rgb: [u8; 3]) {
    let pixels: Vec<u8> = (0..w as usize * h as usize).flat_map(|_| rgb).collect();
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    jpeg_encoder::Encoder::new_file(path, 95)
        .unwrap()
        .encode(&pixels, w, h, jpeg_encoder::ColorType::Rgb)
        .unwrap();
}

fn png(path: &Path, w: u32, h: u32, color: png::ColorType, depth: png::BitDepth, data: &[u8]) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut encoder = png::Encoder::new(file, w, h);
    encoder.set_color(color);
    encoder.set_depth(depth);
    encoder
        .write_header()
        .unwrap()
        .write_image_data(data)
        .unwrap();
}

#[test]
fn sub_folders_label_the_images_by_any_common_name() {
    let dir = fresh("labels");
    jpeg(&dir.join("IS/a.jpg"), 16, 16, [200, 0, 0]);
    jpeg(&dir.join("level_ground/b.JPEG"), 16, 16, [0, 200, 0]);
    jpeg(&dir.join("Stairs-Down/c.jpg"), 16, 16, [0, 0, 200]);
    jpeg(&dir.join("loose.jpg"), 16, 16, [9, 9, 9]);
    std::fs::write(dir.join("notes.txt"), "not an image").unwrap();
    let set = ImageSet::open(&dir, None).unwrap();
    let labels: Vec<(String, Option<Terrain>)> = set
        .items
        .iter()
        .map(|i| {
            (
                i.path.file_name().unwrap().to_string_lossy().into_owned(),
                i.truth,
            )
        })
        .collect();
    assert_eq!(
        labels,
        [
            ("a.jpg".to_string(), Some(Terrain::InclineStairs)),
            ("c.jpg".to_string(), Some(Terrain::DeclineStairs)),
            ("b.JPEG".to_string(), Some(Terrain::LevelGround)),
            ("loose.jpg".to_string(), None),
        ]
    );
    assert!(!set.labelled());
}

#[test]
fn a_csv_index_labels_the_images_and_its_mistakes_are_named_by_line() {
    let dir = fresh("index");
    jpeg(&dir.join("x.jpg"), 8, 8, [1, 2, 3]);
    jpeg(&dir.join("y.jpg"), 8, 8, [1, 2, 3]);
    std::fs::write(
        dir.join("labels.csv"),
        "filename,category\nx.jpg,DS\ny.jpg, incline_stairs\n",
    )
    .unwrap();
    let set = ImageSet::open(&dir, Some(&dir.join("labels.csv"))).unwrap();
    assert_eq!(
        set.items.iter().map(|i| i.truth).collect::<Vec<_>>(),
        [Some(Terrain::DeclineStairs), Some(Terrain::InclineStairs)]
    );
    assert!(set.labelled());
    std::fs::write(dir.join("bad.csv"), "x.jpg,DS\ny.jpg,ramp\n").unwrap();
    let e = ImageSet::open(&dir, Some(&dir.join("bad.csv"))).unwrap_err();
    assert!(
        matches!(&e, ImageError::Index { line: 2, why, .. } if why.contains("\"ramp\"")),
        "{e}"
    );
    std::fs::write(dir.join("missing.csv"), "z.jpg,LG\n").unwrap();
    let e = ImageSet::open(&dir, Some(&dir.join("missing.csv"))).unwrap_err();
    assert!(
        matches!(&e, ImageError::Index { line: 1, why, .. } if why.contains("z.jpg")),
        "{e}"
    );
    let e = ImageSet::open(&fresh("empty"), None).unwrap_err();
    assert!(matches!(e, ImageError::NoImages(_)), "{e}");
    assert!(e.to_string().contains("no JPEG or PNG images"), "{e}");
}

#[test]
fn exonet_classes_map_to_the_terrain_ahead_and_stairnet_indexes_load() {
    use exohal_frames::images::exonet_label;
    let (is, lg, ds) = (
        Some(Terrain::InclineStairs),
        Some(Terrain::LevelGround),
        Some(Terrain::DeclineStairs),
    );
    for (class, terrain) in [
        ("DS-T-LG", lg),
        ("DW-S", lg),
        ("DW-T-O", lg),
        ("IS-S", is),
        ("IS-T-DW", lg),
        ("IS-T-LG", lg),
        ("LG-S", lg),
        ("LG-T-DS", ds),
        ("LG-T-DW", lg),
        ("LG-T-IS", is),
        ("LG-T-O", lg),
        ("LG-T-SE", lg),
    ] {
        assert_eq!(exonet_label(class), terrain, "{class}");
    }
    for bad in ["IS-X", "LG-T", "XX-S", "LG-T-XX", "IS-S-LG"] {
        assert_eq!(exonet_label(bad), None, "{bad}");
    }
    // StairNet's layout: {root}/{category}/{filename}, indexed by a CSV.
    let dir = fresh("stairnet");
    for (category, file) in [
        ("LG-T-IS", "a.jpg"),
        ("IS-S", "b.jpg"),
        ("DS-T-LG", "c.jpg"),
    ] {
        std::fs::create_dir_all(dir.join(category)).unwrap();
        jpeg(&dir.join(category).join(file), 8, 8, [9, 9, 9]);
    }
    std::fs::write(
        dir.join("index.csv"),
        "filename,category\na.jpg,LG-T-IS\nb.jpg,IS-S\nc.jpg,DS-T-LG\n",
    )
    .unwrap();
    let set = ImageSet::open(&dir, Some(&dir.join("index.csv"))).unwrap();
    assert_eq!(
        set.items.iter().map(|i| i.truth).collect::<Vec<_>>(),
        [is, is, lg]
    );
}

#[test]
fn pngs_of_every_colour_type_and_depth_decode_to_rgb() {
    let dir = fresh("png");
    png(
        &dir.join("rgb.png"),
        2,
        1,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &[10, 20, 30, 40, 50, 60],
    );
    png(
        &dir.join("rgba.png"),
        1,
        1,
        png::ColorType::Rgba,
        png::BitDepth::Eight,
        &[10, 20, 30, 0],
    );
    png(
        &dir.join("grey.png"),
        2,
        1,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        &[0, 255],
    );
    png(
        &dir.join("rgb16.png"),
        1,
        1,
        png::ColorType::Rgb,
        png::BitDepth::Sixteen,
        &[0xFF, 0xFF, 0x80, 0x00, 0x00, 0x00],
    );
    assert_eq!(
        load(&dir.join("rgb.png")).unwrap(),
        (2, 1, vec![10, 20, 30, 40, 50, 60])
    );
    assert_eq!(
        load(&dir.join("rgba.png")).unwrap(),
        (1, 1, vec![10, 20, 30])
    );
    assert_eq!(
        load(&dir.join("grey.png")).unwrap(),
        (2, 1, vec![0, 0, 0, 255, 255, 255])
    );
    assert_eq!(
        load(&dir.join("rgb16.png")).unwrap(),
        (1, 1, vec![255, 128, 0])
    );
    std::fs::write(dir.join("broken.png"), b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let e = load(&dir.join("broken.png")).unwrap_err();
    assert!(
        matches!(&e, ImageError::Image { path, source: FrameError::Png(_) } if path.ends_with("broken.png")),
        "{e}"
    );
    jpeg(&dir.join("ok.jpg"), 24, 8, [250, 250, 250]);
    let (w, h, rgb) = load(&dir.join("ok.jpg")).unwrap();
    assert_eq!((w, h), (24, 8));
    assert!(rgb.iter().all(|&b| b > 240));
}

#[test]
fn the_camera_plays_at_its_rate_with_labels_and_skips_bad_files() {
    let dir = fresh("play");
    jpeg(&dir.join("IS/a.jpg"), 32, 24, [200, 0, 0]);
    std::fs::create_dir_all(dir.join("LG")).unwrap();
    std::fs::write(dir.join("LG/truncated.jpg"), b"\xFF\xD8\xFF\xE0garbage").unwrap();
    jpeg(&dir.join("LG/b.jpg"), 32, 24, [0, 200, 0]);
    let set = ImageSet::open(&dir, None).unwrap();
    let config = FolderConfig {
        fps: 20.0,
        repeat: true,
        width: 16,
        height: 16,
    };
    let mut camera = FolderCamera::new(set, config, RunClock::new());
    camera.start().unwrap();
    let started = Instant::now();
    let mut frames = Vec::new();
    let mut said = Vec::new();
    while started.elapsed() < Duration::from_millis(1000) {
        match camera.read() {
            Ok(Some(f)) => {
                assert_eq!((f.width, f.height, f.data.len()), (16, 16, 16 * 16 * 3));
                frames.push(f);
            }
            Ok(None) => {}
            // A file that does not decode is said once, and the camera
            // goes on.
            Err(e) => {
                assert!(e.retryable(), "{e}");
                said.push(e.message);
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(said.len(), 1, "said once, in every round skipped: {said:?}");
    assert!(
        said[0].contains("truncated.jpg") && said[0].ends_with("skipped"),
        "{said:?}"
    );
    camera.stop().unwrap();
    assert!(
        (14..=22).contains(&frames.len()),
        "about 20 frames in 1 s: {}",
        frames.len()
    );
    let truths: Vec<_> = frames.iter().take(4).map(|f| f.truth).collect();
    assert_eq!(
        truths,
        [
            Some(Terrain::InclineStairs),
            Some(Terrain::LevelGround),
            Some(Terrain::InclineStairs),
            Some(Terrain::LevelGround)
        ],
        "in path order, the bad file skipped"
    );
    assert!(
        frames[0].data[0] > 150 && frames[1].data[1] > 150,
        "the pictures themselves"
    );
    let bad = camera.bad_files();
    assert_eq!(bad.len(), 1, "reported once: {bad:?}");
    assert!(bad[0].contains("truncated.jpg"), "{bad:?}");
}

#[test]
fn a_folder_where_nothing_decodes_is_an_error_of_read() {
    let dir = fresh("allbad");
    std::fs::write(dir.join("a.jpg"), b"not a jpeg").unwrap();
    let set = ImageSet::open(&dir, None).unwrap();
    let mut camera = FolderCamera::new(
        set,
        FolderConfig {
            fps: 30.0,
            repeat: true,
            width: 8,
            height: 8,
        },
        RunClock::new(),
    );
    camera.start().unwrap();
    let until = Instant::now() + Duration::from_secs(2);
    let e = loop {
        match camera.read() {
            // The file itself, said first; then the camera fails for good.
            Err(e) if e.retryable() => assert!(e.message.contains("a.jpg"), "{e}"),
            Err(e) => break e,
            Ok(_) => assert!(Instant::now() < until, "no error"),
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    assert!(
        e.message.contains("no image decodes") && e.message.contains("a.jpg"),
        "{e}"
    );
}
