//! The one error type of the encoder crate: calibration, analysis and the encoder itself
//! report through it (one sentence each, meant for users).

use std::io;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EncoderError {
    #[error("model: {0}")]
    Model(#[from] candide::CandideError),
    #[error("the model has no animation unit {0}")]
    MissingUnit(&'static str),
    #[error("frame {index} is {}x{}, the stream is {}x{}", got.0, got.1, expected.0, expected.1)]
    FrameSize {
        index: u64,
        got: (usize, usize),
        expected: (usize, usize),
    },
    #[error("{0}")]
    Io(#[from] io::Error),

    // Calibration.
    #[error("face mesh: {0}")]
    FaceMesh(#[from] facecodec_facemesh::FaceMeshError),
    #[error("expected {expected} landmarks, got {got}")]
    Landmarks { expected: usize, got: usize },
    #[error("fit: {0}")]
    Fit(String),
    #[error("calibration file: {0}")]
    Json(#[from] serde_json::Error),
    #[error("calibration was made for model {found}, this is {expected}")]
    ModelMismatch { expected: String, found: String },
    #[error(
        "the calibration was made on {}x{} frames, the input is {}x{}",
        calibrated.0, calibrated.1, input.0, input.1
    )]
    CalibrationSize {
        calibrated: (usize, usize),
        input: (usize, usize),
    },

    // The encoder.
    #[error("stream: {0}")]
    Protocol(#[from] facecodec_protocol::ProtocolError),
    #[error("synthesis: {0}")]
    Synthesis(#[from] facecodec_synthesis::SynthesisError),
    #[error(
        "bit rate {bps} bit/s cannot be met: the encoder holds rates from {min} to {max} bit/s \
         (designed for 300-2000)"
    )]
    Bitrate { bps: f64, min: f64, max: f64 },
    #[error("bad settings: {0}")]
    Settings(String),
    #[error("a frame was sent after the end of the stream (flush)")]
    Finished,
    #[error("no frames in the input")]
    NoFrames,
    #[error("no face found in any of the {frames} frames: the encoder needs a frontal face")]
    NoFace { frames: u64 },
}
