//! Errors of the data pipeline: every parse error names the file, the line and, where known, the column.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{}: {source}", .file.display())]
    Io {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}:{line}{}: {message}", .file.display(), .column.as_ref().map(|c| format!(" column '{c}'")).unwrap_or_default())]
    Parse {
        file: PathBuf,
        line: usize,
        column: Option<String>,
        message: String,
    },
    #[error("calibration: {0}")]
    Calibration(String),
    #[error("image: {0}")]
    Image(String),
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
}

impl DataError {
    pub fn io(file: &Path, source: std::io::Error) -> Self {
        Self::Io {
            file: file.to_path_buf(),
            source,
        }
    }

    pub fn parse(
        file: &Path,
        line: usize,
        column: Option<&str>,
        message: impl Into<String>,
    ) -> Self {
        Self::Parse {
            file: file.to_path_buf(),
            line,
            column: column.map(str::to_string),
            message: message.into(),
        }
    }
}
