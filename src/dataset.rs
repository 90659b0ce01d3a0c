//! `exohal dataset synth`: labelled pictures from the sim camera's renderer
//! (`exohal_sim::synth`), written as a folder per class (`IS/`, `LG/`,
//! `DS/`) of PNG files, the layout `exohal classify` and `exohal train`
//! read.

use exohal_core::Terrain;
use exohal_sim::synth::{SynthConfig, sample};
use std::path::Path;

/// Writes `per_class` pictures of each class into `out`, on `threads`
/// threads; `progress` is told each picture written. A non-empty `out` is
/// refused (nothing is overwritten).
pub fn synth(
    out: &Path,
    per_class: u64,
    config: &SynthConfig,
    threads: usize,
    progress: &(dyn Fn() + Sync),
) -> Result<(), String> {
    if out.is_dir()
        && std::fs::read_dir(out)
            .map_err(|e| format!("{}: {e}", out.display()))?
            .next()
            .is_some()
    {
        return Err(format!(
            "{}: not empty; name a new folder (nothing is overwritten)",
            out.display()
        ));
    }
    for t in Terrain::ALL {
        std::fs::create_dir_all(out.join(t.abbreviation()))
            .map_err(|e| format!("{}: {e}", out.join(t.abbreviation()).display()))?;
    }
    let jobs: Vec<(Terrain, u64)> = Terrain::ALL
        .iter()
        .flat_map(|t| (0..per_class).map(move |i| (*t, i)))
        .collect();
    let threads = threads.max(1);
    let failure = std::sync::Mutex::new(None::<String>);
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

fn write_png(path: &Path, size: u32, rgb: &[u8]) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let file = std::fs::File::create(path).map_err(|e| err(&e))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), size, size);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(|e| err(&e))?;
    writer.write_image_data(rgb).map_err(|e| err(&e))?;
    writer.finish().map_err(|e| err(&e))
}
