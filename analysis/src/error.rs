//! Why a recording, a study or its outputs could not be analysed: each
//! names the file (and the line or the key).

use exohal_hal::record::reader::ReadError;
use std::path::PathBuf;

/// Why an evaluation, a study, a table or a counterfactual failed.
#[derive(Debug, thiserror::Error)]
pub enum AnalysisError {
    /// The recording cannot be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// A file or folder that could not be read or written.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The system's reason.
        #[source]
        source: std::io::Error,
    },
    /// A recording with no tick in it.
    #[error("no /tick messages: not a recording of exohal run")]
    NoTicks,
    /// A recording without the profile it was run with.
    #[error("no exohal.profile metadata: not recorded by exohal run")]
    NoProfile,
    /// The profile the recording holds does not read.
    #[error("the recorded profile: {0}")]
    RecordedProfile(String),
    /// A gas-analyser CSV that does not read.
    #[error("{origin}{}: {why}", .line.map(|l| format!(":{l}")).unwrap_or_default())]
    Metabolic {
        /// The file.
        origin: String,
        /// The line, from 1, where one is to blame.
        line: Option<usize>,
        /// What is wrong.
        why: String,
    },
    /// A standing-rest window with no gas-analyser sample in it.
    #[error("--rest {from}:{to}: no gas-analyser sample in the standing-rest window")]
    NoRest {
        /// Its start, s.
        from: f64,
        /// Its end, s.
        to: f64,
    },
    /// A path that is not UTF-8, which a profile cannot hold.
    #[error("{}: the path is not valid UTF-8", .0.display())]
    Path(PathBuf),
    /// A table that could not be written.
    #[error("{}: {why}", .path.display())]
    Table {
        /// The Parquet file.
        path: PathBuf,
        /// arrow's or parquet's reason.
        why: String,
    },
    /// A study's input that cannot be evaluated (an empty folder).
    #[error("{name}: {why}")]
    Input {
        /// How the study names it.
        name: String,
        /// Why.
        why: String,
    },
    /// A study's input whose worker never answered.
    #[error("not evaluated")]
    NotEvaluated,
    /// The counterfactual profile does not resolve.
    #[error(transparent)]
    Profile(#[from] exohal_hal::profile::ProfileError),
    /// The counterfactual re-run failed.
    #[error(transparent)]
    Run(#[from] exohal_hal::RunFailure),
    /// Any of these, in a file.
    #[error("{}: {source}", .path.display())]
    InFile {
        /// The file.
        path: PathBuf,
        /// What went wrong in it.
        #[source]
        source: Box<AnalysisError>,
    },
}

impl AnalysisError {
    /// The same error, said of `path` (a recording's errors that do not
    /// name their file already).
    pub fn in_file(self, path: impl Into<PathBuf>) -> Self {
        match self {
            // A read error names its file.
            Self::Read(_) | Self::Io { .. } | Self::InFile { .. } => self,
            other => Self::InFile {
                path: path.into(),
                source: Box::new(other),
            },
        }
    }
}
