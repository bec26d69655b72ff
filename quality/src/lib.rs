//! # facecodec-quality: how good a decoded video is, one definition for every tool
//!
//! The project's face PSNR (DEVELOPERS.md, "Rules every issue relies on"): per frame,
//! the Y-PSNR over the filled face oval of the 468-point mesh found on the ORIGINAL
//! frame (so it does not depend on what the codec did), capped at 99 dB; the figure of a
//! video is the mean over all frames with a face, frame 0 included. A frame on which
//! the mesh finds no face has no face figure and is left out of the mean (it is counted
//! in `face_missing_frames`). The frame PSNR is the Y-PSNR of the whole frame, the mean
//! over all frames.
//!
//! The decoder, the sweep and the analysis tools all measure through [`QualityMeter`];
//! the decoder library itself does not depend on this crate (it would pull in the face
//! networks).

use candide::quality::{masked_sse, psnr, psnr_from_sse};
use candide::Frame;
use facecodec_facemesh::{face_oval_mask, FaceTracker, TrackerOptions};
use facecodec_video::VideoFormat;
use serde::{Deserialize, Serialize};

/// The one error type of the quality crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum QualityError {
    #[error("face mesh: {0}")]
    FaceMesh(#[from] facecodec_facemesh::FaceMeshError),
    #[error("frame {index}: the decoded frame is {decoded_width}x{decoded_height}, the original {width}x{height}")]
    FrameSize {
        index: u64,
        decoded_width: usize,
        decoded_height: usize,
        width: usize,
        height: usize,
    },
    #[error("frame {index}: this meter measures with the caller's masks (add_masked)")]
    MaskExpected { index: u64 },
    #[error("frame {index}: a face mask of {mask} pels for a frame of {pixels}")]
    MaskSize {
        index: u64,
        mask: usize,
        pixels: usize,
    },
}

/// The face region of original frames: the filled face oval of the 468-point mesh.
pub struct FaceRegion {
    tracker: FaceTracker,
}

impl FaceRegion {
    /// Loads the face networks for video of `format` (its pixel aspect and siting).
    pub fn new(format: &VideoFormat) -> Result<FaceRegion, QualityError> {
        Ok(FaceRegion {
            tracker: FaceTracker::new(TrackerOptions {
                format: *format,
                ..TrackerOptions::default()
            })?,
        })
    }

    /// The face-oval mask of an original frame (255 inside), or None when the mesh finds
    /// no face on it.
    pub fn mask(&mut self, original: &Frame) -> Result<Option<Vec<u8>>, QualityError> {
        Ok(self.find(original)?.map(|f| f.mask))
    }

    /// The face found on an original frame: its 468 landmarks and its mask.
    pub fn find(&mut self, original: &Frame) -> Result<Option<FoundFace>, QualityError> {
        let Some(face) = self.tracker.track(original)? else {
            return Ok(None);
        };
        let mask = face_oval_mask(&face.landmarks, original.width(), original.height());
        Ok(mask.iter().any(|&v| v != 0).then_some(FoundFace {
            landmarks: face.landmarks,
            mask,
        }))
    }
}

/// A face on an original frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FoundFace {
    /// The 468 mesh landmarks, frame pixels.
    pub landmarks: Vec<glam::DVec3>,
    /// The filled face oval, 255 inside, one byte per pel.
    pub mask: Vec<u8>,
}

/// One frame's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameQuality {
    pub index: u64,
    pub frame_psnr_db: f64,
    /// None: no face found on the original frame.
    pub face_psnr_db: Option<f64>,
}

/// A video's figures (`decode --stats`, sweeps).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QualitySummary {
    /// Mean Y-PSNR over all frames, whole frame, dB.
    pub frame_psnr_db: f64,
    /// Mean face Y-PSNR over the frames with a face, dB (None: no face on any frame, or
    /// not measured).
    pub face_psnr_db: Option<f64>,
    /// The face Y-PSNR of all face pixels of all those frames pooled (one MSE), dB.
    pub face_psnr_pooled_db: Option<f64>,
    /// Frames measured (all of them, frame 0 included).
    pub psnr_frames: u64,
    /// Frames with a face (those in the face figures).
    pub face_psnr_frames: u64,
    /// Frames on which the mesh found no face.
    pub face_missing_frames: u64,
    /// Frames with a face whose face PSNR is below 15 dB (a broken face).
    pub face_frames_below_15_db: u64,
    pub face_region: String,
    /// Baseline: the same figures for decoded frame 0 shown all along (what a codec
    /// that sends no parameters would give).
    pub hold_frame_psnr_db: f64,
    pub hold_face_psnr_db: Option<f64>,
}

/// Where the face masks come from.
enum Masks {
    /// Found by the meter on each original frame.
    Mesh(FaceRegion),
    /// Given by the caller with each frame ([`QualityMeter::add_masked`]): the same
    /// [`FaceRegion`] masks, found once and shared by many decodes of one original.
    Given,
    /// No face figures.
    Unmeasured,
}

/// Accumulates the figures frame by frame, decoded against original.
pub struct QualityMeter {
    masks: Masks,
    per_frame: Vec<FrameQuality>,
    frame_sum: f64,
    face_sum: f64,
    face_count: u64,
    face_sse: f64,
    face_pixels: usize,
    face_missing: u64,
    below_15: u64,
    /// Decoded frame 0, for the still-picture baseline.
    first: Option<Frame>,
    hold_frame_sum: f64,
    hold_face_sum: f64,
}

impl QualityMeter {
    /// With the face region (loads the face networks).
    pub fn new(format: &VideoFormat) -> Result<QualityMeter, QualityError> {
        Ok(QualityMeter::with_masks(Masks::Mesh(FaceRegion::new(
            format,
        )?)))
    }

    /// Without a face region: the face figures stay None.
    pub fn frame_only() -> QualityMeter {
        QualityMeter::with_masks(Masks::Unmeasured)
    }

    /// With face masks the caller found with a [`FaceRegion`] on the originals and
    /// passes to [`QualityMeter::add_masked`] (a sweep decodes one original many times).
    pub fn given_masks() -> QualityMeter {
        QualityMeter::with_masks(Masks::Given)
    }

    fn with_masks(masks: Masks) -> QualityMeter {
        QualityMeter {
            masks,
            per_frame: Vec::new(),
            frame_sum: 0.0,
            face_sum: 0.0,
            face_count: 0,
            face_sse: 0.0,
            face_pixels: 0,
            face_missing: 0,
            below_15: 0,
            first: None,
            hold_frame_sum: 0.0,
            hold_face_sum: 0.0,
        }
    }

    /// Adds frame `index` (decoded vs original).
    pub fn add(
        &mut self,
        index: u64,
        decoded: &Frame,
        original: &Frame,
    ) -> Result<FrameQuality, QualityError> {
        let mask = match &mut self.masks {
            Masks::Mesh(r) => r.mask(original)?,
            Masks::Given => return Err(QualityError::MaskExpected { index }),
            Masks::Unmeasured => None,
        };
        self.add_masked(index, decoded, original, mask.as_deref())
    }

    /// Adds frame `index` with the face mask of its original (None: no face on it), as
    /// [`FaceRegion::mask`] found it. A meter made by [`QualityMeter::frame_only`]
    /// ignores the mask.
    pub fn add_masked(
        &mut self,
        index: u64,
        decoded: &Frame,
        original: &Frame,
        mask: Option<&[u8]>,
    ) -> Result<FrameQuality, QualityError> {
        let measured = !matches!(self.masks, Masks::Unmeasured);
        let mask = mask.filter(|_| measured);
        if let Some(m) = mask.filter(|m| m.len() != original.y.data.len()) {
            return Err(QualityError::MaskSize {
                index,
                mask: m.len(),
                pixels: original.y.data.len(),
            });
        }
        if (decoded.width(), decoded.height()) != (original.width(), original.height()) {
            return Err(QualityError::FrameSize {
                index,
                decoded_width: decoded.width(),
                decoded_height: decoded.height(),
                width: original.width(),
                height: original.height(),
            });
        }
        let first = self.first.get_or_insert_with(|| decoded.clone());
        let (d, o) = (&decoded.y.data, &original.y.data);
        let frame_psnr = psnr(d, o);
        self.frame_sum += frame_psnr;
        self.hold_frame_sum += psnr(&first.y.data, o);
        let face_psnr = match mask {
            Some(m) => {
                let (sse, n) = masked_sse(d, o, m);
                let v = psnr_from_sse(sse, n);
                self.face_sse += sse;
                self.face_pixels += n;
                self.face_sum += v;
                self.face_count += 1;
                if v < 15.0 {
                    self.below_15 += 1;
                }
                let (hold_sse, hold_n) = masked_sse(&first.y.data, o, m);
                self.hold_face_sum += psnr_from_sse(hold_sse, hold_n);
                Some(v)
            }
            None => {
                if measured {
                    self.face_missing += 1;
                }
                None
            }
        };
        let q = FrameQuality {
            index,
            frame_psnr_db: frame_psnr,
            face_psnr_db: face_psnr,
        };
        self.per_frame.push(q.clone());
        Ok(q)
    }

    pub fn per_frame(&self) -> &[FrameQuality] {
        &self.per_frame
    }

    pub fn summary(&self) -> QualitySummary {
        let frames = self.per_frame.len() as u64;
        let mean = |s: f64, n: u64| if n > 0 { s / n as f64 } else { 0.0 };
        let faces = self.face_count > 0;
        QualitySummary {
            frame_psnr_db: mean(self.frame_sum, frames),
            face_psnr_db: faces.then(|| mean(self.face_sum, self.face_count)),
            face_psnr_pooled_db: faces.then(|| psnr_from_sse(self.face_sse, self.face_pixels)),
            psnr_frames: frames,
            face_psnr_frames: self.face_count,
            face_missing_frames: self.face_missing,
            face_frames_below_15_db: self.below_15,
            face_region: if !matches!(self.masks, Masks::Unmeasured) {
                "face-oval polygon of the 468-point mesh on each original frame".into()
            } else {
                "not measured (no face region)".into()
            },
            hold_frame_psnr_db: mean(self.hold_frame_sum, frames),
            hold_face_psnr_db: faces.then(|| mean(self.hold_face_sum, self.face_count)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_figures_count_every_frame_and_cap_at_99() {
        let mut m = QualityMeter::frame_only();
        let a = Frame::filled(8, 8, 100, 128, 128);
        let b = Frame::filled(8, 8, 110, 128, 128);
        assert_eq!(m.add(0, &a, &a).unwrap().frame_psnr_db, 99.0);
        let q = m.add(1, &b, &a).unwrap();
        let expected = 10.0 * (255.0f64 * 255.0 / 100.0).log10();
        assert!((q.frame_psnr_db - expected).abs() < 1e-9);
        let s = m.summary();
        assert_eq!(s.psnr_frames, 2);
        assert!((s.frame_psnr_db - (99.0 + expected) / 2.0).abs() < 1e-9);
        assert_eq!(s.face_psnr_db, None);
        assert_eq!(s.face_missing_frames, 0);
        // Decoded frame 0 (= the original) shown all along would be perfect here.
        assert_eq!(s.hold_frame_psnr_db, 99.0);
        assert!(m.add(2, &Frame::filled(4, 4, 0, 0, 0), &a).is_err());
    }

    #[test]
    fn given_masks_measure_inside_them_and_count_frames_without_one() {
        let mut m = QualityMeter::given_masks();
        let original = Frame::filled(8, 8, 100, 128, 128);
        let mut decoded = original.clone();
        // Wrong outside the left half only: the face (the left half) is perfect.
        for y in 0..8 {
            for x in 4..8 {
                decoded.y.data[y * 8 + x] = 0;
            }
        }
        let mask: Vec<u8> = (0..64).map(|i| if i % 8 < 4 { 255 } else { 0 }).collect();
        let q = m.add_masked(0, &decoded, &original, Some(&mask)).unwrap();
        assert_eq!(q.face_psnr_db, Some(99.0));
        assert!(q.frame_psnr_db < 20.0);
        assert_eq!(
            m.add_masked(1, &decoded, &original, None)
                .unwrap()
                .face_psnr_db,
            None
        );
        let s = m.summary();
        assert_eq!((s.face_psnr_frames, s.face_missing_frames), (1, 1));
        assert!(matches!(
            m.add_masked(2, &decoded, &original, Some(&mask[..10])),
            Err(QualityError::MaskSize {
                mask: 10,
                pixels: 64,
                ..
            })
        ));
        assert!(matches!(
            m.add(3, &decoded, &original),
            Err(QualityError::MaskExpected { index: 3 })
        ));
        // A frame-only meter ignores masks.
        let mut f = QualityMeter::frame_only();
        assert_eq!(
            f.add_masked(0, &decoded, &original, Some(&mask))
                .unwrap()
                .face_psnr_db,
            None
        );
        assert_eq!(f.summary().face_missing_frames, 0);
    }
}
