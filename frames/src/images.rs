//! Folders of JPEG or PNG images, labelled by sub-folder names (`IS/`,
//! `LG/`, `DS/`, or `incline_stairs/`, `level_ground/`, `decline_stairs/`,
//! or ExoNet's twelve class names) or by a CSV index
//! (`filename,category`): what the `images` camera plays, `exohal
//! classify` scores and `exohal train` learns from.
//!
//! [`ImageSet`] finds and labels the images; [`load`] decodes one (the
//! webcam MJPEG decoder of [`crate::mjpeg`] for JPEG, the `png` crate for
//! PNG); [`load_fitted`] fits it to a classifier's input.

use crate::mjpeg::{self, FrameError};
use crate::resize::Fitter;
use exohal_core::Terrain;
use std::path::{Path, PathBuf};

/// Why a folder of images, its index or one of its images did not load;
/// each names the file (and the index's line).
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    /// A file or folder that could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// What was read.
        path: PathBuf,
        /// The system's reason.
        #[source]
        source: std::io::Error,
    },
    /// The root is not a folder.
    #[error("{}: not a folder", .0.display())]
    NotAFolder(PathBuf),
    /// A folder with no image in it.
    #[error("{}: no JPEG or PNG images (*.jpg, *.jpeg, *.png)", .0.display())]
    NoImages(PathBuf),
    /// A line of the CSV index that does not say which image is of which
    /// class.
    #[error("{}: line {line}: {why}", index.display())]
    Index {
        /// The index.
        index: PathBuf,
        /// Its line, from 1.
        line: usize,
        /// What is wrong with it.
        why: String,
    },
    /// An image that does not decode or fit.
    #[error("{}: {source}", path.display())]
    Image {
        /// The image.
        path: PathBuf,
        /// Why.
        #[source]
        source: FrameError,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ImageError + '_ {
    move |source| ImageError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// One image and its label.
#[derive(Clone, Debug, PartialEq)]
pub struct Item {
    /// The file.
    pub path: PathBuf,
    /// Its class, when labelled.
    pub truth: Option<Terrain>,
}

/// The images of a folder, in path order.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageSet {
    /// The folder.
    pub root: PathBuf,
    /// The images.
    pub items: Vec<Item>,
}

/// The class a folder or CSV category names: the abbreviations or the
/// paper's names, any case, `-`, `_` or space between words; or one of
/// ExoNet's 12 classes ([`exonet_label`]).
pub fn parse_label(name: &str) -> Option<Terrain> {
    if let Some(t) = exonet_label(name) {
        return Some(t);
    }
    let n: String = name
        .trim()
        .to_ascii_lowercase()
        .chars()
        .map(|c| if c == '-' || c == ' ' { '_' } else { c })
        .collect();
    match n.as_str() {
        "is" | "incline_stairs" | "stairs_up" | "upstairs" => Some(Terrain::InclineStairs),
        "lg" | "level_ground" | "level" => Some(Terrain::LevelGround),
        "ds" | "decline_stairs" | "stairs_down" | "downstairs" => Some(Terrain::DeclineStairs),
        _ => None,
    }
}

/// ExoNet's 12 classes (`IS-S`, `LG-T-DS`, ...; StairNet-style CSV
/// indexes use them) mapped to ours by the terrain the walker is about to
/// step on, which is what the camera looks at and what the next step's vote
/// decides: a steady class (`-S`) is its own terrain, a transition (`A-T-B`)
/// is its destination B, and doors, walls, seats and other obstacles (DW,
/// SE, O) stand on level ground. So `IS-T-LG` (the top of a flight, the
/// landing ahead) is LG and `LG-T-IS` (a flight ahead) is IS.
pub fn exonet_label(name: &str) -> Option<Terrain> {
    let terrain = |part: &str| match part {
        "IS" => Some(Terrain::InclineStairs),
        "DS" => Some(Terrain::DeclineStairs),
        "LG" | "DW" | "SE" | "O" => Some(Terrain::LevelGround),
        _ => None,
    };
    let upper = name.trim().to_ascii_uppercase();
    let parts: Vec<&str> = upper.split('-').collect();
    match parts.as_slice() {
        [on, "S"] => terrain(on),
        [from, "T", to] => terrain(from).and(terrain(to)),
        _ => None,
    }
}

fn is_image(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "jpg" | "jpeg" | "png"))
}

/// The images under a folder, following links to folders and files, each
/// file once and each folder once: a link back up the tree (`ln -s . loop`)
/// ends there instead of listing every image again or recursing forever.
/// The real tree is walked first, so that where a link and a real path
/// reach one image, the real path (and the label of its folder) is kept.
#[derive(Default)]
struct Walk {
    /// Images taken, by identity.
    files: std::collections::HashSet<(u64, u64)>,
    /// The folders of the real tree (no link followed).
    real_dirs: std::collections::HashSet<(u64, u64)>,
    /// Folders reached through a link.
    linked_dirs: std::collections::HashSet<(u64, u64)>,
    out: Vec<PathBuf>,
}

impl Walk {
    /// `dir`'s entries, sorted, so that which of two paths to one file is
    /// kept does not depend on the order the file system lists them in.
    fn entries(dir: &Path) -> Result<Vec<PathBuf>, ImageError> {
        let mut entries = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(io(dir))? {
            entries.push(entry.map_err(io(dir))?.path());
        }
        entries.sort();
        Ok(entries)
    }

    /// The real tree under `dir`: no link followed.
    fn real(&mut self, dir: &Path) -> Result<(), ImageError> {
        for path in Self::entries(dir)? {
            let Ok(metadata) = std::fs::symlink_metadata(&path) else {
                continue;
            };
            if metadata.is_dir() {
                self.real_dirs.insert(identity(&metadata));
                self.real(&path)?;
            } else if metadata.is_file()
                && is_image(&path)
                && self.files.insert(identity(&metadata))
            {
                self.out.push(path);
            }
        }
        Ok(())
    }

    /// What links under `dir` reach and the real walk did not; `linked`:
    /// whether `dir` itself was reached through one.
    fn links(&mut self, dir: &Path, linked: bool) -> Result<(), ImageError> {
        for path in Self::entries(dir)? {
            let Ok(own) = std::fs::symlink_metadata(&path) else {
                continue;
            };
            // A dangling link is no image; it is left out.
            let Ok(metadata) = std::fs::metadata(&path) else {
                continue;
            };
            let id = identity(&metadata);
            let via_link = linked || own.is_symlink();
            if metadata.is_dir() {
                let enter = if via_link {
                    !self.real_dirs.contains(&id) && self.linked_dirs.insert(id)
                } else {
                    true
                };
                if enter {
                    self.links(&path, via_link)?;
                }
            } else if via_link && is_image(&path) && self.files.insert(id) {
                self.out.push(path);
            }
        }
        Ok(())
    }
}

/// A file's identity whatever path reaches it: device and inode.
fn identity(metadata: &std::fs::Metadata) -> (u64, u64) {
    use std::os::unix::fs::MetadataExt;
    (metadata.dev(), metadata.ino())
}

/// The images under `root`, each once (see [`Walk`]), sorted.
fn walk(root: &Path) -> Result<Vec<PathBuf>, ImageError> {
    let mut walk = Walk::default();
    let metadata = std::fs::metadata(root).map_err(io(root))?;
    walk.real_dirs.insert(identity(&metadata));
    walk.real(root)?;
    walk.links(root, false)?;
    let mut paths = walk.out;
    paths.sort();
    Ok(paths)
}

impl ImageSet {
    /// The images under `root`, labelled by `index` (a CSV file of
    /// `filename,category` rows, filenames relative to `root`; a header row
    /// is skipped) or else by the name of the sub-folder right under
    /// `root` that holds them (images elsewhere are unlabelled).
    pub fn open(root: &Path, index: Option<&Path>) -> Result<ImageSet, ImageError> {
        if !root.is_dir() {
            return Err(ImageError::NotAFolder(root.to_path_buf()));
        }
        let items = match index {
            Some(csv_path) => Self::indexed(root, csv_path)?,
            None => {
                walk(root)?
                    .into_iter()
                    .map(|path| {
                        let truth = path
                            .strip_prefix(root)
                            .ok()
                            .and_then(|rel| {
                                let mut parts = rel.components();
                                let first = parts.next()?;
                                parts.next()?; // a sub-folder, not a file at the root
                                first.as_os_str().to_str()
                            })
                            .and_then(parse_label);
                        Item { path, truth }
                    })
                    .collect()
            }
        };
        if items.is_empty() {
            return Err(ImageError::NoImages(root.to_path_buf()));
        }
        Ok(ImageSet {
            root: root.to_path_buf(),
            items,
        })
    }

    fn indexed(root: &Path, csv_path: &Path) -> Result<Vec<Item>, ImageError> {
        let file = std::fs::File::open(csv_path).map_err(io(csv_path))?;
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(file);
        let mut items = Vec::new();
        for (n, record) in reader.records().enumerate() {
            let line = n + 1;
            let at_line = |why: String| ImageError::Index {
                index: csv_path.to_path_buf(),
                line,
                why,
            };
            let record = record.map_err(|e| at_line(e.to_string()))?;
            let (Some(file), Some(category)) = (record.get(0), record.get(1)) else {
                return Err(at_line("expected filename,category".into()));
            };
            if line == 1 && file.eq_ignore_ascii_case("filename") {
                continue;
            }
            let truth = parse_label(category).ok_or_else(|| {
                at_line(format!(
                    "category {category:?} is not IS, LG or DS (or one of ExoNet's 12 classes, such as LG-T-IS)"
                ))
            })?;
            // Relative to the root, or, as StairNet lays them out, under a
            // folder named after the category.
            let path = [root.join(file), root.join(category).join(file)]
                .into_iter()
                .find(|p| p.is_file())
                .ok_or_else(|| {
                    at_line(format!(
                        "neither {} nor {} exists",
                        root.join(file).display(),
                        root.join(category).join(file).display()
                    ))
                })?;
            items.push(Item {
                path,
                truth: Some(truth),
            });
        }
        Ok(items)
    }

    /// Whether every image has a label.
    pub fn labelled(&self) -> bool {
        self.items.iter().all(|i| i.truth.is_some())
    }
}

/// Decodes an image file to (width, height, RGB8); the error names the
/// file and what is wrong.
pub fn load(path: &Path) -> Result<mjpeg::Rgb, ImageError> {
    let bytes = read_capped(path)?;
    let is_png = bytes.starts_with(b"\x89PNG\r\n\x1a\n");
    let decoded = if is_png {
        decode_png(&bytes)
    } else {
        mjpeg::decode_rgb(&bytes)
    };
    decoded.map_err(|source| ImageError::Image {
        path: path.to_path_buf(),
        source,
    })
}

/// The largest image file read, bytes: a 24 MP photo is a few MB.
pub const MAX_IMAGE_FILE_BYTES: u64 = 64 << 20;

/// `path`'s bytes, refused past [`MAX_IMAGE_FILE_BYTES`] (a device file or
/// a fifo named as an image is read no further than that either).
fn read_capped(path: &Path) -> Result<Vec<u8>, ImageError> {
    use std::io::Read;
    let file = std::fs::File::open(path).map_err(io(path))?;
    let mut bytes = Vec::new();
    file.take(MAX_IMAGE_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(io(path))?;
    if bytes.len() as u64 > MAX_IMAGE_FILE_BYTES {
        return Err(ImageError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::other(format!(
                "larger than {MAX_IMAGE_FILE_BYTES} bytes: not an image a camera makes"
            )),
        });
    }
    Ok(bytes)
}

/// A PNG of any colour type and depth, as RGB8.
pub fn decode_png(bytes: &[u8]) -> Result<mjpeg::Rgb, FrameError> {
    let png = |why: String| FrameError::Png(why);
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = decoder
        .read_info()
        .map_err(|e| png(format!("not a PNG: {e}")))?;
    // The size from the header first: a bomb (a 69-byte PNG can claim
    // 100000 x 100000) is refused before its pixels are allocated.
    let header = reader.info();
    mjpeg::check_image_size(u64::from(header.width), u64::from(header.height))?;
    let mut buffer = vec![
        0;
        reader
            .output_buffer_size()
            .ok_or_else(|| png("PNG too large to decode".into()))?
    ];
    let info = reader
        .next_frame(&mut buffer)
        .map_err(|e| png(format!("PNG does not decode: {e}")))?;
    let (w, h) = (info.width, info.height);
    let data = &buffer[..info.buffer_size()];
    let rgb = match info.color_type {
        png::ColorType::Rgb => data.to_vec(),
        png::ColorType::Rgba => data
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        png::ColorType::Grayscale => data.iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => data.chunks_exact(2).flat_map(|p| [p[0]; 3]).collect(),
        png::ColorType::Indexed => return Err(png("indexed PNG not expanded".into())),
    };
    Ok((w, h, rgb))
}

/// Decodes `path` and fits it to `width` x `height`.
pub fn load_fitted(
    path: &Path,
    fitter: &mut Fitter,
    width: u32,
    height: u32,
) -> Result<Vec<u8>, ImageError> {
    let (w, h, rgb) = load(path)?;
    let mut out = Vec::new();
    fitter
        .fit(&rgb, w, h, width, height, &mut out)
        .map_err(|source| ImageError::Image {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(out)
}
