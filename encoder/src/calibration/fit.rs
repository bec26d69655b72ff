//! The landmark fit: MediaPipe landmarks → Candide targets (through [`MAPPING`]) →
//! `candide::fit::fit_landmarks`, and the figure of merit (mean vertex distance in % of
//! the inter-ocular distance).

use super::mapping::{Correspondence, Region, MAPPING};
use crate::EncoderError;
use candide::fit::{fit_landmarks, initial_pose, FitOptions, Landmark};
use candide::{Auv, Camera, FaceState, Model, ShapedFace};
use facecodec_facemesh::topology::inter_ocular_distance;
use facecodec_facemesh::LANDMARK_COUNT;
use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// How the fit weighs and regularises. Priors are given per pixel of inter-ocular
/// distance (IOD) so that the same settings hold for QCIF and for HD faces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitSettings {
    /// Animation units estimated with the shape (the calibration frame need not be neutral).
    pub units: Vec<Auv>,
    /// Weight of [`Region::Outline`] correspondences (interior ones weigh 1).
    pub outline_weight: f64,
    /// Weight of the nose and midline correspondences, whose mesh points are less sharply
    /// defined than eye and lip corners.
    pub nose_weight: f64,
    /// Shape-unit prior, in pixels of residual per unit of SU per pixel of IOD.
    pub shape_prior: f64,
    /// Animation-unit prior, same units.
    pub unit_prior: f64,
    /// Pitch and yaw prior, pixels per radian per pixel of IOD.
    pub rotation_prior: f64,
    pub iterations: usize,
}

impl Default for FitSettings {
    fn default() -> Self {
        FitSettings {
            units: vec![
                Auv::JawDrop,
                Auv::UpperLipRaiser,
                Auv::LipStretcher,
                Auv::LipCornerDepressor,
                Auv::BrowLowerer,
                Auv::OuterBrowRaiser,
                Auv::EyesClosed,
                Auv::UpperLidRaiser,
            ],
            outline_weight: 0.75,
            nose_weight: 0.5,
            shape_prior: 0.1,
            unit_prior: 0.2,
            rotation_prior: 0.5,
            iterations: 40,
        }
    }
}

impl FitSettings {
    fn weight(&self, region: Region) -> f64 {
        match region {
            Region::Outline => self.outline_weight,
            Region::Nose | Region::Midline => self.nose_weight,
            Region::Eye | Region::Brow | Region::Mouth => 1.0,
        }
    }
}

/// How far the fitted vertices are from their targets, in % of the IOD.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MappingError {
    /// IOD in frame pixels (pupil centres = means of the eye contours).
    pub iod_px: f64,
    /// Mean over every mapped vertex.
    pub mean_percent: f64,
    /// Mean over the interior vertices (not [`Region::Outline`]).
    pub interior_mean_percent: f64,
    /// The largest single distance and its vertex.
    pub max_percent: f64,
    pub worst_vertex: u16,
}

/// The target image position of one correspondence (mean of its landmarks).
pub fn target(landmarks: &[DVec3], c: &Correspondence) -> Option<DVec2> {
    facecodec_facemesh::topology::mean_of(landmarks, c.landmarks)
}

/// Candide landmarks for the fit, one per mapped vertex.
pub fn fit_targets(
    landmarks: &[DVec3],
    settings: &FitSettings,
) -> Result<Vec<Landmark>, EncoderError> {
    check_landmarks(landmarks)?;
    MAPPING
        .iter()
        .map(|c| {
            let position = target(landmarks, c).ok_or(EncoderError::Landmarks {
                expected: LANDMARK_COUNT,
                got: landmarks.len(),
            })?;
            Ok(Landmark {
                vertex: c.vertex as usize,
                position,
                weight: settings.weight(c.region),
            })
        })
        .collect()
}

fn check_landmarks(landmarks: &[DVec3]) -> Result<f64, EncoderError> {
    if landmarks.len() != LANDMARK_COUNT {
        return Err(EncoderError::Landmarks {
            expected: LANDMARK_COUNT,
            got: landmarks.len(),
        });
    }
    if landmarks.iter().any(|p| !p.is_finite()) {
        return Err(EncoderError::Fit("non-finite landmark".into()));
    }
    match inter_ocular_distance(landmarks) {
        Some(iod) if iod > 1.0 => Ok(iod),
        other => Err(EncoderError::Fit(format!(
            "inter-ocular distance {other:?} px is too small for a face"
        ))),
    }
}

/// The result of fitting Candide to one frame's landmarks.
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkFit {
    pub state: FaceState,
    /// Weighted RMS reprojection error over the targets, pixels.
    pub rms_px: f64,
    pub error: MappingError,
}

/// Fits pose, scale, the 14 shape units and `settings.units` to the landmarks: first the
/// pose alone (a rigid start), then everything.
pub fn fit_to_landmarks(
    model: &Model,
    camera: &Camera,
    landmarks: &[DVec3],
    settings: &FitSettings,
) -> Result<LandmarkFit, EncoderError> {
    let iod = check_landmarks(landmarks)?;
    let targets = fit_targets(landmarks, settings)?;
    let units = settings
        .units
        .iter()
        .map(|&a| {
            model
                .auv_position(a)
                .ok_or(EncoderError::MissingUnit(a.name()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let pose = initial_pose(model, camera, &targets)?;
    let neutral = FaceState::neutral(model, pose);
    // Stage 1: rigid (pose and scale) on the interior points, which the shape units
    // barely move, so the start of stage 2 is already on the face.
    let rigid_targets: Vec<Landmark> = targets
        .iter()
        .copied()
        .filter(|l| {
            MAPPING
                .iter()
                .any(|c| c.vertex as usize == l.vertex && c.region != Region::Outline)
        })
        .collect();
    let rigid = fit_landmarks(
        model,
        camera,
        &rigid_targets,
        &neutral,
        &FitOptions {
            fit_shape: false,
            units: Vec::new(),
            rotation_prior: settings.rotation_prior * iod,
            iterations: settings.iterations,
            ..FitOptions::default()
        },
    )?;
    let full = fit_landmarks(
        model,
        camera,
        &targets,
        &rigid.state,
        &FitOptions {
            fit_shape: true,
            shape_prior: settings.shape_prior * iod,
            units,
            unit_prior: settings.unit_prior * iod,
            rotation_prior: settings.rotation_prior * iod,
            iterations: settings.iterations,
        },
    )?;
    let error = mapping_error(model, camera, &full.state, landmarks)?;
    Ok(LandmarkFit {
        state: full.state,
        rms_px: full.rms_px,
        error,
    })
}

/// Distances of the state's mapped vertices from their landmark targets.
pub fn mapping_error(
    model: &Model,
    camera: &Camera,
    state: &FaceState,
    landmarks: &[DVec3],
) -> Result<MappingError, EncoderError> {
    let iod = check_landmarks(landmarks)?;
    let face = ShapedFace::new(model, &state.shape)?;
    let points = face.project_state(camera, state)?;
    let pairs: Vec<(u16, bool, DVec2, DVec2)> = MAPPING
        .iter()
        .filter_map(|c| {
            let t = target(landmarks, c)?;
            let p = points.get(c.vertex as usize)?.position;
            Some((c.vertex, c.region == Region::Outline, p, t))
        })
        .collect();
    Ok(distance_figures(&pairs, iod))
}

/// Mean / interior mean / max of |p − t| in % of `iod`, from (vertex, outline?, p, t).
pub fn distance_figures(pairs: &[(u16, bool, DVec2, DVec2)], iod: f64) -> MappingError {
    let mut all = 0.0;
    let mut interior = 0.0;
    let mut interior_n = 0usize;
    let mut max = 0.0;
    let mut worst = 0u16;
    for &(vertex, outline, p, t) in pairs {
        let d = (p - t).length() / iod * 100.0;
        all += d;
        if !outline {
            interior += d;
            interior_n += 1;
        }
        if d > max {
            max = d;
            worst = vertex;
        }
    }
    MappingError {
        iod_px: iod,
        mean_percent: all / pairs.len().max(1) as f64,
        interior_mean_percent: interior / interior_n.max(1) as f64,
        max_percent: max,
        worst_vertex: worst,
    }
}
