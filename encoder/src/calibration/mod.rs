//! Automatic calibration: Candide-3 fitted to the face without a person's help.
//!
//! The face mesh (`facecodec-facemesh`: BlazeFace + FaceMesh, 468 landmarks) finds the
//! face; a documented table ([`mapping::MAPPING`]) says which landmarks each of 63
//! Candide vertices corresponds to; a regularised Levenberg-Marquardt fit
//! (`candide::fit`) estimates pose, scale, the 14 shape units and the animation units.
//! The result is a [`Calibration`] (serde JSON). [`CalibrationMachine`] is the
//! sans-IO re-initialisation logic (waiting for a face, calibrated, lost, re-fitted).
//!
//! Everything that runs the networks sits behind [`Calibrator`], so the tracker does not
//! care where a fit came from (a test can hand it a synthetic one).

mod fit;
mod machine;
mod mapping;

pub use fit::{
    distance_figures, fit_targets, fit_to_landmarks, mapping_error, target, FitSettings,
    LandmarkFit, MappingError,
};
pub use machine::{CalibrationEvent, CalibrationMachine, LostReason, Phase, ReinitOptions};
pub use mapping::{Correspondence, Region, MAPPING};

use candide::{Camera, FaceState, Frame, ImagePoint, Model, Pose, ShapedFace};
use facecodec_facemesh::topology::{LEFT_EYE_OUTER, RIGHT_EYE_OUTER};
use facecodec_facemesh::{FaceTracker, Roi, TrackerOptions};
use facecodec_video::VideoFormat;
use glam::DVec3;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

use crate::EncoderError;

type Result<T> = std::result::Result<T, EncoderError>;

/// Version of the calibration file layout.
pub const CALIBRATION_FORMAT: u32 = 1;

/// How good the fit is (for logs and for deciding whether to trust it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitQuality {
    /// Weighted RMS reprojection error over the mapped vertices, pixels.
    pub rms_px: f64,
    pub error: MappingError,
    /// The mesh network's face probability.
    pub face_flag: f32,
    /// Wall time of this calibration (detection/mesh + fit), milliseconds.
    pub elapsed_ms: f64,
}

/// One person's calibration: which model, which camera, the shape, and the pose and
/// expression on the calibration frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub format: u32,
    /// `Model::version` (e.g. `Candide-3.1.6`).
    pub model_version: String,
    /// `Model::fingerprint`, 16 hex digits.
    pub model_fingerprint: String,
    /// Frame size (width, height) the calibration was made on.
    pub frame_size: [usize; 2],
    pub camera: Camera,
    /// The state on the calibration frame: `shape` (the 14 shape units, fixed for the
    /// person), `pose`, and `animation` (every unit by list position; only the fitted
    /// ones are non-zero).
    pub state: FaceState,
    pub quality: FitQuality,
}

impl Calibration {
    /// Pose on the calibration frame.
    pub fn pose(&self) -> &Pose {
        &self.state.pose
    }

    /// Checks that this calibration belongs to `model` (fingerprint and unit counts).
    pub fn check_model(&self, model: &Model) -> Result<()> {
        let expected = fingerprint(model);
        if self.model_fingerprint != expected
            || self.state.shape.len() != model.shape_units.len()
            || self.state.animation.len() != model.animation_units.len()
        {
            return Err(EncoderError::ModelMismatch {
                expected: format!("{} {expected}", model.version),
                found: format!("{} {}", self.model_version, self.model_fingerprint),
            });
        }
        Ok(())
    }

    /// Every vertex projected with the calibration's camera (for overlays).
    pub fn project(&self, model: &Model) -> Result<Vec<ImagePoint>> {
        self.check_model(model)?;
        let face = ShapedFace::new(model, &self.state.shape)?;
        Ok(face.project_state(&self.camera, &self.state)?)
    }

    pub fn to_json(&self) -> Result<String> {
        Ok(serde_json::to_string_pretty(self)?)
    }

    pub fn from_json(text: &str) -> Result<Calibration> {
        Ok(serde_json::from_str(text)?)
    }

    /// Writes pretty JSON.
    pub fn write(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.to_json()?)?;
        Ok(())
    }

    /// Reads a calibration file and checks it against the model.
    pub fn read(path: &Path, model: &Model) -> Result<Calibration> {
        let c = Calibration::from_json(&std::fs::read_to_string(path)?)?;
        c.check_model(model)?;
        Ok(c)
    }
}

/// The model fingerprint as stored in calibration files.
pub fn fingerprint(model: &Model) -> String {
    format!("{:016x}", model.fingerprint())
}

/// Anything that can calibrate on a frame. `Ok(None)`: no face in this frame.
pub trait Calibrator {
    fn calibrate(&mut self, frame: &Frame) -> Result<Option<Calibration>>;

    /// Forget any tracking state, so that the next call searches the whole frame.
    fn reset(&mut self) {}

    /// Look for the face first where `state` (seen through `camera`) puts it, as a
    /// tracker follows a face from the previous frame: after a loss, a face leaving the
    /// frame is no detection any more, but the mesh still finds it from there. Without
    /// such tracking, [`Self::reset`].
    fn follow(&mut self, state: &FaceState, camera: &Camera) {
        let _ = (state, camera);
        self.reset();
    }
}

/// Options of [`MeshCalibrator`].
#[derive(Debug, Clone, PartialEq)]
pub struct CalibratorOptions {
    /// The video the frames come from (its pixel aspect and chroma siting matter).
    pub format: VideoFormat,
    /// The camera; None: `Camera::for_frame(w, h, pixel aspect)`.
    pub camera: Option<Camera>,
    pub fit: FitSettings,
    /// A face whose mesh face flag is below this is no face.
    pub min_face_flag: f32,
}

impl Default for CalibratorOptions {
    fn default() -> Self {
        CalibratorOptions {
            format: VideoFormat::new(0, 0, (30, 1)),
            camera: None,
            fit: FitSettings::default(),
            min_face_flag: 0.5,
        }
    }
}

/// What the last call found, for tools and tests (landmarks, the fit's figures).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub landmarks: Vec<DVec3>,
    pub face_flag: f32,
    /// Milliseconds spent in detection + mesh, and in the fit.
    pub mesh_ms: f64,
    pub fit_ms: f64,
}

/// The calibrator of the codec: face tracker (networks loaded once) + landmark fit.
pub struct MeshCalibrator {
    model: Model,
    tracker: FaceTracker,
    pub options: CalibratorOptions,
    last: Option<Observation>,
}

impl MeshCalibrator {
    /// The default calibrator for video of `format` (its pixel aspect and chroma siting);
    /// loads the networks (a fraction of a second).
    pub fn for_video(model: Model, format: &VideoFormat) -> Result<MeshCalibrator> {
        MeshCalibrator::new(
            model,
            CalibratorOptions {
                format: *format,
                ..CalibratorOptions::default()
            },
        )
    }

    /// Loads the networks (a fraction of a second) for `model`.
    pub fn new(model: Model, options: CalibratorOptions) -> Result<MeshCalibrator> {
        let tracker = FaceTracker::new(TrackerOptions {
            format: options.format,
            min_face_flag: options.min_face_flag,
        })?;
        Ok(MeshCalibrator {
            model,
            tracker,
            options,
            last: None,
        })
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The landmarks and timings of the last call that found a face.
    pub fn last_observation(&self) -> Option<&Observation> {
        self.last.as_ref()
    }

    /// Runs only the face tracker (no fit): the face flag of this frame, None if no face.
    /// Cheap enough (one mesh run, ~10 ms at QCIF) to watch every frame for a lost face.
    pub fn face_flag(&mut self, frame: &Frame) -> Result<Option<f32>> {
        Ok(self.tracker.track(frame)?.map(|f| f.face_flag))
    }

    /// Fits the model to given landmarks (no networks): for tests and other sources.
    pub fn calibrate_landmarks(
        &self,
        landmarks: &[DVec3],
        frame_size: [usize; 2],
        face_flag: f32,
    ) -> Result<Calibration> {
        let start = Instant::now();
        let camera = self.camera(frame_size);
        let fit = fit_to_landmarks(&self.model, &camera, landmarks, &self.options.fit)?;
        Ok(Calibration {
            format: CALIBRATION_FORMAT,
            model_version: self.model.version.clone(),
            model_fingerprint: fingerprint(&self.model),
            frame_size,
            camera,
            state: fit.state,
            quality: FitQuality {
                rms_px: fit.rms_px,
                error: fit.error,
                face_flag,
                elapsed_ms: start.elapsed().as_secs_f64() * 1e3,
            },
        })
    }

    fn camera(&self, frame_size: [usize; 2]) -> Camera {
        self.options.camera.unwrap_or_else(|| {
            Camera::for_frame(
                frame_size[0] as u32,
                frame_size[1] as u32,
                self.options.format.pixel_aspect_f64(),
            )
        })
    }
}

impl Calibrator for MeshCalibrator {
    fn calibrate(&mut self, frame: &Frame) -> Result<Option<Calibration>> {
        let start = Instant::now();
        let Some(face) = self.tracker.track(frame)? else {
            return Ok(None);
        };
        let mesh_ms = start.elapsed().as_secs_f64() * 1e3;
        let mut calibration = self.calibrate_landmarks(
            &face.landmarks,
            [frame.width(), frame.height()],
            face.face_flag,
        )?;
        let fit_ms = calibration.quality.elapsed_ms;
        calibration.quality.elapsed_ms = start.elapsed().as_secs_f64() * 1e3;
        self.last = Some(Observation {
            landmarks: face.landmarks,
            face_flag: face.face_flag,
            mesh_ms,
            fit_ms,
        });
        Ok(Some(calibration))
    }

    fn reset(&mut self) {
        self.tracker.reset();
    }

    fn follow(&mut self, state: &FaceState, camera: &Camera) {
        match self.face_roi(state, camera) {
            Some(roi) => self.tracker.follow(roi),
            None => self.tracker.reset(),
        }
    }
}

impl MeshCalibrator {
    /// The face-mesh ROI of a state (what [`Calibrator::follow`] looks in): its projected
    /// vertices, levelled on the Candide vertices that the mapping pairs with the mesh's
    /// outer eye corners. None for a state that does not project.
    pub fn face_roi(&self, state: &FaceState, camera: &Camera) -> Option<Roi> {
        let corner = |landmark: usize| {
            MAPPING
                .iter()
                .find(|c| c.landmarks == [landmark as u16])
                .map(|c| c.vertex as usize)
        };
        let (right, left) = (corner(RIGHT_EYE_OUTER)?, corner(LEFT_EYE_OUTER)?);
        let face = ShapedFace::new(&self.model, &state.shape).ok()?;
        let projected = face.project_positions(camera, state).ok()?;
        let points = projected
            .iter()
            .zip(&self.model.used_vertices)
            .filter(|(_, &used)| used)
            .map(|(&p, _)| p);
        let at = |v: usize| projected.get(v).copied();
        Roi::around(points, at(right)?, at(left)?, &self.options.format)
    }
}
