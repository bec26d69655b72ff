//! The one error type of the `facecodec-facemesh` crate.

/// Everything that can go wrong when loading or running the two networks.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FaceMeshError {
    /// The embedded ONNX file could not be loaded or optimised by tract.
    #[error("loading the {model} model: {message}")]
    Model {
        model: &'static str,
        message: String,
    },
    /// tract failed while running a network, or it returned tensors of unexpected shape.
    #[error("running the {model} model: {message}")]
    Inference {
        model: &'static str,
        message: String,
    },
    /// A frame whose planes do not form a valid 4:2:0 frame.
    #[error("frame: {0}")]
    Frame(String),
    /// A landmark list that is not the 468 points of the mesh.
    #[error("expected {expected} landmarks, got {got}")]
    Landmarks { expected: usize, got: usize },
}

pub type Result<T> = std::result::Result<T, FaceMeshError>;
