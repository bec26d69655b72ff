//! The one error type of the `candide` crate.

/// Everything that can go wrong when reading a model or using it with bad arguments.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum CandideError {
    /// A `.wfm` file that does not follow the format (line numbers are 1-based).
    #[error("line {line}: {message}")]
    Malformed { line: usize, message: String },
    /// A `.wfm` file that ends before a section it announced is complete.
    #[error("unexpected end of file after line {line}: {message}")]
    UnexpectedEnd { line: usize, message: String },
    /// A count or size beyond what any sane model or frame needs (hostile input).
    #[error("line {line}: {what} = {value} exceeds the limit {limit}")]
    Limit {
        line: usize,
        what: &'static str,
        value: u64,
        limit: u64,
    },
    /// A parameter vector whose length does not match the model.
    #[error("{what}: expected {expected} values, got {got}")]
    Dimension {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// A frame or buffer whose size does not match what the operation needs.
    #[error("frame size mismatch: {0}")]
    FrameSize(String),
}

pub type Result<T> = std::result::Result<T, CandideError>;
