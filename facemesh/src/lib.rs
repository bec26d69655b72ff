//! # facecodec-facemesh: face detection and the 468-point face mesh
//!
//! Two Google MediaPipe networks (Apache-2.0, see `models/NOTICE`), converted to ONNX
//! and run by the pure-Rust `tract-onnx`: the BlazeFace short-range detector
//! ([`FaceDetector`]) and FaceMesh v1 ([`FaceMesh`], 468 points with a face flag), tied
//! together by [`FaceTracker`], which runs the detector only when it has no region of
//! interest or the face flag drops. Both models are embedded in the binary.
//!
//! Coordinates: frame pixels with pixel centres at integers (column x, row y), as in
//! `candide`. Frames with non-square pixels are handled by working internally in a
//! "display" space whose x is stretched by the pixel aspect ratio, so the networks see
//! faces with their true proportions.
//!
//! [`face_oval_mask`] is the project's official "face region" (used for face PSNR).

mod detector;
mod error;
mod image;
mod mesh;
mod oval;
pub mod topology;
mod tracker;

pub use detector::{Detection, FaceDetector};
pub use error::{FaceMeshError, Result};
pub use mesh::{FaceMesh, MeshResult, Roi, LANDMARK_COUNT};
pub use oval::{face_oval_mask, face_oval_polygon, FACE_OVAL};
pub use tracker::{FaceTracker, TrackedFace, TrackerOptions};

/// The detector network (BlazeFace short range, 128x128 input), embedded.
pub const DETECTOR_ONNX: &[u8] = include_bytes!("../../models/face_detection_short_range.onnx");
/// The mesh network (FaceMesh v1, 192x192 input, 468 points), embedded.
pub const LANDMARK_ONNX: &[u8] = include_bytes!("../../models/face_landmark.onnx");

/// Loads an embedded ONNX model with a fixed input shape and makes it runnable.
pub(crate) fn load_plan(
    name: &'static str,
    bytes: &[u8],
    input_shape: [usize; 4],
) -> Result<std::sync::Arc<tract_onnx::prelude::TypedSimplePlan>> {
    use tract_onnx::prelude::*;
    let err = |e: TractError| FaceMeshError::Model {
        model: name,
        message: format!("{e:#}"),
    };
    let mut reader = bytes;
    tract_onnx::onnx()
        .model_for_read(&mut reader)
        .map_err(err)?
        .with_input_fact(0, f32::fact(input_shape).into())
        .map_err(err)?
        .into_optimized()
        .map_err(err)?
        .into_runnable()
        .map_err(err)
}

/// Runs a plan on one NCHW f32 input and returns every output flattened.
pub(crate) fn run_plan(
    name: &'static str,
    plan: &std::sync::Arc<tract_onnx::prelude::TypedSimplePlan>,
    input_shape: [usize; 4],
    input: &[f32],
) -> Result<Vec<Vec<f32>>> {
    use tract_onnx::prelude::*;
    let err = |e: TractError| FaceMeshError::Inference {
        model: name,
        message: format!("{e:#}"),
    };
    let tensor = Tensor::from_shape(&input_shape, input).map_err(err)?;
    let outputs = plan.run(tvec!(tensor.into_tvalue())).map_err(err)?;
    outputs
        .iter()
        .map(|o| {
            o.to_plain_array_view::<f32>()
                .map(|v| v.iter().copied().collect())
                .map_err(err)
        })
        .collect()
}
