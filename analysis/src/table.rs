//! `exohal eval --table DIR`: tidy Parquet tables of a study, one row per
//! scored step (`steps.parquet`) and one per recording (`runs.parquet`),
//! for pandas, Polars, DuckDB or Spark. Column names and units are in
//! docs/recording.md ("Tables for a lab's analysis"); classes are the strings `IS`,
//! `LG`, `DS`; `file` is the path as the command line gave it (a file
//! found in a folder: the folder joined with its path inside).

use crate::error::AnalysisError;
use crate::eval::{Evaluation, StepRow};
use arrow_array::builder::{BooleanBuilder, Float64Builder, StringBuilder, UInt64Builder};
use arrow_array::{ArrayRef, RecordBatch};
use arrow_schema::{DataType, Field, Schema};
use exohal_core::Terrain;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One evaluated recording, as the tables see it.
pub struct EvaluatedFile<'a> {
    /// The path as given on the command line.
    pub file: &'a str,
    /// The recorded profile's origin (`builtin:sim`, a path), if recorded.
    pub profile: Option<&'a str>,
    /// Its run mode (`vision-on`, ...), if recorded.
    pub mode: Option<&'a str>,
    /// Its seed, if recorded.
    pub seed: Option<u64>,
    /// The analysis.
    pub evaluation: &'a Evaluation,
    /// Its scored steps.
    pub steps: &'a [StepRow],
}

/// The four changes of terrain the paper reports, as column name parts.
const CHANGES: [(&str, &str); 4] = [("LG", "IS"), ("IS", "LG"), ("LG", "DS"), ("DS", "LG")];

/// Column builders of one table, in schema order.
enum Column {
    Text(StringBuilder),
    Float(Float64Builder),
    Count(UInt64Builder),
    Flag(BooleanBuilder),
}

impl Column {
    fn finish(&mut self) -> ArrayRef {
        match self {
            Column::Text(b) => Arc::new(b.finish()),
            Column::Float(b) => Arc::new(b.finish()),
            Column::Count(b) => Arc::new(b.finish()),
            Column::Flag(b) => Arc::new(b.finish()),
        }
    }
}

/// A table being filled: a schema and one builder per column.
struct Table {
    fields: Vec<Field>,
    columns: Vec<Column>,
}

impl Table {
    fn new(columns: &[(&str, DataType, bool)]) -> Self {
        Self {
            fields: columns
                .iter()
                .map(|(name, kind, nullable)| Field::new(*name, kind.clone(), *nullable))
                .collect(),
            columns: columns
                .iter()
                .map(|(_, kind, _)| match kind {
                    DataType::Utf8 => Column::Text(StringBuilder::new()),
                    DataType::UInt64 => Column::Count(UInt64Builder::new()),
                    DataType::Boolean => Column::Flag(BooleanBuilder::new()),
                    _ => Column::Float(Float64Builder::new()),
                })
                .collect(),
        }
    }

    fn text(&mut self, i: usize, value: Option<&str>) {
        if let Column::Text(b) = &mut self.columns[i] {
            b.append_option(value);
        }
    }

    fn float(&mut self, i: usize, value: Option<f64>) {
        if let Column::Float(b) = &mut self.columns[i] {
            b.append_option(value.filter(|v| v.is_finite()));
        }
    }

    fn count(&mut self, i: usize, value: Option<u64>) {
        if let Column::Count(b) = &mut self.columns[i] {
            b.append_option(value);
        }
    }

    fn flag(&mut self, i: usize, value: bool) {
        if let Column::Flag(b) = &mut self.columns[i] {
            b.append_value(value);
        }
    }

    /// Writes the table to `path` as Parquet (zstd).
    fn write(mut self, path: &Path) -> Result<(), AnalysisError> {
        let table = |e: &dyn std::fmt::Display| AnalysisError::Table {
            path: path.to_path_buf(),
            why: e.to_string(),
        };
        let schema = Arc::new(Schema::new(self.fields.clone()));
        let arrays: Vec<ArrayRef> = self.columns.iter_mut().map(Column::finish).collect();
        let batch = RecordBatch::try_new(schema.clone(), arrays).map_err(|e| table(&e))?;
        let file = std::fs::File::create(path).map_err(|source| AnalysisError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let properties = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::default()))
            .set_created_by(format!("exohal {}", env!("CARGO_PKG_VERSION")))
            .build();
        let mut writer =
            ArrowWriter::try_new(file, schema, Some(properties)).map_err(|e| table(&e))?;
        writer
            .write(&batch)
            .and_then(|_| writer.close().map(drop))
            .map_err(|e| table(&e))
    }
}

fn class(t: Terrain) -> &'static str {
    t.abbreviation()
}

/// Writes `dir/steps.parquet` and `dir/runs.parquet` (the folder is
/// created if needed); returns their paths.
pub fn write_tables(
    dir: &Path,
    files: &[EvaluatedFile<'_>],
) -> Result<Vec<PathBuf>, AnalysisError> {
    std::fs::create_dir_all(dir).map_err(|source| AnalysisError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let steps_path = dir.join("steps.parquet");
    let runs_path = dir.join("runs.parquet");

    use DataType::{Boolean, Float64, UInt64, Utf8};
    let mut steps = Table::new(&[
        ("file", Utf8, false),
        ("leg", Utf8, false),
        ("step", UInt64, false),
        ("t_start_s", Float64, false),
        ("t_end_s", Float64, false),
        ("truth", Utf8, false),
        ("decided", Utf8, false),
        ("correct", Boolean, false),
        ("gain_rad", Float64, true),
        ("vote_IS", Float64, true),
        ("vote_LG", Float64, true),
        ("vote_DS", Float64, true),
        ("fallback_start", Boolean, false),
        ("stride_s", Float64, true),
        ("cadence_steps_per_min", Float64, true),
        ("peak_swing_velocity_rad_s", Float64, true),
        ("sparc", Float64, true),
    ]);
    for f in files {
        for row in f.steps {
            steps.text(0, Some(f.file));
            steps.text(1, Some(row.leg));
            steps.count(2, Some(row.step));
            steps.float(3, Some(row.t_start_s));
            steps.float(4, Some(row.t_end_s));
            steps.text(5, Some(class(row.truth)));
            steps.text(6, Some(class(row.decided)));
            steps.flag(7, row.truth == row.decided);
            steps.float(8, Some(row.gain_rad));
            for k in 0..3 {
                steps.float(9 + k, Some(row.vote_sums[k]));
            }
            steps.flag(12, row.fallback_start);
            steps.float(13, row.stride_s);
            steps.float(14, row.cadence_steps_per_min);
            steps.float(15, row.peak_swing_velocity_rad_s);
            steps.float(16, row.sparc);
        }
    }

    let mut columns: Vec<(String, DataType, bool)> = vec![
        ("file".into(), Utf8, false),
        ("profile".into(), Utf8, true),
        ("mode".into(), Utf8, true),
        ("seed".into(), UInt64, true),
        ("duration_s".into(), Float64, false),
        ("ticks".into(), UInt64, false),
        ("steps".into(), UInt64, false),
        ("steps_left".into(), UInt64, false),
        ("steps_right".into(), UInt64, false),
    ];
    for c in ["IS", "LG", "DS"] {
        columns.push((format!("precision_{c}"), Float64, true));
    }
    for c in ["IS", "LG", "DS"] {
        columns.push((format!("frame_precision_{c}"), Float64, true));
    }
    for (from, to) in CHANGES {
        columns.push((format!("changes_{from}_{to}"), UInt64, false));
        columns.push((format!("before_{from}_{to}"), Float64, true));
        columns.push((format!("after_{from}_{to}"), Float64, true));
    }
    for c in ["IS", "LG", "DS"] {
        for what in [
            "steps",
            "cadence_steps_per_min",
            "peak_swing_velocity_rad_s",
            "sparc",
            "time_s",
            "distance_m",
            "net_metabolic_w",
            "cost_of_transport",
        ] {
            let kind = if what == "steps" { UInt64 } else { Float64 };
            columns.push((format!("{what}_{c}"), kind, what != "steps"));
        }
    }
    columns.push(("truncated".into(), Utf8, true));
    let named: Vec<(&str, DataType, bool)> = columns
        .iter()
        .map(|(n, k, null)| (n.as_str(), k.clone(), *null))
        .collect();
    let mut runs = Table::new(&named);
    for f in files {
        let e = f.evaluation;
        let d = &e.decisions;
        let mut i = 0;
        let mut next = || {
            i += 1;
            i - 1
        };
        runs.text(next(), Some(f.file));
        runs.text(next(), f.profile);
        runs.text(next(), f.mode);
        runs.count(next(), f.seed);
        runs.float(next(), Some(e.duration_s));
        runs.count(next(), Some(e.ticks));
        runs.count(next(), Some(d.steps["left"] + d.steps["right"]));
        runs.count(next(), Some(d.steps["left"]));
        runs.count(next(), Some(d.steps["right"]));
        for c in ["IS", "LG", "DS"] {
            runs.float(next(), d.step_precision[c]);
        }
        for c in ["IS", "LG", "DS"] {
            runs.float(next(), e.frame_precision[c]);
        }
        for (from, to) in CHANGES {
            let t = d.transition_accuracy.get(&format!("{from}->{to}"));
            runs.count(next(), Some(t.map_or(0, |t| t.count)));
            runs.float(next(), t.map(|t| t.before));
            runs.float(next(), t.map(|t| t.after));
        }
        for c in ["IS", "LG", "DS"] {
            let s = &e.segments[c];
            runs.count(next(), Some(s.steps));
            runs.float(next(), s.cadence_steps_per_min);
            runs.float(next(), s.peak_swing_velocity_rad_s);
            runs.float(next(), s.sparc);
            runs.float(next(), Some(s.time_s));
            runs.float(next(), s.distance_m);
            runs.float(next(), s.net_metabolic_w);
            runs.float(next(), s.cost_of_transport);
        }
        runs.text(next(), e.truncated.as_deref());
    }
    steps.write(&steps_path)?;
    runs.write(&runs_path)?;
    Ok(vec![steps_path, runs_path])
}
