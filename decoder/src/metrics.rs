//! Quality against the original: per-frame Y-PSNR over the whole frame and over the face
//! region, frames 1..N (frame 0 is the reference texture itself), each capped at 99 dB,
//! averaged.
//!
//! The face region is the filled face-oval polygon of the 468-point mesh found on the
//! ORIGINAL frame (`facecodec_facemesh::FaceTracker` + `face_oval_mask`), so it does not
//! depend on what the codec did. A frame where the mesh finds no face reuses the last
//! oval found; frames before any oval is found are left out of the face figure (counted in
//! `face_missing_frames`).

use crate::Result;
use candide::quality::{psnr, psnr_masked};
use candide::Frame;
use facecodec_facemesh::{face_oval_mask, FaceTracker, FrameFormat, TrackerOptions};
use serde::{Deserialize, Serialize};

/// Accumulates the PSNR figures frame by frame.
pub struct QualityMeter {
    tracker: Option<FaceTracker>,
    last_mask: Option<Vec<u8>>,
    frame_sum: f64,
    frame_count: u64,
    face_sum: f64,
    face_count: u64,
    face_missing: u64,
    per_frame: Vec<FrameQuality>,
    /// Decoded frame 0 (the texture), for the "still picture" baseline.
    first: Option<Frame>,
    hold_frame_sum: f64,
    hold_face_sum: f64,
}

/// One frame's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameQuality {
    pub index: u64,
    pub frame_psnr_db: f64,
    pub face_psnr_db: Option<f64>,
}

/// The averages (`--stats`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QualitySummary {
    /// Mean Y-PSNR over frames 1..N, whole frame, dB.
    pub frame_psnr_db: f64,
    /// Mean Y-PSNR over frames 1..N inside the face oval of the original, dB (None when
    /// no face was found on any frame).
    pub face_psnr_db: Option<f64>,
    pub psnr_frames: u64,
    pub face_psnr_frames: u64,
    pub face_missing_frames: u64,
    pub face_region: String,
    /// Baseline: the same figures for decoded frame 0 shown all along (what a codec
    /// that sends no parameters would give).
    pub hold_frame_psnr_db: f64,
    pub hold_face_psnr_db: Option<f64>,
}

impl QualityMeter {
    /// With the face tracker (loads the networks) for the face figure.
    pub fn new(format: FrameFormat) -> Result<QualityMeter> {
        let tracker = FaceTracker::new(TrackerOptions {
            format,
            ..TrackerOptions::default()
        })?;
        Ok(QualityMeter::with_tracker(Some(tracker)))
    }

    /// Without a face tracker: the face figure stays None.
    pub fn frame_only() -> QualityMeter {
        QualityMeter::with_tracker(None)
    }

    fn with_tracker(tracker: Option<FaceTracker>) -> QualityMeter {
        QualityMeter {
            tracker,
            last_mask: None,
            frame_sum: 0.0,
            frame_count: 0,
            face_sum: 0.0,
            face_count: 0,
            face_missing: 0,
            per_frame: Vec::new(),
            first: None,
            hold_frame_sum: 0.0,
            hold_face_sum: 0.0,
        }
    }

    /// Adds frame `index` (decoded vs original). Frame 0 only primes the tracker.
    pub fn add(&mut self, index: u64, decoded: &Frame, original: &Frame) -> Result<()> {
        let (w, h) = (original.width(), original.height());
        let mut mask = None;
        if let Some(t) = &mut self.tracker {
            if let Some(face) = t.track(original)? {
                let m = face_oval_mask(&face.landmarks, w, h);
                if m.iter().any(|&v| v != 0) {
                    self.last_mask = Some(m);
                }
            }
            mask = self.last_mask.as_ref();
        }
        if index == 0 {
            self.first = Some(decoded.clone());
            return Ok(());
        }
        let hold = self.first.as_ref().unwrap_or(decoded);
        self.hold_frame_sum += psnr(&hold.y.data, &original.y.data);
        let frame_psnr = psnr(&decoded.y.data, &original.y.data);
        self.frame_sum += frame_psnr;
        self.frame_count += 1;
        let face_psnr = match mask {
            Some(m) => {
                let v = psnr_masked(&decoded.y.data, &original.y.data, m);
                self.hold_face_sum += psnr_masked(&hold.y.data, &original.y.data, m);
                self.face_sum += v;
                self.face_count += 1;
                Some(v)
            }
            None => {
                self.face_missing += 1;
                None
            }
        };
        self.per_frame.push(FrameQuality {
            index,
            frame_psnr_db: frame_psnr,
            face_psnr_db: face_psnr,
        });
        Ok(())
    }

    pub fn per_frame(&self) -> &[FrameQuality] {
        &self.per_frame
    }

    pub fn summary(&self) -> QualitySummary {
        let mean = |s: f64, n: u64| if n > 0 { s / n as f64 } else { 0.0 };
        QualitySummary {
            frame_psnr_db: mean(self.frame_sum, self.frame_count),
            face_psnr_db: (self.face_count > 0).then(|| mean(self.face_sum, self.face_count)),
            psnr_frames: self.frame_count,
            face_psnr_frames: self.face_count,
            face_missing_frames: self.face_missing,
            face_region: if self.tracker.is_some() {
                "face-oval polygon of the 468-point mesh on the original frame".into()
            } else {
                "not measured (no face tracker)".into()
            },
            hold_frame_psnr_db: mean(self.hold_frame_sum, self.frame_count),
            hold_face_psnr_db: (self.face_count > 0)
                .then(|| mean(self.hold_face_sum, self.face_count)),
        }
    }
}
