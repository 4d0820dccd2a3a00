//! Errors of the coarse-graining, each naming the file or parameter at fault.

use std::path::PathBuf;

/// Everything that stops a coarse-graining run.
#[derive(Debug, thiserror::Error)]
pub enum CgError {
    /// The trajectory file could not be opened or decoded (the error names the file).
    #[error(transparent)]
    Format(#[from] chute_formats::FormatError),
    /// The input is readable but unusable (empty time window, inconsistent runs...).
    #[error("{source_name}: {message}")]
    Input {
        /// The file (or files) at fault.
        source_name: String,
        /// What is wrong and what to do.
        message: String,
    },
    /// A parameter is out of range.
    #[error("parameter {name} = {value}: {message}")]
    Parameter {
        /// The option's name.
        name: &'static str,
        /// The value given.
        value: String,
        /// Why it is refused.
        message: String,
    },
    /// Writing an output failed.
    #[error("writing {path}: {message}")]
    Output {
        /// The output file.
        path: PathBuf,
        /// The underlying error.
        message: String,
    },
}

impl CgError {
    /// An [`CgError::Input`] for the named source.
    pub fn input(source_name: impl Into<String>, message: impl Into<String>) -> CgError {
        CgError::Input {
            source_name: source_name.into(),
            message: message.into(),
        }
    }

    /// A [`CgError::Parameter`] error.
    pub fn parameter(
        name: &'static str,
        value: impl std::fmt::Display,
        message: impl Into<String>,
    ) -> CgError {
        CgError::Parameter {
            name,
            value: value.to_string(),
            message: message.into(),
        }
    }

    /// A [`CgError::Output`] error.
    pub fn output(path: impl Into<PathBuf>, message: impl std::fmt::Display) -> CgError {
        CgError::Output {
            path: path.into(),
            message: message.to_string(),
        }
    }
}
