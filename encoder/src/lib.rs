//! # facecodec encoder
//!
//! Sans-IO cores (calibration, motion analysis) over frames, with I/O at the edges.

pub mod analysis;
pub mod calibration;
mod error;
pub mod pipeline;
pub mod quantiser;
pub mod source;

pub use error::EncoderError;
