//! The one error type of the encoder crate: frame sources, calibration, analysis and
//! the encode session all report through it (one line each, meant for users).

use std::io;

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
    #[error("{0}")]
    Io(#[from] io::Error),

    // Frame sources.
    #[error("y4m: {0}")]
    Y4m(String),
    #[error(
        "cannot tell the frame size of raw input {name}: pass --size WxH (e.g. --size 176x144) \
         or put qcif, cif or WxH in the file name"
    )]
    NoSize { name: String },
    #[error(
        "raw input {name} is {len} bytes, not a whole number of {width}x{height} 4:2:0 frames \
         ({frame} bytes each): check --size"
    )]
    PartialFile {
        name: String,
        len: u64,
        width: usize,
        height: usize,
        frame: usize,
    },
    #[error("raw input ends inside frame {index}: {got} of {frame} bytes ({width}x{height} 4:2:0); check --size")]
    PartialFrame {
        index: u64,
        got: usize,
        frame: usize,
        width: usize,
        height: usize,
    },
    #[error("unknown input format {name}: expected a .y4m or raw 4:2:0 .yuv file (raw input needs --size WxH)")]
    UnknownFormat { name: String },
    #[error("bad frame size {0}: expected WxH with 2 <= W, H <= 16384, e.g. 176x144, qcif or cif")]
    BadSize(String),
    #[error("bad frame rate {0}: expected a positive number such as 30, 29.97 or 30000/1001")]
    BadRate(String),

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

    // Encode session.
    #[error("stream: {0}")]
    Protocol(#[from] facecodec_protocol::ProtocolError),
    #[error("frame {index} is {got_w}x{got_h}, the stream is {w}x{h}")]
    StreamFrameSize {
        index: u64,
        got_w: usize,
        got_h: usize,
        w: usize,
        h: usize,
    },
    #[error("bad settings: {0}")]
    Settings(String),
}
