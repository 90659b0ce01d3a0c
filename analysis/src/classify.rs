//! A classifier plugin over a folder of pictures (`exohal classify`): each
//! picture's answer, and with labels the confusion matrix and per-class
//! precision (Eq. 11).

use exohal_core::confusion::{self, ConfusionCounts};
use exohal_core::{Classification, Frame, PixelFormat, Terrain};
use exohal_frames::images::{ImageSet, load_fitted};
use exohal_frames::resize::Fitter;
use exohal_hal::{BuildContext, DeviceKind, Registry, RunClock, SharedResources};
use serde_json::{Value, json};
use std::path::Path;

/// Why a folder could not be classified.
#[derive(Debug, thiserror::Error)]
pub enum ClassifyError {
    /// The classifier plugin is not built in and no library loads.
    #[error("--classifier {plugin:?}: {source}")]
    Plugin {
        /// As named.
        plugin: String,
        /// Why it did not load.
        source: exohal_hal::plugin::dynamic::LoadError,
    },
    /// The plugin provides no classifier.
    #[error(
        "--classifier {plugin:?}: plugin {name:?} provides no classifier; classifiers: {classifiers}"
    )]
    NotAClassifier {
        /// As named.
        plugin: String,
        /// The plugin's own name.
        name: String,
        /// The classifiers there are, comma-separated.
        classifiers: String,
    },
    /// A `--set` that does not read.
    #[error(transparent)]
    Override(#[from] exohal_hal::profile::OverrideError),
    /// A parameter the classifier refuses.
    #[error("--set for {plugin}: {source}")]
    Param {
        /// The plugin.
        plugin: String,
        /// What it refused.
        source: exohal_hal::ParamError,
    },
    /// The folder or its index does not read.
    #[error(transparent)]
    Images(#[from] exohal_frames::images::ImageError),
    /// The classifier did not build or start.
    #[error(transparent)]
    Device(#[from] exohal_core::DeviceError),
}

/// What `exohal classify` is asked.
pub struct ClassifyOptions<'a> {
    /// The classifier plugin.
    pub plugin: &'a str,
    /// Its parameters, `key=value`.
    pub sets: &'a [String],
    /// The folder.
    pub images: &'a Path,
    /// A CSV index, if the folder is labelled by one.
    pub index: Option<&'a Path>,
    /// The classifier's input size, pixels.
    pub width: u32,
    /// Height.
    pub height: u32,
}

/// Every image through the classifier; the JSON document of `--json`
/// (`images`, `errors`, `timing` (images classified, seconds from the
/// first decode to the last answer, ms per image), and, when labelled,
/// `confusion` and `precision`).
pub fn classify(registry: &Registry, o: &ClassifyOptions<'_>) -> Result<Value, ClassifyError> {
    let plugin = registry
        .resolve(o.plugin)
        .map_err(|source| ClassifyError::Plugin {
            plugin: o.plugin.to_string(),
            source,
        })?;
    if !plugin.info().kinds.contains(&DeviceKind::Classifier) {
        return Err(ClassifyError::NotAClassifier {
            plugin: o.plugin.to_string(),
            name: plugin.info().name.to_string(),
            classifiers: registry.names_for(DeviceKind::Classifier).join(", "),
        });
    }
    let mut params = toml::Table::new();
    // The keys are the classifier's own; `classifier.KEY`, as a profile's
    // `--set` names them, is taken too.
    let sets: Vec<String> = o
        .sets
        .iter()
        .map(|s| s.strip_prefix("classifier.").unwrap_or(s).to_string())
        .collect();
    exohal_hal::profile::apply_overrides(&mut params, &sets)?;
    plugin
        .validate(DeviceKind::Classifier, &params)
        .map_err(|source| ClassifyError::Param {
            plugin: o.plugin.to_string(),
            source,
        })?;
    let set = ImageSet::open(o.images, o.index)?;
    let ctx = BuildContext {
        section: "classifier".into(),
        leg: None,
        seed: 0,
        world: None,
        pixels_needed: true,
        clock: RunClock::new(),
        body: None,
        shared: SharedResources::default(),
        faults: Vec::new(),
    };
    let mut classifier = plugin.classifier(&params, &ctx)?;
    classifier.start()?;
    let engine = classifier.engine();
    let mut fitter = Fitter::new();
    let mut images = Vec::new();
    let mut errors = Vec::new();
    let mut confusion = ConfusionCounts::default();
    // Decoding, fitting and classifying, the model already loaded.
    let started = std::time::Instant::now();
    for (i, item) in set.items.iter().enumerate() {
        let path = item.path.display().to_string();
        let frame = match load_fitted(&item.path, &mut fitter, o.width, o.height) {
            Ok(data) => Frame {
                t_ns: i as u64 * 33_333_333,
                width: o.width,
                height: o.height,
                format: PixelFormat::Rgb8,
                data,
                truth: item.truth,
                truth_changes: None,
            },
            Err(why) => {
                errors.push(json!({"path": path, "error": why.to_string()}));
                continue;
            }
        };
        match classifier.classify(&frame) {
            Ok(c) => {
                if let Some(t) = item.truth {
                    confusion::count(&mut confusion, t, c.terrain);
                }
                images.push(image_json(&path, &c, item.truth));
            }
            Err(e) => errors.push(json!({"path": path, "error": e.to_string()})),
        }
    }
    let seconds = started.elapsed().as_secs_f64();
    let _ = classifier.stop();
    let done = images.len();
    let mut doc = json!({
        "engine": engine,
        "images": images,
        "errors": errors,
        "timing": {
            "images": done,
            "seconds": seconds,
            "ms_per_image": if done > 0 { seconds * 1e3 / done as f64 } else { 0.0 },
        },
    });
    if set.labelled() {
        let names = Terrain::ALL.map(|t| t.abbreviation());
        let mut matrix = serde_json::Map::new();
        let precision: serde_json::Map<String, Value> = Terrain::ALL
            .iter()
            .zip(confusion::precision(&confusion))
            .map(|(t, p)| (t.abbreviation().to_string(), json!(p)))
            .collect();
        for t in Terrain::ALL {
            let row: serde_json::Map<String, Value> = Terrain::ALL
                .iter()
                .map(|p| {
                    (
                        p.abbreviation().to_string(),
                        json!(confusion[t.index()][p.index()]),
                    )
                })
                .collect();
            matrix.insert(t.abbreviation().into(), Value::Object(row));
        }
        doc["confusion"] =
            json!({"rows": "truth", "columns": "predicted", "classes": names, "counts": matrix});
        doc["precision"] = Value::Object(precision);
    }
    Ok(doc)
}

fn image_json(path: &str, c: &Classification, truth: Option<Terrain>) -> Value {
    let probabilities: serde_json::Map<String, Value> = Terrain::ALL
        .iter()
        .map(|t| {
            (
                t.abbreviation().to_string(),
                json!(c.probabilities[t.index()]),
            )
        })
        .collect();
    let mut v = json!({
        "path": path,
        "class": c.terrain.abbreviation(),
        "confidence": c.confidence,
        "probabilities": probabilities,
    });
    if let Some(t) = truth {
        v["truth"] = json!(t.abbreviation());
    }
    v
}

/// The classify document as text: a line per image, the errors, the
/// confusion matrix and per-class precision.
pub fn classify_text(doc: &Value) -> String {
    let mut out = Vec::new();
    for image in doc["images"].as_array().into_iter().flatten() {
        let truth = image["truth"]
            .as_str()
            .map_or(String::new(), |t| format!("  (truth {t})"));
        out.push(format!(
            "{}  {}  {:.3}{truth}",
            image["path"].as_str().unwrap_or(""),
            image["class"].as_str().unwrap_or(""),
            image["confidence"].as_f64().unwrap_or(0.0)
        ));
    }
    if let Some(engine) = doc["engine"].as_object() {
        let isa = engine["isa"]
            .as_str()
            .map_or(String::new(), |isa| format!(" ({isa})"));
        out.push(format!(
            "engine: {}{isa}",
            engine["name"].as_str().unwrap_or("")
        ));
    }
    if let Some(counts) = doc["confusion"]["counts"].as_object() {
        let counts: ConfusionCounts = Terrain::ALL.map(|t| {
            Terrain::ALL.map(|p| {
                counts[t.abbreviation()][p.abbreviation()]
                    .as_u64()
                    .unwrap_or(0)
            })
        });
        let mut matrix = String::new();
        confusion::render(&mut matrix, &counts, "predicted", "  ");
        out.extend(matrix.lines().map(str::to_string));
        let p = |t: &str| exohal_hal::run::report::percent(doc["precision"][t].as_f64());
        out.push(format!(
            "precision: IS {}, LG {}, DS {}",
            p("IS"),
            p("LG"),
            p("DS")
        ));
    }
    out.join("\n")
}
