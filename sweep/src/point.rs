//! One facecodec point: the library's encoder and decoder in-process (the stream the
//! `encode` program would write for the file, decoded as `decode` would), measured on
//! the sequence's own face masks.

use crate::original::Original;
use crate::row::{Row, FACECODEC};
use crate::{Progress, SweepError};
use candide::{Frame, Model};
use facecodec_decoder::{Decoder, Output};
use facecodec_encoder::calibration::mapping_error;
use facecodec_encoder::{Encoder, EncoderConfig, EncoderOutput};
use facecodec_quality::{FrameQuality, QualityMeter, QualitySummary};
use std::time::{Duration, Instant};

/// What one point gives: its row, per-frame figures, and the decoded frames of the
/// contact sheet.
pub struct PointResult {
    pub row: Row,
    pub per_frame: Vec<FrameQuality>,
    /// facecodec: per frame, the tracking error (% IOD; None without a face or state);
    /// empty for the others.
    pub tracking: Vec<Option<f64>>,
    /// (frame index, decoded frame) at the sheet's indices.
    pub sheet: Vec<(u64, Frame)>,
}

/// Work units of one point, for progress: its encode, then its decode.
pub fn work_frames(frames: u64) -> u64 {
    2 * frames
}

/// What a [`Measure`] found.
pub(crate) struct Measured {
    pub(crate) quality: QualitySummary,
    pub(crate) per_frame: Vec<FrameQuality>,
    pub(crate) sheet: Vec<(u64, Frame)>,
}

impl Measured {
    /// The point's result: `row` (its rate, speed and tracking columns) with these
    /// figures, and facecodec's per-frame tracking errors (empty for the others).
    pub(crate) fn into_result(self, mut row: Row, tracking: Vec<Option<f64>>) -> PointResult {
        let q = &self.quality;
        row.face_psnr_db = q.face_psnr_db;
        row.face_psnr_pooled_db = q.face_psnr_pooled_db;
        row.frame_psnr_db = Some(q.frame_psnr_db);
        row.face_frames = Some(q.face_psnr_frames);
        row.frames_below_15_db = Some(q.face_frames_below_15_db);
        PointResult {
            row,
            per_frame: self.per_frame,
            tracking,
            sheet: self.sheet,
        }
    }
}

/// Decoded frames against the original, in order, with the original's masks.
pub(crate) struct Measure<'a> {
    original: &'a Original,
    meter: QualityMeter,
    sheet_indices: &'a [u64],
    sheet: Vec<(u64, Frame)>,
    next: u64,
}

impl<'a> Measure<'a> {
    pub(crate) fn new(original: &'a Original, sheet_indices: &'a [u64]) -> Measure<'a> {
        Measure {
            original,
            meter: QualityMeter::given_masks(),
            sheet_indices,
            sheet: Vec::new(),
            next: 0,
        }
    }

    /// Adds the decoded frame `index`; every index must come once, in order.
    pub(crate) fn add(&mut self, index: u64, decoded: Frame) -> Result<(), SweepError> {
        let frames = self.original.frames.len() as u64;
        if index != self.next {
            return Err(SweepError::FrameOrder {
                index,
                expected: self.next,
            });
        }
        if index >= frames {
            return Err(SweepError::FrameCount {
                decoded: index + 1,
                frames,
            });
        }
        let i = index as usize;
        self.meter.add_masked(
            index,
            &decoded,
            &self.original.frames[i],
            self.original.faces[i].as_ref().map(|f| f.mask.as_slice()),
        )?;
        if self.sheet_indices.contains(&index) {
            self.sheet.push((index, decoded));
        }
        self.next += 1;
        Ok(())
    }

    pub(crate) fn finish(self) -> Result<Measured, SweepError> {
        let frames = self.original.frames.len() as u64;
        if self.next != frames {
            return Err(SweepError::FrameCount {
                decoded: self.next,
                frames,
            });
        }
        Ok(Measured {
            quality: self.meter.summary(),
            per_frame: self.meter.per_frame().to_vec(),
            sheet: self.sheet,
        })
    }
}

pub(crate) fn fps(frames: usize, time: Duration) -> f64 {
    frames as f64 / time.as_secs_f64().max(1e-9)
}

/// The setting column of a facecodec point.
pub fn facecodec_setting(bitrate_bps: f64, texture_share: Option<f64>) -> String {
    match texture_share {
        Some(share) => format!("{bitrate_bps} bit/s, texture share {share}"),
        None => format!("{bitrate_bps} bit/s"),
    }
}

/// What a facecodec point sets; everything else is the library's default.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FacecodecOptions {
    pub bitrate_bps: f64,
    /// `encode --texture-share`: the share of the rate for texture patches.
    pub texture_share: Option<f64>,
}

/// Encodes `original` with the library's defaults (those of `encode FILE --bitrate B`)
/// but for `options`, decodes it, and measures it.
pub fn facecodec(
    original: &Original,
    model: &Model,
    options: FacecodecOptions,
    sheet_indices: &[u64],
    progress: &dyn Progress,
) -> Result<PointResult, SweepError> {
    let bitrate_bps = options.bitrate_bps;
    let mut config = EncoderConfig::new(original.format);
    config.bitrate_bps = bitrate_bps;
    config.frame_count = Some(original.frames.len() as u64);
    // As `encode` does for a file: the frames before the first face are sent as copies.
    config.backfill_before_face = true;
    // The reports say on which frames the encoder ran the face mesh.
    config.frame_reports = true;
    if let Some(share) = options.texture_share {
        config.texture_updates.share = share;
    }
    let mut consulted = vec![false; original.frames.len()];
    let mut stream = facecodec_protocol::signature().to_vec();
    let start = Instant::now();
    let mut encoder = Encoder::new(model.clone(), config)?;
    for frame in &original.frames {
        if progress.stop() {
            return Err(SweepError::Interrupted);
        }
        encoder.send_frame(frame.clone())?;
        while let Some(out) = encoder.receive() {
            take(out, &mut stream, &mut consulted);
        }
        progress.advance(1);
    }
    let stats = encoder.flush()?;
    while let Some(out) = encoder.receive() {
        take(out, &mut stream, &mut consulted);
    }
    let encode_time = start.elapsed();

    let mut measure = Measure::new(original, sheet_indices);
    // Timed like the encode: from making the decoder to its last frame.
    let start = Instant::now();
    let mut decoder = Decoder::new(model.clone());
    let mut decode_time = start.elapsed();
    let mut tracking = Vec::with_capacity(original.frames.len());
    decoder.send_bytes(&stream);
    decoder.end_of_input();
    loop {
        if progress.stop() {
            return Err(SweepError::Interrupted);
        }
        let t = Instant::now();
        let out = decoder.receive()?;
        decode_time += t.elapsed();
        match out {
            Some(Output::Frame(f)) => {
                let face = original
                    .faces
                    .get(f.index as usize)
                    .and_then(Option::as_ref);
                tracking.push(match (face, decoder.state(&f.values)) {
                    // A frame whose landmarks are no face to fit (a tiny IOD) has no figure.
                    (Some(face), Some((state, camera))) => {
                        mapping_error(model, &camera, &state, &face.landmarks)
                            .ok()
                            .map(|e| e.mean_percent)
                    }
                    _ => None,
                });
                measure.add(f.index, f.frame)?;
                progress.advance(1);
            }
            Some(_) => {}
            None => break,
        }
    }
    decoder.outcome()?;
    let measured = measure.finish()?;
    let frames = original.frames.len();
    let tracked = TrackingSummary::of(&tracking);
    let tracker_only: Vec<Option<f64>> = tracking
        .iter()
        .zip(&consulted)
        .map(|(t, &c)| if c { None } else { *t })
        .collect();
    let tracker_only = TrackingSummary::of(&tracker_only);
    let row = Row {
        sequence: original.name.clone(),
        codec: FACECODEC.into(),
        setting: facecodec_setting(bitrate_bps, options.texture_share),
        frames: Some(frames as u64),
        size: original.size(),
        target_bps: Some(bitrate_bps),
        parameter_bps: Some(stats.parameter_bitrate_bps),
        all_in_bps: Some(stats.total_bitrate_bps),
        after_startup_bps: Some(stats.after_texture_bitrate_bps),
        startup_bytes: Some(stats.texture_bytes),
        encode_fps: Some(fps(frames, encode_time)),
        decode_fps: Some(fps(frames, decode_time)),
        windows_over: Some(stats.window_violations + stats.window_10s_violations),
        tracking_error_median_pct: tracked.map(|t| t.median),
        tracking_error_p95_pct: tracked.map(|t| t.p95),
        tracking_error_max_pct: tracked.map(|t| t.max),
        tracking_error_worst_frame: tracked.map(|t| t.worst_frame),
        tracking_error_tracker_only_median_pct: tracker_only.map(|t| t.median),
        tracking_error_tracker_only_p95_pct: tracker_only.map(|t| t.p95),
        tracking_error_tracker_only_max_pct: tracker_only.map(|t| t.max),
        mesh_frames: Some(consulted.iter().filter(|&&c| c).count() as u64),
        ..Row::default()
    };
    Ok(measured.into_result(row, tracking))
}

/// One encoder output: a packet joins the stream, a report says whether the face mesh
/// ran on its frame.
fn take(out: EncoderOutput, stream: &mut Vec<u8>, consulted: &mut [bool]) {
    match out {
        EncoderOutput::Packet(p) => stream.extend_from_slice(&p.data),
        EncoderOutput::Report(r) => {
            if let Some(c) = consulted.get_mut(r.frame as usize) {
                *c = r.consulted_mesh;
            }
        }
        EncoderOutput::Notice(_) => {}
    }
}

/// Median, 95th percentile and largest of the per-frame tracking errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingSummary {
    pub median: f64,
    pub p95: f64,
    pub max: f64,
    pub worst_frame: u64,
}

impl TrackingSummary {
    /// Over the frames that have a figure (nearest-rank percentiles); None: none has.
    pub fn of(per_frame: &[Option<f64>]) -> Option<TrackingSummary> {
        let mut values: Vec<(f64, u64)> = per_frame
            .iter()
            .enumerate()
            .filter_map(|(i, v)| v.filter(|v| v.is_finite()).map(|v| (v, i as u64)))
            .collect();
        values.sort_by(|a, b| a.0.total_cmp(&b.0));
        let rank = |p: f64| {
            let k = ((p * values.len() as f64).ceil() as usize).clamp(1, values.len());
            values[k - 1].0
        };
        let &(max, worst_frame) = values.last()?;
        Some(TrackingSummary {
            median: rank(0.5),
            p95: rank(0.95),
            max,
            worst_frame,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracking_summary_takes_nearest_rank_percentiles_over_the_frames_with_a_figure() {
        assert_eq!(TrackingSummary::of(&[None, None]), None);
        // 1..=20 % on frames 0..20, frame 20 without a figure, frame 21 the worst.
        let mut v: Vec<Option<f64>> = (1..=20).map(|k| Some(k as f64)).collect();
        v.push(None);
        v.push(Some(50.0));
        let t = TrackingSummary::of(&v).unwrap();
        assert_eq!(
            (t.median, t.p95, t.max, t.worst_frame),
            (11.0, 20.0, 50.0, 21)
        );
    }
}
