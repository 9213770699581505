//! `cabletwin experiment NAME`: the dispatch point. The experiments
//! themselves (scenarios.md: `headline`, `fast`, `robustness`, `compare`,
//! `throughput`) are written by the lead; each is a function from
//! [`ExperimentOptions`] to an [`ExperimentReport`].

use std::path::PathBuf;

use crate::control::Config;

/// Options of `cabletwin experiment`.
#[derive(Debug, Clone)]
pub struct ExperimentOptions {
    /// The robot.
    pub config: Config,
    /// Controller override (`--controller`).
    pub controller: Option<String>,
    /// Where plots and recordings go (`--out`).
    pub out: Option<PathBuf>,
    /// Extra arguments after the name (e.g. `--scenario fast` for `compare`).
    pub args: Vec<String>,
}

/// What an experiment produced.
#[derive(Debug, Clone)]
pub struct ExperimentReport {
    /// The printed table.
    pub table: String,
    /// The `--json` object.
    pub json: serde_json::Value,
}

/// Why an experiment did not run.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// No experiment of that name.
    #[error("unknown experiment `{name}`; known: {}", known.join(", "))]
    Unknown {
        /// The name given.
        name: String,
        /// The names there are.
        known: Vec<&'static str>,
    },
    /// Named in scenarios.md but not written yet.
    #[error("experiment `{0}` is not implemented yet")]
    NotImplemented(String),
    /// The experiment failed.
    #[error("experiment `{name}`: {message}")]
    Failed {
        /// The experiment.
        name: String,
        /// What went wrong.
        message: String,
    },
}

/// The experiments of scenarios.md.
pub const KNOWN: [&str; 5] = ["headline", "fast", "robustness", "compare", "throughput"];

/// Runs experiment `name`.
pub fn run(name: &str, opts: &ExperimentOptions) -> Result<ExperimentReport, ExperimentError> {
    let _ = opts;
    match name {
        // The lead adds one arm per experiment here.
        n if KNOWN.contains(&n) => Err(ExperimentError::NotImplemented(n.to_string())),
        other => Err(ExperimentError::Unknown {
            name: other.to_string(),
            known: KNOWN.to_vec(),
        }),
    }
}
