//! FaceMesh v1: 468 landmarks from a rotated square region of interest (ROI).

use crate::detector::Detection;
use crate::error::{FaceMeshError, Result};
use crate::image::{check_frame, resample_square, Display};
use crate::topology::{LEFT_EYE_OUTER, RIGHT_EYE_OUTER};
use crate::{load_plan, run_plan, LANDMARK_ONNX};
use candide::Frame;
use facecodec_video::VideoFormat;
use glam::{DVec2, DVec3};
use std::sync::Arc;
use tract_onnx::prelude::TypedSimplePlan;

/// Number of mesh landmarks.
pub const LANDMARK_COUNT: usize = 468;
const INPUT: usize = 192;
const NAME: &str = "face mesh";
/// ROI side = this times the face's extent (MediaPipe's RectTransformation scale).
const ROI_SCALE: f64 = 1.5;

/// A square region in display space (square pixels, see [`VideoFormat::pixel_aspect_f64`]), rotated by
/// `rotation` radians (image axes, y down: a positive angle turns +x towards +y).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Roi {
    pub centre: DVec2,
    pub side: f64,
    pub rotation: f64,
}

impl Roi {
    /// MediaPipe's ROI from a detection: box centre, side = 1.5 x the longer box edge,
    /// rotated so that the eye keypoints (right → left) are level.
    pub fn from_detection(d: &Detection, format: &VideoFormat) -> Roi {
        let format = Display::of(format);
        let right = format.to_display(d.keypoints[0]);
        let left = format.to_display(d.keypoints[1]);
        let extent = DVec2::new(d.size.x * format.pixel_aspect, d.size.y);
        Roi {
            centre: format.to_display(d.centre),
            side: extent.x.max(extent.y) * ROI_SCALE,
            rotation: angle(left - right),
        }
    }

    /// The tracking ROI from the previous frame's landmarks: rotation from landmark 33
    /// to 263, the landmarks' bounding box in that rotated frame, side = 1.5 x its longer
    /// edge. None if the landmarks are not a usable mesh.
    pub fn from_landmarks(landmarks: &[DVec3], format: &VideoFormat) -> Option<Roi> {
        if landmarks.len() != LANDMARK_COUNT {
            return None;
        }
        Roi::around(
            landmarks.iter().map(|p| p.truncate()),
            landmarks[RIGHT_EYE_OUTER].truncate(),
            landmarks[LEFT_EYE_OUTER].truncate(),
            format,
        )
    }

    /// The ROI of a face given as points in frame pixels (a mesh's landmarks, or another
    /// face model's vertices) and its outer eye corners, the subject's right one first:
    /// level eyes, the points' bounding box in that rotated frame, side = 1.5 x its longer
    /// edge. None without a usable box.
    pub fn around(
        points: impl IntoIterator<Item = DVec2>,
        right_eye: DVec2,
        left_eye: DVec2,
        format: &VideoFormat,
    ) -> Option<Roi> {
        let format = Display::of(format);
        let rotation = angle(format.to_display(left_eye) - format.to_display(right_eye));
        let (c, s) = (rotation.cos(), rotation.sin());
        // Rotate into the face's frame: R(−θ)·p.
        let into = |p: DVec2| DVec2::new(c * p.x + s * p.y, -s * p.x + c * p.y);
        let mut lo = DVec2::splat(f64::INFINITY);
        let mut hi = DVec2::splat(f64::NEG_INFINITY);
        for p in points {
            let p = into(format.to_display(p));
            lo = lo.min(p);
            hi = hi.max(p);
        }
        let extent = hi - lo;
        let mid = (lo + hi) / 2.0;
        let centre = DVec2::new(c * mid.x - s * mid.y, s * mid.x + c * mid.y);
        let side = extent.x.max(extent.y) * ROI_SCALE;
        (side.is_finite() && side > 1.0 && centre.is_finite() && rotation.is_finite()).then_some(
            Roi {
                centre,
                side,
                rotation,
            },
        )
    }

    /// Display position of the normalised ROI coordinate (a, b) ∈ [0, 1]².
    pub fn point(&self, a: f64, b: f64) -> DVec2 {
        let local = DVec2::new(a - 0.5, b - 0.5) * self.side;
        let (c, s) = (self.rotation.cos(), self.rotation.sin());
        self.centre + DVec2::new(c * local.x - s * local.y, s * local.x + c * local.y)
    }
}

/// Angle of a direction in image axes, normalised to (−π, π].
fn angle(v: DVec2) -> f64 {
    v.y.atan2(v.x)
}

/// One run of the mesh network.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshResult {
    /// 468 points: (column, row) in frame pixels and z, the relative depth in display
    /// pixels (smaller = nearer the camera).
    pub landmarks: Vec<DVec3>,
    /// Probability that the ROI holds a face (sigmoid of the flag logit).
    pub face_flag: f32,
    /// The ROI the network was run on.
    pub roi: Roi,
}

/// The mesh network, with its tract plan built once.
pub struct FaceMesh {
    plan: Arc<TypedSimplePlan>,
}

impl FaceMesh {
    pub fn new() -> Result<FaceMesh> {
        Ok(FaceMesh {
            plan: load_plan(NAME, LANDMARK_ONNX, [1, 3, INPUT, INPUT])?,
        })
    }

    /// Runs the network on `roi` of the frame.
    pub fn run(&self, frame: &Frame, format: &VideoFormat, roi: &Roi) -> Result<MeshResult> {
        check_frame(frame)?;
        let format = &Display::of(format);
        if !(roi.side.is_finite() && roi.side > 0.0 && roi.centre.is_finite()) {
            return Err(FaceMeshError::Frame(format!("unusable ROI {roi:?}")));
        }
        let input = resample_square(
            frame,
            format,
            INPUT,
            roi.side / INPUT as f64,
            |a, b| roi.point(a, b),
            1.0 / 255.0,
            0.0,
            0.0,
        );
        let outputs = run_plan(NAME, &self.plan, [1, 3, INPUT, INPUT], &input)?;
        let points = outputs
            .iter()
            .find(|o| o.len() == 3 * LANDMARK_COUNT)
            .ok_or_else(|| shape_error("no [1,1,1,1404] landmark output"))?;
        let flag = outputs
            .iter()
            .find(|o| o.len() == 1)
            .and_then(|o| o.first().copied())
            .ok_or_else(|| shape_error("no [1,1,1,1] face-flag output"))?;
        let k = roi.side / INPUT as f64;
        let landmarks = points
            .chunks_exact(3)
            .map(|p| {
                let d = roi.point(p[0] as f64 / INPUT as f64, p[1] as f64 / INPUT as f64);
                let f = format.to_frame(d);
                DVec3::new(f.x, f.y, p[2] as f64 * k)
            })
            .collect();
        Ok(MeshResult {
            landmarks,
            face_flag: 1.0 / (1.0 + (-flag.clamp(-100.0, 100.0)).exp()),
            roi: *roi,
        })
    }
}

fn shape_error(message: &str) -> FaceMeshError {
    FaceMeshError::Inference {
        model: NAME,
        message: message.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roi_point_rotates_about_the_centre() {
        let roi = Roi {
            centre: DVec2::new(10.0, 20.0),
            side: 4.0,
            rotation: std::f64::consts::FRAC_PI_2,
        };
        assert!((roi.point(0.5, 0.5) - roi.centre).length() < 1e-12);
        // The crop's +x (a = 1) maps to image +y after a quarter turn.
        assert!((roi.point(1.0, 0.5) - DVec2::new(10.0, 22.0)).length() < 1e-12);
    }

    #[test]
    fn landmark_roi_is_level_with_the_eyes_and_1_5_times_the_extent() {
        // A tilted square of landmarks: the ROI must undo the tilt exactly.
        let video = VideoFormat::new(100, 80, (30, 1));
        let format = Display::of(&video);
        let tilt: f64 = 0.3;
        let (c, s) = (tilt.cos(), tilt.sin());
        let mut lm = vec![DVec3::ZERO; LANDMARK_COUNT];
        for (i, p) in lm.iter_mut().enumerate() {
            let local = DVec2::new((i % 20) as f64 * 2.0 - 19.0, (i / 20) as f64 - 11.5);
            let q = DVec2::new(c * local.x - s * local.y, s * local.x + c * local.y);
            *p = DVec3::new(q.x + 50.0, q.y + 40.0, 0.0);
        }
        // Eye landmarks on the same row of the local grid.
        let row = |x: f64| {
            let q = DVec2::new(c * x - s * -5.0, s * x + c * -5.0);
            DVec3::new(q.x + 50.0, q.y + 40.0, 0.0)
        };
        lm[RIGHT_EYE_OUTER] = row(-10.0);
        lm[LEFT_EYE_OUTER] = row(10.0);
        let roi = Roi::from_landmarks(&lm, &video).expect("a valid mesh");
        assert!((roi.rotation - tilt).abs() < 1e-9);
        assert!((roi.side - 38.0 * 1.5).abs() < 1e-9, "side {}", roi.side);
        let centre = format.to_frame(roi.centre);
        let expected_local = DVec2::new(0.0, 0.0);
        let expected = DVec2::new(
            c * expected_local.x - s * expected_local.y + 50.0,
            s * expected_local.x + c * expected_local.y + 40.0,
        );
        assert!(
            (centre - expected).length() < 1e-9,
            "{centre} vs {expected}"
        );
    }
}
