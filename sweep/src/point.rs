//! One facecodec point: the library's encoder and decoder in-process (the stream the
//! `encode` program would write for the file, decoded as `decode` would), measured on
//! the sequence's own face masks.

use crate::original::Original;
use crate::row::{Row, FACECODEC};
use crate::{Progress, SweepError};
use candide::{Frame, Model};
use facecodec_decoder::{Decoder, Output};
use facecodec_encoder::{Encoder, EncoderConfig, EncoderOutput};
use facecodec_quality::{FrameQuality, QualityMeter, QualitySummary};
use std::time::{Duration, Instant};

/// What one point gives: its row, per-frame figures, and the decoded frames of the
/// contact sheet.
pub struct PointResult {
    pub row: Row,
    pub per_frame: Vec<FrameQuality>,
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
    /// The point's result: `row` (its rate and speed columns) with these figures.
    pub(crate) fn into_result(self, mut row: Row) -> PointResult {
        let q = &self.quality;
        row.face_psnr_db = q.face_psnr_db;
        row.face_psnr_pooled_db = q.face_psnr_pooled_db;
        row.frame_psnr_db = Some(q.frame_psnr_db);
        row.face_frames = Some(q.face_psnr_frames);
        row.frames_below_15_db = Some(q.face_frames_below_15_db);
        PointResult {
            row,
            per_frame: self.per_frame,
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
            self.original.masks[i].as_deref(),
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
pub fn facecodec_setting(bitrate_bps: f64) -> String {
    format!("{bitrate_bps} bit/s")
}

/// Encodes `original` at `bitrate_bps` with the library's defaults (those of `encode
/// FILE --bitrate B`), decodes it, and measures it.
pub fn facecodec(
    original: &Original,
    model: &Model,
    bitrate_bps: f64,
    sheet_indices: &[u64],
    progress: &dyn Progress,
) -> Result<PointResult, SweepError> {
    let mut config = EncoderConfig::new(original.format);
    config.bitrate_bps = bitrate_bps;
    config.frame_count = Some(original.frames.len() as u64);
    // As `encode` does for a file: the frames before the first face are sent as copies.
    config.backfill_before_face = true;
    let mut stream = facecodec_protocol::signature().to_vec();
    let start = Instant::now();
    let mut encoder = Encoder::new(model.clone(), config)?;
    for frame in &original.frames {
        if progress.stop() {
            return Err(SweepError::Interrupted);
        }
        encoder.send_frame(frame.clone())?;
        while let Some(out) = encoder.receive() {
            if let EncoderOutput::Packet(p) = out {
                stream.extend_from_slice(&p.data);
            }
        }
        progress.advance(1);
    }
    let stats = encoder.flush()?;
    while let Some(p) = encoder.receive_packet() {
        stream.extend_from_slice(&p.data);
    }
    let encode_time = start.elapsed();

    let mut measure = Measure::new(original, sheet_indices);
    // Timed like the encode: from making the decoder to its last frame.
    let start = Instant::now();
    let mut decoder = Decoder::new(model.clone());
    let mut decode_time = start.elapsed();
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
    let row = Row {
        sequence: original.name.clone(),
        codec: FACECODEC.into(),
        setting: facecodec_setting(bitrate_bps),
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
        ..Row::default()
    };
    Ok(measured.into_result(row))
}
