//! BlazeFace short-range face detection (MediaPipe's CPU graph, `shared/models/README.md`):
//! letterbox to 128x128, 896 anchors, sigmoid scores, weighted non-maximum suppression.

use crate::error::{FaceMeshError, Result};
use crate::image::{check_frame, resample_square, Display};
use crate::{load_plan, run_plan, DETECTOR_ONNX};
use candide::Frame;
use facecodec_video::VideoFormat;
use glam::DVec2;
use std::sync::Arc;
use tract_onnx::prelude::TypedSimplePlan;

const INPUT: usize = 128;
const ANCHORS: usize = 896;
const VALUES: usize = 16;
const NAME: &str = "face detector";

/// One detected face, in frame pixels (pixel centres at integers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// sigmoid score of the best anchor of the cluster, 0..1.
    pub score: f32,
    /// Box centre (column, row).
    pub centre: DVec2,
    /// Box width in frame columns and height in rows.
    pub size: DVec2,
    /// Right eye, left eye, nose tip, mouth centre, right ear tragion, left ear tragion
    /// ("right" = the subject's right = image left).
    pub keypoints: [DVec2; 6],
}

/// A box and keypoints in letterbox units (0..1), before mapping to the frame.
#[derive(Debug, Clone, Copy)]
struct Raw {
    score: f32,
    values: [f64; 16],
}

impl Raw {
    fn iou(&self, other: &Raw) -> f64 {
        let half = |r: &Raw| {
            (
                r.values[0] - r.values[2] / 2.0,
                r.values[1] - r.values[3] / 2.0,
                r.values[0] + r.values[2] / 2.0,
                r.values[1] + r.values[3] / 2.0,
            )
        };
        let (ax0, ay0, ax1, ay1) = half(self);
        let (bx0, by0, bx1, by1) = half(other);
        let iw = (ax1.min(bx1) - ax0.max(bx0)).max(0.0);
        let ih = (ay1.min(by1) - ay0.max(by0)).max(0.0);
        let inter = iw * ih;
        let union = self.values[2] * self.values[3] + other.values[2] * other.values[3] - inter;
        if union > 0.0 {
            inter / union
        } else {
            0.0
        }
    }
}

/// The detector, with its tract plan built once.
pub struct FaceDetector {
    plan: Arc<TypedSimplePlan>,
    anchors: Vec<DVec2>,
    /// Lowest score kept (MediaPipe: 0.5).
    pub min_score: f32,
    /// Boxes overlapping the best one by more than this are merged into it (0.3).
    pub iou_threshold: f64,
}

impl FaceDetector {
    pub fn new() -> Result<FaceDetector> {
        Ok(FaceDetector {
            plan: load_plan(NAME, DETECTOR_ONNX, [1, 3, INPUT, INPUT])?,
            anchors: anchors(),
            min_score: 0.5,
            iou_threshold: 0.3,
        })
    }

    /// All faces in the frame, best first.
    pub fn detect(&self, frame: &Frame, format: &VideoFormat) -> Result<Vec<Detection>> {
        check_frame(frame)?;
        let format = &Display::of(format);
        let size = format.display_size(frame.width(), frame.height());
        // Letterbox: a square of side S centred on the picture, padded with −1.
        let side = size.x.max(size.y);
        let origin = (size - DVec2::splat(side)) / 2.0;
        let input = resample_square(
            frame,
            format,
            INPUT,
            side / INPUT as f64,
            |a, b| origin + DVec2::new(a, b) * side,
            1.0 / 127.5,
            -1.0,
            -1.0,
        );
        let outputs = run_plan(NAME, &self.plan, [1, 3, INPUT, INPUT], &input)?;
        let regressors = outputs
            .iter()
            .find(|o| o.len() == ANCHORS * VALUES)
            .ok_or_else(|| shape_error("no [1,896,16] regressor output"))?;
        let logits = outputs
            .iter()
            .find(|o| o.len() == ANCHORS)
            .ok_or_else(|| shape_error("no [1,896,1] score output"))?;
        let mut raw = Vec::new();
        for (a, anchor) in self.anchors.iter().enumerate() {
            let score = sigmoid(logits[a].clamp(-100.0, 100.0));
            if score.is_nan() || score < self.min_score {
                continue;
            }
            let r = &regressors[a * VALUES..(a + 1) * VALUES];
            let mut values = [0f64; 16];
            values[0] = r[0] as f64 / INPUT as f64 + anchor.x;
            values[1] = r[1] as f64 / INPUT as f64 + anchor.y;
            values[2] = r[2] as f64 / INPUT as f64;
            values[3] = r[3] as f64 / INPUT as f64;
            for k in 0..6 {
                values[4 + 2 * k] = r[4 + 2 * k] as f64 / INPUT as f64 + anchor.x;
                values[5 + 2 * k] = r[5 + 2 * k] as f64 / INPUT as f64 + anchor.y;
            }
            if values.iter().all(|v| v.is_finite()) {
                raw.push(Raw { score, values });
            }
        }
        let merged = weighted_nms(raw, self.iou_threshold);
        // Letterbox units → display → frame pixels.
        let to_frame = |x: f64, y: f64| format.to_frame(origin + DVec2::new(x, y) * side);
        Ok(merged
            .iter()
            .map(|r| {
                let v = &r.values;
                let mut keypoints = [DVec2::ZERO; 6];
                for (k, p) in keypoints.iter_mut().enumerate() {
                    *p = to_frame(v[4 + 2 * k], v[5 + 2 * k]);
                }
                Detection {
                    score: r.score,
                    centre: to_frame(v[0], v[1]),
                    size: DVec2::new(v[2] * side / format.pixel_aspect, v[3] * side),
                    keypoints,
                }
            })
            .collect())
    }
}

fn shape_error(message: &str) -> FaceMeshError {
    FaceMeshError::Inference {
        model: NAME,
        message: message.to_string(),
    }
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// The 896 anchor centres: a 16x16 grid with 2 anchors per cell, then 8x8 with 6.
fn anchors() -> Vec<DVec2> {
    let mut out = Vec::with_capacity(ANCHORS);
    for (grid, per_cell) in [(16usize, 2usize), (8, 6)] {
        for y in 0..grid {
            for x in 0..grid {
                let centre = DVec2::new(
                    (x as f64 + 0.5) / grid as f64,
                    (y as f64 + 0.5) / grid as f64,
                );
                out.extend(std::iter::repeat_n(centre, per_cell));
            }
        }
    }
    out
}

/// MediaPipe's weighted NMS: the best box absorbs every box overlapping it by more than
/// `threshold`, its coordinates becoming their score-weighted mean.
fn weighted_nms(mut raw: Vec<Raw>, threshold: f64) -> Vec<Raw> {
    raw.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut out = Vec::new();
    while let Some(best) = raw.first().copied() {
        let (cluster, rest): (Vec<Raw>, Vec<Raw>) =
            raw.into_iter().partition(|r| best.iou(r) > threshold);
        raw = rest;
        let total: f64 = cluster.iter().map(|r| r.score as f64).sum();
        let mut merged = best;
        if total > 0.0 {
            merged.values = [0.0; 16];
            for r in &cluster {
                for k in 0..16 {
                    merged.values[k] += r.values[k] * r.score as f64 / total;
                }
            }
        }
        out.push(merged);
        // The best box always overlaps itself, so each round removes at least one box;
        // a NaN-free input is guaranteed above, this guards the loop all the same.
        if cluster.is_empty() {
            raw.retain(|r| r.values != best.values);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anchors_follow_the_two_grids() {
        let a = anchors();
        assert_eq!(a.len(), ANCHORS);
        assert_eq!(a[0], DVec2::new(0.5 / 16.0, 0.5 / 16.0));
        assert_eq!(a[1], a[0]);
        assert_eq!(a[2], DVec2::new(1.5 / 16.0, 0.5 / 16.0));
        assert_eq!(a[512], DVec2::new(0.5 / 8.0, 0.5 / 8.0));
        assert_eq!(a[517], a[512]);
        assert_eq!(a[518], DVec2::new(1.5 / 8.0, 0.5 / 8.0));
        assert_eq!(a[895], DVec2::new(7.5 / 8.0, 7.5 / 8.0));
    }

    #[test]
    fn weighted_nms_merges_overlaps_by_score() {
        let mut a = [0.0; 16];
        a[..4].copy_from_slice(&[0.5, 0.5, 0.2, 0.2]);
        let mut b = a;
        b[0] = 0.52;
        let mut far = a;
        far[0] = 0.9;
        let out = weighted_nms(
            vec![
                Raw {
                    score: 0.6,
                    values: b,
                },
                Raw {
                    score: 0.9,
                    values: a,
                },
                Raw {
                    score: 0.7,
                    values: far,
                },
            ],
            0.3,
        );
        assert_eq!(out.len(), 2);
        assert_eq!(out[0].score, 0.9);
        let (sa, sb) = (0.9f32 as f64, 0.6f32 as f64);
        let expected = (0.5 * sa + 0.52 * sb) / (sa + sb);
        assert!((out[0].values[0] - expected).abs() < 1e-12);
        assert_eq!(out[1].values[0], 0.9);
    }
}
