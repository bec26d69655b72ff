//! The original video beside the decoded one, for the quality figures. It is only for
//! measuring: whatever is wrong with it is a warning and its figures are left out; it
//! never stops the decode.

use candide::Frame;
use facecodec_protocol::Header;
use facecodec_quality::{QualityMeter, QualitySummary};
use facecodec_video::{size_from_name, FileSource, FrameSource, RawOptions, VideoFormat};
use std::path::Path;

/// A decoded video whose best frame is further than this from the reference is not a
/// coding of it (decoded frame 0, the texture, is 25-36 dB from its original).
const SAME_VIDEO_DB: f64 = 18.0;

pub struct Reference {
    name: String,
    source: Option<FileSource>,
    meter: Option<QualityMeter>,
    /// Frames compared, and frames read from the original.
    frames: u64,
    read: u64,
    best_frame_db: f64,
    /// Why the figures are left out (said once, as a warning).
    problem: Option<String>,
}

impl Reference {
    /// Opens the original for a stream of `header`'s format. A raw file takes its size
    /// from its name, else the stream's.
    pub fn open(path: &Path, header: &Header, format: &VideoFormat) -> Reference {
        let name = path.display().to_string();
        let raw = RawOptions {
            size: size_from_name(&name).or(Some((format.width, format.height))),
            fps: (header.fps.0, header.fps.1),
        };
        let mut r = Reference {
            name,
            source: None,
            meter: None,
            frames: 0,
            read: 0,
            best_frame_db: 0.0,
            problem: None,
        };
        match FileSource::open(&r.name.clone(), raw) {
            Ok(s) => {
                let f = s.format();
                if (f.width, f.height) != (format.width, format.height) {
                    r.fail(format!(
                        "it is {}x{}, the stream {}x{}",
                        f.width, f.height, format.width, format.height
                    ));
                } else {
                    match QualityMeter::new(&f) {
                        Ok(m) => r.meter = Some(m),
                        Err(e) => r.fail(e.to_string()),
                    }
                    r.source = Some(s);
                }
            }
            Err(facecodec_video::VideoError::PartialFile { len, frame, .. }) => r.fail(format!(
                "it is {len} bytes, not a whole number of the stream's {frame}-byte frames"
            )),
            Err(e) => r.fail(e.to_string()),
        }
        r
    }

    fn fail(&mut self, why: String) {
        if self.problem.is_none() {
            eprintln!(
                "decode: warning: reference {}: {why}; no quality figures",
                self.name
            );
            self.problem = Some(why);
        }
    }

    /// Compares decoded frame `index` with the original's frame `index` (frames the
    /// stream left out are skipped in the original too).
    pub fn add(&mut self, index: u64, decoded: &Frame) {
        if self.problem.is_some() {
            return;
        }
        if index < self.read {
            return self.fail(format!(
                "the stream starts again at frame {index}: the figures would mix two videos"
            ));
        }
        let (Some(source), Some(meter)) = (&mut self.source, &mut self.meter) else {
            return;
        };
        let mut original = None;
        while self.read <= index {
            match source.next_frame() {
                Ok(Some(f)) => original = Some(f),
                Ok(None) => {
                    let n = self.read;
                    return self.fail(format!("it has only {n} frames, the stream more"));
                }
                Err(facecodec_video::VideoError::PartialFile { len, frame, .. }) => {
                    return self.fail(format!(
                        "it is {len} bytes, not a whole number of the stream's {frame}-byte frames"
                    ))
                }
                Err(e) => return self.fail(e.to_string()),
            }
            self.read += 1;
        }
        let Some(original) = original else {
            return;
        };
        match meter.add(index, decoded, &original) {
            Ok(q) => {
                self.best_frame_db = self.best_frame_db.max(q.frame_psnr_db);
                self.frames += 1;
            }
            Err(e) => self.fail(e.to_string()),
        }
    }

    /// The figures, unless the reference did not match.
    pub fn summary(&mut self, decoded_frames: u64) -> Option<QualitySummary> {
        if self.problem.is_none() && self.frames > 0 && self.best_frame_db < SAME_VIDEO_DB {
            let best = self.best_frame_db;
            self.fail(format!(
                "it does not look like the encoded video (no decoded frame is within \
                 {SAME_VIDEO_DB} dB of it, the best {best:.1} dB), so it is probably the wrong file"
            ));
        }
        if self.problem.is_none() && self.frames < decoded_frames {
            self.fail(format!(
                "only {} of {decoded_frames} frames compared",
                self.frames
            ));
        }
        if self.problem.is_some() {
            return None;
        }
        self.meter.as_ref().map(QualityMeter::summary)
    }
}
