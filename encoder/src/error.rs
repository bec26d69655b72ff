//! The one error type of the encoder crate.

#[derive(Debug, thiserror::Error)]
pub enum EncoderError {
    #[error("model: {0}")]
    Model(#[from] candide::CandideError),
    #[error("the model has no animation unit {0}")]
    MissingUnit(&'static str),
    #[error("frame is {}x{}, expected {}x{}", got.0, got.1, expected.0, expected.1)]
    FrameSize {
        expected: (usize, usize),
        got: (usize, usize),
    },
}
