//! Motion analysis: per frame, the 6 global-motion parameters and the AU parameters,
//! by optical flow, as a sans-IO core (frames in, parameters out).
//!
//! Two estimators share one interface ([`MotionEstimator`]):
//! - [`paper::PaperEstimator`]: Mihalík & Michalčin 2007 — Sobel gradients at
//!   projected vertices, global motion from 35 rigid feature vertices by least squares
//!   on eq. (28)-(29) with multiple iterations, then each AU by eq. (30)-(34), frame to
//!   frame, accumulated into an absolute state.
//! - [`dense::DenseEstimator`] (the default): every pixel of the projected face
//!   triangles, joint Gauss-Newton over pose + AUs + a gain/offset for lighting, a
//!   coarse-to-fine pyramid, Huber weights, against the reference texture
//!   (analysis by synthesis), so errors do not accumulate.

mod dense;
mod image;
mod jacobian;
mod normal;
mod paper;

pub use dense::{DenseEstimator, DenseOptions};
pub use paper::PaperEstimator;

use candide::{Auv, Camera, FaceState, Frame, Model};
use serde::{Deserialize, Serialize};

/// Which estimator to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorKind {
    /// The paper's sparse, frame-to-frame estimator.
    Paper,
    /// Dense analysis-by-synthesis Gauss-Newton (default).
    #[default]
    Dense,
}

impl EstimatorKind {
    pub fn name(self) -> &'static str {
        match self {
            EstimatorKind::Paper => "paper",
            EstimatorKind::Dense => "dense",
        }
    }
}

/// Why analysis thinks the face is no longer tracked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum TrackingEvent {
    /// The fit's robust residual is too high for the model to explain the frame.
    ResidualTooHigh { residual: f64, limit: f64 },
    /// Too much of the projected face is outside the frame.
    FaceLeftFrame { visible_fraction: f64 },
    /// The fit is not a plausible face (SPEC §5.5's bounds), or it jumped further in one
    /// frame than a head moves: `what` says which.
    Implausible { what: String },
    /// Where the face was, the frame has a small part (`contrast`) of the reference
    /// face's contrast, less than the lighting gain may explain: a covered camera, a
    /// blank frame, the lights out.
    NoContrast { contrast: f64 },
}

/// The result of analysing one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameAnalysis {
    pub frame: u64,
    /// The absolute model state for this frame (pose, shape, all AUs).
    pub state: FaceState,
    /// Robust residual of the fit (grey levels, a σ estimate).
    pub residual: f64,
    /// Set when tracking is lost: calibration should re-initialise.
    pub event: Option<TrackingEvent>,
}

/// What every estimator starts from: the model, the camera, the reference frame and
/// the calibrated state on it.
#[derive(Debug, Clone)]
pub struct AnalysisSetup {
    pub model: Model,
    pub camera: Camera,
    pub reference: Frame,
    pub calibration: FaceState,
    /// The AUs to estimate.
    pub units: Vec<Auv>,
}

/// Frames in, parameters out.
pub trait MotionEstimator {
    /// Analyses the next frame (frame 0 is the reference itself).
    fn analyse(&mut self, frame: &Frame) -> Result<FrameAnalysis, crate::EncoderError>;
    /// Restarts from a new calibration (after tracking loss), keeping the reference.
    fn reset(&mut self, state: FaceState);
    /// Moves the tracker to `state` (re-anchoring), keeping what it learnt of the
    /// frames (the lighting); by default a [`Self::reset`].
    fn set_state(&mut self, state: FaceState) {
        self.reset(state);
    }
}

/// Builds the chosen estimator.
pub fn estimator(
    kind: EstimatorKind,
    setup: AnalysisSetup,
) -> Result<Box<dyn MotionEstimator>, crate::EncoderError> {
    Ok(match kind {
        EstimatorKind::Paper => Box::new(paper::PaperEstimator::new(setup)?),
        EstimatorKind::Dense => Box::new(dense::DenseEstimator::new(
            setup,
            dense::DenseOptions::default(),
        )?),
    })
}

/// The box the analysis fits each AU in: the model's units are defined for 0..1 ("fully
/// activated" = 1); a little below 0 absorbs a reference that is not neutral. Wider than
/// the plausible range the decoder draws (`Auv::plausible_range`, SPEC §5.5) for the
/// brows: a fit held at that bound biases the upper lid that shares their vertices (the
/// point-sampled synthetic upper lid error 0.026 → 0.034), so the encoder clamps what it
/// codes instead.
pub fn au_bounds(auv: Auv) -> (f64, f64) {
    match auv {
        Auv::JawDrop => (-0.1, 1.0),
        _ => (-0.3, 1.0),
    }
}

/// The corners (lowest, highest) of the box around the used vertices' finite positions;
/// infinite corners for none.
pub(crate) fn used_bounds<'a>(
    positions: impl Iterator<Item = &'a glam::DVec2>,
    used: &[bool],
) -> (glam::DVec2, glam::DVec2) {
    let mut low = glam::DVec2::splat(f64::INFINITY);
    let mut high = glam::DVec2::splat(f64::NEG_INFINITY);
    for (p, _) in positions.zip(used).filter(|(p, &u)| u && p.is_finite()) {
        low = low.min(*p);
        high = high.max(*p);
    }
    (low, high)
}

/// Fraction of the model's used vertices that project inside the frame.
pub fn visible_fraction(
    points: &[candide::ImagePoint],
    used: &[bool],
    width: usize,
    height: usize,
) -> f64 {
    let mut total = 0usize;
    let mut inside = 0usize;
    for (p, &u) in points.iter().zip(used) {
        if !u {
            continue;
        }
        total += 1;
        let (x, y) = (p.position.x, p.position.y);
        if x >= 0.0
            && y >= 0.0
            && x <= width as f64 - 1.0
            && y <= height as f64 - 1.0
            && p.depth > 0.0
        {
            inside += 1;
        }
    }
    if total == 0 {
        0.0
    } else {
        inside as f64 / total as f64
    }
}

/// Below this fraction of its vertices inside the frame, the face has left it.
pub const DEFAULT_MIN_VISIBLE: f64 = 0.6;

/// The end of a frame's analysis, the same for both estimators: the final state
/// projected at full resolution, and the tracking-loss decision (the face left the
/// frame, or the residual is more than the model can explain).
pub(crate) fn conclude_frame(
    setup: &AnalysisSetup,
    basis: &jacobian::VertexBasis,
    projection: &mut jacobian::ProjectedJacobians,
    state: &FaceState,
    frame: u64,
    residual: f64,
    residual_limit: f64,
    min_visible: f64,
) -> FrameAnalysis {
    projection.compute(&setup.model, basis, &setup.camera, state, false);
    let mut points = Vec::new();
    projection.image_points_into(&mut points);
    let (width, height) = (setup.reference.width(), setup.reference.height());
    let visible = visible_fraction(&points, &setup.model.used_vertices, width, height);
    let event = if visible < min_visible {
        Some(TrackingEvent::FaceLeftFrame {
            visible_fraction: visible,
        })
    } else if !residual.is_finite() || residual > residual_limit {
        Some(TrackingEvent::ResidualTooHigh {
            residual,
            limit: residual_limit,
        })
    } else {
        None
    };
    FrameAnalysis {
        frame,
        state: state.clone(),
        residual,
        event,
    }
}

/// Every analysed frame must have the reference's size.
pub(crate) fn check_frame_size(
    index: u64,
    reference: &Frame,
    frame: &Frame,
) -> Result<(), crate::EncoderError> {
    let (got, expected) = (
        (frame.width(), frame.height()),
        (reference.width(), reference.height()),
    );
    if got != expected {
        return Err(crate::EncoderError::FrameSize {
            index,
            got,
            expected,
        });
    }
    Ok(())
}
