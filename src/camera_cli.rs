//! `exohal camera list`, `exohal camera probe` and `exohal classify`.

use exohal_c920::caps::{Capabilities, FourCc, Request};
use exohal_c920::device::{V4l2Camera, V4l2Config};
use exohal_core::{Camera, Classification, DeviceError, Frame, PixelFormat, Terrain};
use exohal_frames::images::{ImageSet, load_fitted};
use exohal_frames::resize::Fitter;
use exohal_hal::{BuildContext, DeviceKind, Registry, RunClock, SharedResources};
use serde_json::{Value, json};
use std::path::Path;
use std::time::{Duration, Instant};

/// A readable summary of what a camera offers: one line per format, its
/// sizes with their top rate.
pub fn describe(caps: &Capabilities) -> Vec<String> {
    caps.formats()
        .into_iter()
        .map(|f| {
            let sizes: Vec<String> = caps
                .modes
                .iter()
                .filter(|m| m.fourcc == f)
                .map(|m| {
                    let top = m.fps.iter().copied().fold(0.0, f64::max);
                    format!("{}x{}@{top}", m.width, m.height)
                })
                .collect();
            format!("{f}: {}", sizes.join(" "))
        })
        .collect()
}

/// `exohal camera list` as text (or JSON): every V4L2 capture device, or a
/// plain sentence when there are none.
pub fn list(json_out: bool) -> String {
    let devices = exohal_c920::device::list_devices();
    if json_out {
        let list: Vec<Value> = devices
            .iter()
            .map(|(path, card, caps)| match caps {
                Ok(c) => json!({
                    "device": path, "card": card,
                    "modes": c.modes.iter().map(|m| json!({
                        "format": m.fourcc.to_string(), "width": m.width, "height": m.height, "fps": m.fps,
                    })).collect::<Vec<_>>(),
                }),
                Err(e) => json!({"device": path, "card": card, "error": e.to_string()}),
            })
            .collect();
        return serde_json::to_string(&json!({ "devices": list })).unwrap_or_default();
    }
    if devices.is_empty() {
        return "no V4L2 capture devices (no /dev/video* that can capture): plug the camera in, or check `ls /dev/v4l/by-id/` and the user's video group".into();
    }
    let mut out = Vec::new();
    for (path, card, caps) in devices {
        out.push(format!("{path}: {card}"));
        match caps {
            Ok(c) => out.extend(describe(&c).into_iter().map(|l| format!("  {l}"))),
            Err(e) => out.push(format!("  cannot enumerate: {e}")),
        }
    }
    out.join("\n")
}

/// What `exohal camera probe` measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ProbeReport {
    /// The device.
    pub device: String,
    /// The driver's name for it.
    pub card: String,
    /// The format set (`MJPG`).
    pub format: String,
    /// Capture size.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// The rate the driver set, fps.
    pub fps_set: f64,
    /// The rate measured over the probe, fps.
    pub fps_measured: f64,
    /// Frames decoded, and frames that did not decode.
    pub frames: u64,
    /// Frames that did not decode.
    pub bad_frames: u64,
}

/// Opens `device` asking for `request`, streams for `seconds` and measures.
pub fn probe(device: &str, request: Request, seconds: f64) -> Result<ProbeReport, DeviceError> {
    let config = V4l2Config {
        device: device.to_string(),
        request,
        buffers: 4,
        controls: Vec::new(),
        stall_timeout: Duration::from_millis(2000),
        output_width: 400,
        output_height: 400,
    };
    let mut camera = V4l2Camera::new(config, RunClock::new());
    camera.start()?;
    let started = Instant::now();
    let mut first: Option<u64> = None;
    let mut last = 0u64;
    let mut frames = 0u64;
    let result = (|| {
        while started.elapsed().as_secs_f64() < seconds {
            if let Some(frame) = camera.read()? {
                first.get_or_insert(frame.t_ns);
                last = frame.t_ns;
                frames += 1;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok::<(), DeviceError>(())
    })();
    let (_, bad) = camera.counts();
    let negotiated = camera.negotiated().cloned();
    camera.stop()?;
    result?;
    let n = negotiated
        .ok_or_else(|| DeviceError::new(exohal_core::ErrorKind::Other, "not negotiated"))?;
    let span = first.map_or(0.0, |f| (last - f) as f64 * 1e-9);
    Ok(ProbeReport {
        device: device.to_string(),
        card: n.card,
        format: n.choice.fourcc.to_string(),
        width: n.choice.width,
        height: n.choice.height,
        fps_set: n.choice.fps,
        fps_measured: if span > 0.0 {
            (frames - 1) as f64 / span
        } else {
            0.0
        },
        frames,
        bad_frames: bad,
    })
}

/// A request from the CLI's format name.
pub fn request(format: &str, width: u32, height: u32, fps: f64) -> Result<Request, String> {
    let fourcc = FourCc::from_name(format)
        .ok_or_else(|| format!("--format {format:?}: expected mjpg or yuyv"))?;
    Ok(Request {
        fourcc,
        width,
        height,
        fps,
    })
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
pub fn classify(registry: &Registry, o: &ClassifyOptions<'_>) -> Result<Value, String> {
    let plugin = registry
        .resolve(o.plugin)
        .map_err(|e| format!("--classifier {:?}: {e}", o.plugin))?;
    if !plugin.info().kinds.contains(&DeviceKind::Classifier) {
        return Err(format!(
            "--classifier {:?}: plugin {:?} provides no classifier; classifiers: {}",
            o.plugin,
            plugin.info().name,
            registry.names_for(DeviceKind::Classifier).join(", ")
        ));
    }
    let mut params = toml::Table::new();
    // The keys are the classifier's own; `classifier.KEY`, as a profile's
    // `--set` names them, is taken too.
    let sets: Vec<String> = o
        .sets
        .iter()
        .map(|s| s.strip_prefix("classifier.").unwrap_or(s).to_string())
        .collect();
    exohal_hal::profile::apply_overrides(&mut params, &sets).map_err(|e| e.to_string())?;
    plugin
        .validate(DeviceKind::Classifier, &params)
        .map_err(|m| format!("--set for {}: {m}", o.plugin))?;
    let set = ImageSet::open(o.images, o.index).map_err(|e| e.to_string())?;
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
    let mut classifier = plugin
        .classifier(&params, &ctx)
        .map_err(|e| e.to_string())?;
    classifier.start().map_err(|e| e.to_string())?;
    let engine = classifier.engine();
    let mut fitter = Fitter::new();
    let mut images = Vec::new();
    let mut errors = Vec::new();
    let mut confusion = [[0u64; Terrain::COUNT]; Terrain::COUNT];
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
                    confusion[t.index()][c.terrain.index()] += 1;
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
        let mut precision = serde_json::Map::new();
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
            let predicted: u64 = (0..Terrain::COUNT).map(|r| confusion[r][t.index()]).sum();
            let value = if predicted == 0 {
                Value::Null
            } else {
                json!(confusion[t.index()][t.index()] as f64 / predicted as f64)
            };
            precision.insert(t.abbreviation().into(), value);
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
        out.push("confusion (rows truth, columns predicted; IS LG DS):".into());
        for t in ["IS", "LG", "DS"] {
            let row = &counts[t];
            out.push(format!(
                "  {t}  {:>5} {:>5} {:>5}",
                row["IS"], row["LG"], row["DS"]
            ));
        }
        let p = |t: &str| {
            doc["precision"][t]
                .as_f64()
                .map_or("-".to_string(), |v| format!("{:.1} %", v * 100.0))
        };
        out.push(format!(
            "precision: IS {}, LG {}, DS {}",
            p("IS"),
            p("LG"),
            p("DS")
        ));
    }
    out.join("\n")
}
