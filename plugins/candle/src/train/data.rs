//! Training data: a labelled image set split into train, validation and
//! test sets, each picture decoded and fitted to the network's input once,
//! then augmented per batch.

use super::error::TrainError;
use candle_core::{Device, Tensor};
use exohal_core::Terrain;
use exohal_frames::images::{ImageSet, load_fitted};
use exohal_frames::resize::Fitter;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use std::path::PathBuf;

/// Fractions of each class for training, validation and test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Split {
    pub train: f64,
    pub validation: f64,
    pub test: f64,
}

impl Split {
    /// The paper's 80/10/10.
    pub const PAPER: Split = Split {
        train: 0.8,
        validation: 0.1,
        test: 0.1,
    };

    /// `"0.8,0.1,0.1"` (or percentages, `"80,10,10"`); the parts are
    /// scaled to sum to one.
    pub fn parse(text: &str) -> Result<Split, TrainError> {
        let wrong = |expected| TrainError::Setting {
            setting: "split",
            expected,
            found: format!("{text:?}"),
        };
        let three = "three numbers, train,validation,test";
        let parts: Vec<f64> = text
            .split(',')
            .map(|p| p.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| wrong(three))?;
        let [train, validation, test] = parts[..] else {
            return Err(wrong(three));
        };
        let sum = train + validation + test;
        if parts.iter().any(|p| !(p.is_finite() && *p >= 0.0)) || train <= 0.0 || sum <= 0.0 {
            return Err(wrong("non-negative parts with a positive training part"));
        }
        Ok(Split {
            train: train / sum,
            validation: validation / sum,
            test: test / sum,
        })
    }
}

/// One picture: its file and class index (the order of [`Terrain::ALL`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Example {
    pub path: PathBuf,
    pub label: usize,
}

/// The three sets.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Sets {
    pub train: Vec<Example>,
    pub validation: Vec<Example>,
    pub test: Vec<Example>,
}

/// Splits `set` per class (stratified) after a shuffle drawn from `seed`:
/// the same files and seed give the same sets. Every image must be
/// labelled.
pub fn split(set: &ImageSet, split: Split, seed: u64) -> Result<Sets, TrainError> {
    let mut per_class: [Vec<Example>; 3] = Default::default();
    for item in &set.items {
        let terrain = item.truth.ok_or_else(|| TrainError::Data {
            path: item.path.clone(),
            why: "no label (put it in a folder named after its class, IS, LG or DS, or list it in a CSV index)".into(),
        })?;
        per_class[terrain.index()].push(Example {
            path: item.path.clone(),
            label: terrain.index(),
        });
    }
    let mut rng = StdRng::seed_from_u64(seed ^ 0x5EED_0000_5711_u64);
    let mut sets = Sets::default();
    for (class, mut examples) in per_class.into_iter().enumerate() {
        if examples.is_empty() {
            return Err(TrainError::Data {
                path: set.root.clone(),
                why: format!(
                    "no images of class {} (every class needs examples to train on)",
                    Terrain::ALL[class].abbreviation()
                ),
            });
        }
        examples.shuffle(&mut rng);
        let n = examples.len();
        let validation = (split.validation * n as f64).round() as usize;
        let test = ((split.test * n as f64).round() as usize).min(n - validation.min(n));
        let validation = validation.min(n - test);
        let train = n - validation - test;
        if train == 0 {
            return Err(TrainError::Data {
                path: set.root.clone(),
                why: format!(
                    "class {} has {n} images, none left for training after the split",
                    Terrain::ALL[class].abbreviation()
                ),
            });
        }
        let mut rest = examples.split_off(train);
        let test_part = rest.split_off(validation);
        sets.train.extend(examples);
        sets.validation.extend(rest);
        sets.test.extend(test_part);
    }
    Ok(sets)
}

/// Random changes to a training picture, each drawn per picture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Augment {
    /// Mirror left-right with probability 1/2.
    pub flip: bool,
    /// Crop a square of this fraction of the side at least (1: none) and
    /// scale it back to the input size.
    pub min_crop: f64,
    /// Brightness and contrast factors within `1 ± this`.
    pub photometric: f64,
}

impl Augment {
    /// No change.
    pub const NONE: Augment = Augment {
        flip: false,
        min_crop: 1.0,
        photometric: 0.0,
    };
    /// What the trainer does by default: mirror, brightness and contrast.
    /// No crop: a terrain label says what lies in a window of ground
    /// ahead, whose near and far ends are the picture's bottom and top
    /// rows, so a crop can cut away the very stair edge a label rests on
    /// (`--crop` turns it on for data labelled otherwise).
    pub const DEFAULT: Augment = Augment {
        flip: true,
        min_crop: 1.0,
        photometric: 0.25,
    };
}

/// Pictures fitted to the input size, kept in memory once decoded.
pub struct Images {
    size: u32,
    fitted: Vec<Option<Vec<u8>>>,
    fitter: Fitter,
    scratch: Vec<u8>,
    crop: Vec<u8>,
}

impl Images {
    /// A cache of `count` pictures of `size` x `size`.
    pub fn new(count: usize, size: u32) -> Self {
        Self {
            size,
            fitted: vec![None; count],
            fitter: Fitter::new(),
            scratch: Vec::new(),
            crop: Vec::new(),
        }
    }

    /// Picture `slot` (the file `path`), RGB8 at the input size, as the
    /// classifier plugin fits a frame (centred crop, bilinear).
    pub fn get(&mut self, slot: usize, path: &std::path::Path) -> Result<&[u8], TrainError> {
        if self.fitted[slot].is_none() {
            let fitted = load_fitted(path, &mut self.fitter, self.size, self.size)?;
            self.fitted[slot] = Some(fitted);
        }
        Ok(self.fitted[slot].as_deref().unwrap_or_default())
    }

    /// Writes picture `slot`, augmented with `aug` by `rng`, normalised by
    /// `mean` and `std`, into `out` (CHW, `3 * size * size` floats).
    #[allow(clippy::too_many_arguments)]
    pub fn write_input(
        &mut self,
        slot: usize,
        path: &std::path::Path,
        aug: Augment,
        rng: &mut StdRng,
        mean: [f32; 3],
        std: [f32; 3],
        out: &mut [f32],
    ) -> Result<(), TrainError> {
        let size = self.size as usize;
        self.get(slot, path)?;
        let mut scratch = std::mem::take(&mut self.scratch);
        let mut crop_buf = std::mem::take(&mut self.crop);
        let fitted = self.fitted[slot].as_deref().unwrap_or_default();
        let mut picture: &[u8] = fitted;
        if aug.min_crop < 1.0 {
            let side = ((rng.random_range(aug.min_crop..=1.0) * size as f64).round() as usize)
                .clamp(1, size);
            let (x0, y0) = (
                rng.random_range(0..=size - side),
                rng.random_range(0..=size - side),
            );
            crop_buf.clear();
            for y in y0..y0 + side {
                crop_buf
                    .extend_from_slice(&fitted[(y * size + x0) * 3..(y * size + x0 + side) * 3]);
            }
            self.fitter.fit(
                &crop_buf,
                side as u32,
                side as u32,
                self.size,
                self.size,
                &mut scratch,
            )?;
            picture = &scratch;
        }
        let flip = aug.flip && rng.random_bool(0.5);
        let (gain, contrast) = if aug.photometric > 0.0 {
            let p = aug.photometric;
            (
                rng.random_range(1.0 - p..=1.0 + p),
                rng.random_range(1.0 - p..=1.0 + p),
            )
        } else {
            (1.0, 1.0)
        };
        let n = size * size;
        let average = if contrast != 1.0 {
            picture.iter().map(|&v| f64::from(v)).sum::<f64>() / picture.len().max(1) as f64
        } else {
            0.0
        };
        for y in 0..size {
            for x in 0..size {
                let from = y * size + if flip { size - 1 - x } else { x };
                let to = y * size + x;
                for ch in 0..3 {
                    let v = f64::from(picture[from * 3 + ch]);
                    let v = ((v - average) * contrast + average) * gain;
                    let v = (v.clamp(0.0, 255.0) / 255.0) as f32;
                    out[ch * n + to] = (v - mean[ch]) / std[ch];
                }
            }
        }
        self.scratch = scratch;
        self.crop = crop_buf;
        Ok(())
    }
}

/// Assembles a batch of `examples` (with their cache slots) as an NCHW
/// tensor and the label tensor.
#[allow(clippy::too_many_arguments)]
pub fn batch(
    images: &mut Images,
    examples: &[(usize, &Example)],
    aug: Augment,
    rng: &mut StdRng,
    mean: [f32; 3],
    std: [f32; 3],
    buffer: &mut Vec<f32>,
    device: &Device,
) -> Result<(Tensor, Tensor), TrainError> {
    let size = images.size as usize;
    let per = 3 * size * size;
    buffer.clear();
    buffer.resize(per * examples.len(), 0.0);
    for (i, (slot, example)) in examples.iter().enumerate() {
        images.write_input(
            *slot,
            &example.path,
            aug,
            rng,
            mean,
            std,
            &mut buffer[i * per..(i + 1) * per],
        )?;
    }
    let labels: Vec<u32> = examples.iter().map(|(_, e)| e.label as u32).collect();
    let x = Tensor::from_slice(buffer, (examples.len(), 3, size, size), device)?;
    let y = Tensor::new(labels.as_slice(), device)?;
    Ok((x, y))
}

#[cfg(test)]
mod tests {
    use super::*;
    use exohal_frames::images::Item;

    fn set(per_class: [usize; 3]) -> ImageSet {
        let mut items = Vec::new();
        for (c, n) in per_class.iter().enumerate() {
            for i in 0..*n {
                items.push(Item {
                    path: PathBuf::from(format!("{}/{i}.png", Terrain::ALL[c].abbreviation())),
                    truth: Some(Terrain::ALL[c]),
                });
            }
        }
        ImageSet {
            root: PathBuf::from("data"),
            items,
        }
    }

    #[test]
    fn the_split_is_stratified_disjoint_and_seeded() {
        let s = set([100, 50, 20]);
        let sets = split(&s, Split::PAPER, 3).unwrap();
        let count = |v: &[Example], c: usize| v.iter().filter(|e| e.label == c).count();
        assert_eq!([0, 1, 2].map(|c| count(&sets.train, c)), [80, 40, 16]);
        assert_eq!([0, 1, 2].map(|c| count(&sets.validation, c)), [10, 5, 2]);
        assert_eq!([0, 1, 2].map(|c| count(&sets.test, c)), [10, 5, 2]);
        let mut all: Vec<_> = sets
            .train
            .iter()
            .chain(&sets.validation)
            .chain(&sets.test)
            .map(|e| e.path.clone())
            .collect();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), 170);
        assert_eq!(split(&s, Split::PAPER, 3).unwrap(), sets);
        assert_ne!(split(&s, Split::PAPER, 4).unwrap(), sets);
    }

    #[test]
    fn a_split_names_what_is_wrong() {
        let err = split(&set([5, 0, 5]), Split::PAPER, 0).unwrap_err();
        assert!(err.to_string().contains("no images of class LG"), "{err}");
        let mut unlabelled = set([3, 3, 3]);
        unlabelled.items[4].truth = None;
        let err = split(&unlabelled, Split::PAPER, 0).unwrap_err();
        assert!(
            matches!(&err, TrainError::Data { path, why }
                if path.ends_with("LG/1.png") && why.starts_with("no label")),
            "{err}"
        );
        let setting = |text| match Split::parse(text) {
            Err(TrainError::Setting {
                setting, expected, ..
            }) => (setting, expected),
            other => panic!("{text}: {other:?}"),
        };
        assert_eq!(setting("0.8,0.1").1, "three numbers, train,validation,test");
        assert_eq!(
            setting("0,1,1"),
            ("split", "non-negative parts with a positive training part")
        );
        assert_eq!(Split::parse("80,10,10").unwrap(), Split::PAPER);
    }
}
