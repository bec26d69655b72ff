//! A sequence read once: its frames and the face on each (the face oval of the 468-point
//! mesh, [`FaceRegion`], and its landmarks), shared by every point measured on it, so that every
//! codec is judged on the same pixels.

use crate::{Progress, SweepError};
use candide::Frame;
use facecodec_quality::{FaceRegion, FoundFace};
use facecodec_video::{FileSource, FrameSource, RawOptions, VideoFormat};
use std::path::{Path, PathBuf};

/// The most a sweep holds of one sequence (frames and masks), bytes.
pub const MAX_SEQUENCE_BYTES: u64 = 4 << 30;

pub struct Original {
    /// The file's stem: what the CSV and the pictures call it.
    pub name: String,
    pub path: PathBuf,
    pub format: VideoFormat,
    pub frames: Vec<Frame>,
    /// Per frame: the face the mesh found (its mask: the face PSNR's region; its
    /// landmarks: where the decoded model's vertices should be), None where it found none.
    pub faces: Vec<Option<FoundFace>>,
}

/// The name a sequence goes by: its file name without the extension.
pub fn name_of(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

fn open(path: &Path) -> Result<FileSource, SweepError> {
    Ok(FileSource::open(
        &path.to_string_lossy(),
        RawOptions::default(),
    )?)
}

/// The format and frame count of a sequence, without reading its frames (for planning
/// and progress).
pub fn probe(path: &Path) -> Result<(VideoFormat, Option<u64>), SweepError> {
    let source = open(path)?;
    Ok((source.format(), source.frame_count()))
}

impl Original {
    /// Reads every frame and finds its face mask.
    pub fn load(path: &Path, progress: &dyn Progress) -> Result<Original, SweepError> {
        let mut source = open(path)?;
        let format = source.format();
        if let Some(n) = source.frame_count() {
            // Frame plus mask: 1.5 + 1 bytes a pel (the landmarks are 11 KB a frame).
            let bytes = n * (format.frame_bytes() as u64 + (format.width * format.height) as u64);
            if bytes > MAX_SEQUENCE_BYTES {
                return Err(SweepError::TooLarge {
                    frames: n,
                    width: format.width,
                    height: format.height,
                    limit_mb: MAX_SEQUENCE_BYTES >> 20,
                });
            }
        }
        let mut region = FaceRegion::new(&format).map_err(SweepError::Quality)?;
        let mut frames = Vec::new();
        let mut faces = Vec::new();
        while let Some(frame) = source.next_frame()? {
            if progress.stop() {
                return Err(SweepError::Interrupted);
            }
            faces.push(region.find(&frame)?);
            frames.push(frame);
            progress.advance(1);
        }
        if frames.is_empty() {
            return Err(SweepError::Empty);
        }
        if faces.iter().all(Option::is_none) {
            return Err(SweepError::NoFace);
        }
        Ok(Original {
            name: name_of(path),
            path: path.to_path_buf(),
            format,
            frames,
            faces,
        })
    }

    pub fn duration_s(&self) -> f64 {
        self.frames.len() as f64 / self.format.fps_f64()
    }

    pub fn size(&self) -> String {
        format!("{}x{}", self.format.width, self.format.height)
    }

    /// `n` frames spread evenly from the first to the last frame with a face.
    pub fn sheet_indices(&self, n: usize) -> Vec<u64> {
        let faces: Vec<u64> = (0..self.faces.len() as u64)
            .filter(|&i| self.faces[i as usize].is_some())
            .collect();
        let (Some(&first), Some(&last)) = (faces.first(), faces.last()) else {
            return Vec::new();
        };
        let n = n.max(1) as u64;
        let mut picked: Vec<u64> = (0..n)
            .map(|k| {
                let target = first + (last - first) * k / (n - 1).max(1);
                // The face frame nearest the even spacing.
                *faces
                    .iter()
                    .min_by_key(|&&f| f.abs_diff(target))
                    .unwrap_or(&first)
            })
            .collect();
        picked.dedup();
        picked
    }
}
