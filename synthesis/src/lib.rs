//! # facecodec-synthesis: from parameters to pictures, the same on both ends
//!
//! The encoder and the decoder must agree on what a parameter vector means and on the
//! picture it gives (closed-loop texture updates will need the encoder to render exactly
//! what the decoder shows), so both use this crate:
//!
//! - [`parameters`]: the parameter vector of SPEC §4.1 (θh θv θr th tv tr, then the AU
//!   values in the order of the stream's AU set) to and from a [`candide::FaceState`].
//! - [`Synthesizer`]: a state plus the reference texture (with the state it was taken
//!   at) to a 4:2:0 picture, by Candide's planar-textured renderer.
//! - [`Plausibility`]: the bounds of SPEC §5.5 that every rendered state is clamped into,
//!   so that no stream can draw a broken face.

pub mod parameters;
pub mod plausible;
mod synthesizer;

pub use parameters::{coded_state, parameter_vector, state_from_parameters};
pub use plausible::Plausibility;
pub use synthesizer::Synthesizer;

/// The one error type of the synthesis crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SynthesisError {
    #[error("model: {0}")]
    Model(#[from] candide::CandideError),
    #[error(
        "{got} shape values, the model has {expected} shape units: the stream does not fit the model"
    )]
    Shape { got: usize, expected: usize },
    #[error("{0}")]
    Patch(facecodec_protocol::ProtocolError),
    #[error("a texture refinement with no whole texture to refine")]
    NoTexture,
    #[error("texture is {got_width}x{got_height}, the stream is {width}x{height}")]
    TextureSize {
        got_width: usize,
        got_height: usize,
        width: usize,
        height: usize,
    },
}
