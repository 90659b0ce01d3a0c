//! `exohal classify`: every image of a folder through a classifier plugin.

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

#[derive(Args)]
pub struct ClassifyArgs {
    /// The classifier plugin (`exohal plugins list` names them).
    #[arg(long)]
    classifier: String,
    /// A parameter of the classifier, KEY=VALUE (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// The folder of JPEG or PNG images.
    #[arg(long)]
    images: PathBuf,
    /// A CSV index of `filename,category` rows labelling the images.
    #[arg(long)]
    index: Option<PathBuf>,
    /// The classifier's input size, pixels (images are centre-cropped to
    /// its aspect and resized).
    #[arg(long, default_value_t = 400)]
    size: u32,
    /// One JSON document: images, errors, timing, confusion, precision.
    #[arg(long)]
    json: bool,
}

pub fn classify(args: &ClassifyArgs) -> Result<()> {
    let registry = exohal::builtin::registry();
    let doc = exohal_analysis::classify::classify(
        &registry,
        &exohal_analysis::classify::ClassifyOptions {
            plugin: &args.classifier,
            sets: &args.sets,
            images: &args.images,
            index: args.index.as_deref(),
            width: args.size,
            height: args.size,
        },
    )
    .map_err(anyhow::Error::msg)?;
    for e in doc["errors"].as_array().into_iter().flatten() {
        eprintln!(
            "{}: {}",
            e["path"].as_str().unwrap_or(""),
            e["error"].as_str().unwrap_or("")
        );
    }
    if args.json {
        println!("{}", serde_json::to_string(&doc)?);
    } else {
        println!("{}", exohal_analysis::classify::classify_text(&doc));
    }
    Ok(())
}
