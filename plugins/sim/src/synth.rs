//! Labelled pictures for training a terrain classifier, rendered by the sim
//! camera's renderer ([`crate::render`]) with everything but the geometry
//! varied: stair rise and tread, flight length, one to three flights with
//! landings between them, where the camera stands,
//! its height, pitch and field of view, the walkway's width, the textures
//! and lighting (the scene's seed), the exposure and white balance, then
//! blur and sensor noise. The classes
//! share textures, palettes and lighting, so only geometry tells them
//! apart.
//!
//! A picture's label is what the sim camera reports ([`Path::salient_terrain`]
//! over the camera's view window): stairs when a flight is within
//! `view_near_m..view_far_m` ahead, level ground otherwise, even when a
//! flight shows farther away.

use crate::path::{Path, Segment};
use crate::render::{CameraGeometry, Scene};
use exohal_core::Terrain;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

/// What to render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SynthConfig {
    /// Picture width and height, pixels.
    pub size: u32,
    /// Nearest distance ahead that labels a picture, m (the sim camera's).
    pub view_near_m: f64,
    /// Farthest, m.
    pub view_far_m: f64,
    /// The seed of everything.
    pub seed: u64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            size: 400,
            view_near_m: 0.55,
            view_far_m: 1.4,
            seed: 0,
        }
    }
}

/// One labelled picture: RGB8, `size * size * 3` bytes.
pub struct Sample {
    /// Its class.
    pub terrain: Terrain,
    /// The pixels.
    pub rgb: Vec<u8>,
}

/// Renders picture `index` of class `terrain`: the same arguments give the
/// same picture.
pub fn sample(config: &SynthConfig, terrain: Terrain, index: u64) -> Sample {
    let mut rng = StdRng::seed_from_u64(
        config.seed
            ^ (terrain as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03),
    );
    let rise_m = rng.random_range(0.13..0.20);
    let tread_m = rng.random_range(0.24..0.34);
    let steps = rng.random_range(4..16u32);
    let before_m = rng.random_range(3.0..12.0);
    // Level-ground pictures come from paths with and without a flight
    // ahead, so that a far flight in view does not mean stairs.
    let flight_up = match terrain {
        Terrain::InclineStairs => true,
        Terrain::DeclineStairs => false,
        Terrain::LevelGround => rng.random_bool(0.5),
    };
    let flight = if flight_up {
        Segment::StairsUp {
            steps,
            rise_m,
            tread_m,
        }
    } else {
        Segment::StairsDown {
            steps,
            rise_m,
            tread_m,
        }
    };
    // One to three flights the same way, with landings between them, as
    // stairwells are built (the paper's path has 1.5 m landings).
    let flights = rng.random_range(1..=3u32);
    let landing_m = rng.random_range(1.0..2.6);
    let mut segments = vec![Segment::Level { length_m: before_m }];
    for f in 0..flights {
        if f > 0 {
            segments.push(Segment::Level {
                length_m: landing_m,
            });
        }
        segments.push(flight);
    }
    segments.push(Segment::Level { length_m: 15.0 });
    let path = Path::new(segments).expect("a valid synthetic path");
    let stairs_m =
        f64::from(flights) * f64::from(steps) * tread_m + f64::from(flights - 1) * landing_m;
    let (near, far) = (config.view_near_m, config.view_far_m);
    // Where the camera stands: with a flight inside the view window for
    // stairs; for level ground anywhere before the window reaches the
    // first flight (a third of them just before it, where the label
    // turns), on a landing, or on the level after the last flight. A draw
    // whose label is not `terrain` is drawn again.
    let at_m = loop {
        let at = match terrain {
            Terrain::LevelGround => match rng.random_range(0..10u32) {
                0..=3 => rng.random_range(0.0..(before_m - far).max(0.1)),
                4..=6 => rng.random_range((before_m - far - 1.5).max(0.0)..before_m - far + 0.3),
                7 => rng.random_range(before_m..before_m + stairs_m),
                _ => rng.random_range(before_m + stairs_m..before_m + stairs_m + 8.0),
            },
            _ => rng.random_range((before_m - far + 0.05)..(before_m + stairs_m - near)),
        };
        if path.salient_terrain(at + near, at + far) == terrain {
            break at;
        }
    };
    let geometry = CameraGeometry {
        height_m: rng.random_range(0.9..1.1),
        pitch_deg: rng.random_range(33.0..47.0),
        fov_deg: rng.random_range(64.0..76.0),
        vertical_fov_deg: rng.random_range(40.0..47.0),
        walkway_m: rng.random_range(1.0..2.2),
    };
    let scene = Scene::new(&path, rng.random());
    let size = config.size as usize;
    let mut rgb = Vec::new();
    scene.render(at_m, &geometry, size, size, rng.random(), &mut rgb);
    // Exposure and white balance of this picture's camera: lighting varies
    // more between pictures than between classes.
    let exposure = rng.random_range(0.55..1.45);
    let balance = [
        rng.random_range(0.85..1.15),
        rng.random_range(0.9..1.1),
        rng.random_range(0.85..1.15),
    ];
    for px in rgb.chunks_exact_mut(3) {
        for c in 0..3 {
            px[c] = (f64::from(px[c]) * exposure * balance[c])
                .round()
                .clamp(0.0, 255.0) as u8;
        }
    }
    let radius = rng.random_range(0..3usize);
    box_blur(&mut rgb, size, radius);
    let sigma = rng.random_range(0.0..8.0);
    if let Ok(noise) = Normal::new(0.0, sigma) {
        for v in &mut rgb {
            *v = (f64::from(*v) + noise.sample(&mut rng))
                .round()
                .clamp(0.0, 255.0) as u8;
        }
    }
    Sample { terrain, rgb }
}

/// A separable box blur of `radius` pixels, in place (radius 0: none).
fn box_blur(rgb: &mut [u8], size: usize, radius: usize) {
    if radius == 0 {
        return;
    }
    let mut tmp = vec![0u8; rgb.len()];
    let pass = |src: &[u8], dst: &mut [u8], horizontal: bool| {
        for y in 0..size {
            for x in 0..size {
                for c in 0..3 {
                    let mut sum = 0u32;
                    let mut n = 0u32;
                    for d in -(radius as isize)..=radius as isize {
                        let (xx, yy) = if horizontal {
                            (x as isize + d, y as isize)
                        } else {
                            (x as isize, y as isize + d)
                        };
                        if (0..size as isize).contains(&xx) && (0..size as isize).contains(&yy) {
                            sum += u32::from(src[(yy as usize * size + xx as usize) * 3 + c]);
                            n += 1;
                        }
                    }
                    dst[(y * size + x) * 3 + c] = (sum / n) as u8;
                }
            }
        }
    };
    pass(rgb, &mut tmp, true);
    pass(&tmp, rgb, false);
}

/// Why a dataset was not written.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The folder holds something already.
    #[error("{}: not empty; name a new folder (nothing is overwritten)", .0.display())]
    NotEmpty(std::path::PathBuf),
    /// A folder or file could not be made or read.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The folder or file.
        path: std::path::PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// A picture did not encode.
    #[error("{}: {source}", .path.display())]
    Png {
        /// The file.
        path: std::path::PathBuf,
        /// What the encoder said.
        source: png::EncodingError,
    },
}

/// `exohal dataset synth`: writes `per_class` pictures of each class into
/// `out`, a folder per class (`IS/`, `LG/`, `DS/`) of PNG files, the
/// layout `exohal classify` and `exohal train` read, on `threads`
/// threads; `progress` is told each picture written. A non-empty `out` is
/// refused (nothing is overwritten).
pub fn write_dataset(
    out: &std::path::Path,
    per_class: u64,
    config: &SynthConfig,
    threads: usize,
    progress: &(dyn Fn() + Sync),
) -> Result<(), DatasetError> {
    let io = |path: &std::path::Path| {
        let path = path.to_path_buf();
        move |source| DatasetError::Io { path, source }
    };
    if out.is_dir() && std::fs::read_dir(out).map_err(io(out))?.next().is_some() {
        return Err(DatasetError::NotEmpty(out.to_path_buf()));
    }
    for t in Terrain::ALL {
        let folder = out.join(t.abbreviation());
        std::fs::create_dir_all(&folder).map_err(io(&folder))?;
    }
    let jobs: Vec<(Terrain, u64)> = Terrain::ALL
        .iter()
        .flat_map(|t| (0..per_class).map(move |i| (*t, i)))
        .collect();
    let threads = threads.max(1);
    let failure = std::sync::Mutex::new(None::<DatasetError>);
    std::thread::scope(|s| {
        for worker in 0..threads {
            let (jobs, failure) = (&jobs, &failure);
            s.spawn(move || {
                for (terrain, index) in jobs.iter().skip(worker).step_by(threads) {
                    let picture = sample(config, *terrain, *index);
                    let path = out
                        .join(terrain.abbreviation())
                        .join(format!("{index:05}.png"));
                    if let Err(e) = write_png(&path, config.size, &picture.rgb) {
                        *failure.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                        return;
                    }
                    progress();
                }
            });
        }
    });
    match failure.into_inner().unwrap_or_else(|p| p.into_inner()) {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

fn write_png(path: &std::path::Path, size: u32, rgb: &[u8]) -> Result<(), DatasetError> {
    let png = |source| DatasetError::Png {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::create(path).map_err(|source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), size, size);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(png)?;
    writer.write_image_data(rgb).map_err(png)?;
    writer.finish().map_err(png)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mean_rgb(rgb: &[u8]) -> [f64; 3] {
        let mut m = [0.0; 3];
        for px in rgb.chunks_exact(3) {
            for c in 0..3 {
                m[c] += f64::from(px[c]);
            }
        }
        let n = (rgb.len() / 3) as f64;
        m.map(|v| v / n)
    }

    #[test]
    fn the_same_arguments_render_the_same_picture() {
        let config = SynthConfig {
            size: 48,
            ..Default::default()
        };
        let a = sample(&config, Terrain::InclineStairs, 3).rgb;
        assert_eq!(a, sample(&config, Terrain::InclineStairs, 3).rgb);
        assert_ne!(a, sample(&config, Terrain::InclineStairs, 4).rgb);
        assert_eq!(a.len(), 48 * 48 * 3);
    }

    /// A classifier that sees only a picture's mean colour (nearest class
    /// centroid, fitted on one half, scored on the other) must not do much
    /// better than chance: colour alone does not tell the classes apart.
    #[test]
    fn mean_colour_alone_scores_at_most_half() {
        let config = SynthConfig {
            size: 64,
            seed: 11,
            ..Default::default()
        };
        let per_class = 300u64;
        let colours: Vec<Vec<[f64; 3]>> = Terrain::ALL
            .iter()
            .map(|t| {
                (0..per_class)
                    .map(|i| mean_rgb(&sample(&config, *t, i).rgb))
                    .collect()
            })
            .collect();
        let half = (per_class / 2) as usize;
        let centroids: Vec<[f64; 3]> = colours
            .iter()
            .map(|c| {
                let mut m = [0.0; 3];
                for v in &c[..half] {
                    for k in 0..3 {
                        m[k] += v[k] / half as f64;
                    }
                }
                m
            })
            .collect();
        let (mut right, mut total) = (0, 0);
        for (truth, c) in colours.iter().enumerate() {
            for v in &c[half..] {
                let d = |m: &[f64; 3]| (0..3).map(|k| (v[k] - m[k]).powi(2)).sum::<f64>();
                let guess = (0..3)
                    .min_by(|&a, &b| d(&centroids[a]).total_cmp(&d(&centroids[b])))
                    .unwrap();
                right += usize::from(guess == truth);
                total += 1;
            }
        }
        let accuracy = right as f64 / total as f64;
        println!(
            "mean-colour classifier: {:.1} % on {total} pictures",
            100.0 * accuracy
        );
        assert!(
            accuracy <= 0.5,
            "mean colour tells the classes apart: {accuracy}"
        );
    }
}
