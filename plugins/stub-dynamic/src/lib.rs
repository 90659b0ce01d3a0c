//! # exohal-stub-dynamic
//!
//! The stub classifier of `exohal-stub` ([`ConfusionClassifier`]) as a
//! plugin library, `libexohal_stub_dynamic.so`: the same classifier, the
//! same parameters, the same answers for the same seed and frames as the
//! built-in `stub` with `model = "independent"`, loaded through the C ABI
//! instead of linked in. (The C ABI's frames carry no
//! [`exohal_core::Frame::truth_changes`], which the correlated model
//! reads, so the library has only the independent model.)
//!
//! ```toml
//! [classifier]
//! plugin = { path = "target/release/libexohal_stub_dynamic.so" }
//! ```

use exohal_plugin::{Classifier, Context, DeviceError, ErrorKind, Kind, ParamDecl, Params, Plugin};
use exohal_stub::{ConfusionClassifier, ConfusionConfig, StubModel};

/// `stub`, from a library.
pub struct StubDynamicPlugin;

impl Plugin for StubDynamicPlugin {
    const NAME: &'static str = "stub";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    const SUMMARY: &'static str = "classifier that answers a frame's true terrain through a per-frame confusion matrix (the built-in stub, as a library)";
    const KINDS: &'static [Kind] = &[Kind::Classifier];
    const READS_PIXELS: bool = false;

    fn parameters() -> Vec<ParamDecl> {
        let d = ConfusionConfig::default();
        let matrix: Vec<f64> = d.matrix.iter().flatten().copied().collect();
        vec![
            ParamDecl::floats(
                "matrix",
                &matrix,
                "matrix[truth][predicted], rows IS, LG, DS, each summing to 1",
            )
            .range(0.0, 1.0),
            ParamDecl::float(
                "confidence_correct",
                d.confidence_correct,
                "mean confidence of a correct answer",
            )
            .range(1.0 / 3.0, 1.0),
            ParamDecl::float(
                "confidence_wrong",
                d.confidence_wrong,
                "mean confidence of a wrong answer",
            )
            .range(1.0 / 3.0, 1.0),
            ParamDecl::float(
                "confidence_spread",
                d.confidence_spread,
                "standard deviation of the confidence",
            )
            .range(0.0, 0.5),
            ParamDecl::int("seed", -1, "seed of the answers; -1 takes the run's seed")
                .range(-1.0, 9.2e18),
        ]
    }

    fn classifier(
        params: &Params,
        ctx: &Context,
    ) -> Result<Box<dyn Classifier + Send>, DeviceError> {
        let flat = params.floats("matrix")?;
        if flat.len() != 9 {
            return Err(ctx.config_error(format!(
                "matrix: expected 3 rows of 3 probabilities, got {} numbers",
                flat.len()
            )));
        }
        let mut matrix = [[0.0; 3]; 3];
        for (i, p) in flat.iter().enumerate() {
            matrix[i / 3][i % 3] = *p;
        }
        let seed = params.int("seed")?;
        let config = ConfusionConfig {
            matrix,
            confidence_correct: params.float("confidence_correct")?,
            confidence_wrong: params.float("confidence_wrong")?,
            confidence_spread: params.float("confidence_spread")?,
            seed: u64::try_from(seed).unwrap_or(ctx.seed),
            // The C ABI's frames carry no `truth_changes`, which the
            // correlated model reads: the library is the independent one.
            model: StubModel::Independent,
            correlated: Default::default(),
        };
        let classifier = ConfusionClassifier::new(config).map_err(|e| {
            DeviceError::new(
                ErrorKind::Config,
                format!("[{}]: {}", ctx.section, e.message),
            )
        })?;
        Ok(Box::new(classifier))
    }
}

exohal_plugin::export_plugin!(StubDynamicPlugin);
