//! `exohal dataset`: training data for terrain classifiers.

use anyhow::Result;
use clap::Subcommand;
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum DatasetCommand {
    /// Renders labelled pictures with the sim camera's renderer into a
    /// folder per class (OUT/IS, OUT/LG, OUT/DS): stair geometry, camera
    /// height, pitch and field of view, walkway, textures, lighting,
    /// exposure, blur and noise vary; the classes share textures, palettes
    /// and lighting, so only geometry tells them apart.
    Synth {
        /// A new (or empty) folder.
        #[arg(long)]
        out: PathBuf,
        /// Pictures per class.
        #[arg(long)]
        per_class: u64,
        /// Seed of every picture.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Picture size, pixels (square).
        #[arg(long, default_value_t = 400)]
        size: u32,
    },
}

pub fn dataset(command: &DatasetCommand) -> Result<()> {
    let DatasetCommand::Synth {
        out,
        per_class,
        seed,
        size,
    } = command;
    if !(16..=2048).contains(size) {
        anyhow::bail!("--size: expected 16 to 2048 pixels, got {size}");
    }
    let config = exohal_sim::synth::SynthConfig {
        size: *size,
        seed: *seed,
        ..Default::default()
    };
    let bar = indicatif::ProgressBar::new(per_class * 3);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    exohal_sim::synth::write_dataset(out, *per_class, &config, threads, &|| bar.inc(1))
        .map_err(anyhow::Error::msg)?;
    bar.finish_and_clear();
    println!(
        "{}: {per_class} pictures of each of IS, LG, DS, {size}x{size}, seed {seed}",
        out.display()
    );
    Ok(())
}
