//! `exohal train`'s terminal side: a progress bar per epoch, a line per
//! epoch, the test set's confusion matrix and per-class precision at the
//! end. The training itself is `exohal_candle::train`.

use exohal_candle::train::{EpochRecord, Observer, TrainConfig, TrainReport};
use exohal_core::Terrain;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::Path;

/// Progress on stderr (bars only on a terminal), figures on stdout.
struct Terminal {
    bar: Option<ProgressBar>,
}

impl Observer for Terminal {
    fn epoch_started(&mut self, epoch: usize, epochs: usize, batches: usize) {
        let bar = ProgressBar::new(batches as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "epoch {prefix} [{bar:30}] {pos}/{len} batches {msg} ({elapsed}, {eta} left)",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_prefix(format!("{epoch}/{epochs}"));
        self.bar = Some(bar);
    }

    fn batch_done(&mut self, loss: f64) {
        if let Some(bar) = &self.bar {
            bar.set_message(format!("loss {loss:.3}"));
            bar.inc(1);
        }
    }

    fn epoch_done(&mut self, r: &EpochRecord) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
        let validation = match (r.validation_accuracy, r.validation_loss) {
            (Some(a), Some(l)) => format!("validation loss {l:.3} accuracy {:.1} %", 100.0 * a),
            _ => "no validation set".into(),
        };
        println!(
            "epoch {:>3}  lr {:.0e}  train loss {:.3} accuracy {:.1} %  {validation}  {:.1} s",
            r.epoch,
            r.lr,
            r.train_loss,
            100.0 * r.train_accuracy,
            r.seconds
        );
    }

    fn note(&mut self, text: &str) {
        println!("{text}");
    }
}

/// Trains on the CPU with `config` and prints the report.
pub fn train(
    data: &Path,
    index: Option<&Path>,
    out: &Path,
    checkpoint: &Path,
    resume: bool,
    config: &TrainConfig,
) -> Result<TrainReport, String> {
    println!(
        "ResNet-18 width {}, {}x{} input, batch {}, Adam lr {} x{} every {} epochs, {} epochs, seed {}",
        config.width,
        config.input_size,
        config.input_size,
        config.batch,
        config.adam.lr,
        config.lr_gamma,
        config.lr_step_epochs,
        config.epochs,
        config.seed
    );
    let mut terminal = Terminal { bar: None };
    let device = exohal_candle::train::Device::Cpu;
    let report = exohal_candle::train::train(
        data,
        index,
        out,
        checkpoint,
        resume,
        config,
        &device,
        &mut terminal,
    )
    .map_err(|e| e.to_string())?;
    print!("{}", render(&report));
    Ok(report)
}

/// The end of the report as text.
pub fn render(report: &TrainReport) -> String {
    let mut text = format!(
        "kept epoch {} -> {} (metadata {})\n",
        report.kept_epoch,
        report.model.display(),
        report.metadata.display()
    );
    if report.test_images == 0 {
        text.push_str("no test set (--split gave it no images)\n");
        return text;
    }
    text.push_str(&format!(
        "test set, {} images, through the classifier plugin's path: accuracy {}\n",
        report.test_images,
        pct(report.test_accuracy)
    ));
    text.push_str("confusion (rows: truth, columns: decided)\n        IS     LG     DS\n");
    for t in Terrain::ALL {
        let row = report.test_confusion[t.index()];
        text.push_str(&format!(
            "  {}  {:>5}  {:>5}  {:>5}\n",
            t.abbreviation(),
            row[0],
            row[1],
            row[2]
        ));
    }
    text.push_str(&format!(
        "precision: IS {}, LG {}, DS {}\n",
        pct(report.test_precision["IS"]),
        pct(report.test_precision["LG"]),
        pct(report.test_precision["DS"])
    ));
    text
}

fn pct(v: Option<f64>) -> String {
    v.map_or("n/a".into(), |v| format!("{:.1} %", 100.0 * v))
}
