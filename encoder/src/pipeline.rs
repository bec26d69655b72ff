//! The encode session, sans-IO: frames in, stream bytes out.
//!
//! ```text
//! calibration (camera + FaceState on frame 0)
//!   → Header + ReferenceTexture (frame 0, JPEG planes)
//!   → per frame: motion analysis → parameter vector → RateController → packets
//!   → StreamWriter bytes
//! ```
//!
//! The caller reads frames (see [`crate::source`]) and writes the bytes wherever it
//! likes; [`EncodeSession::finish`] closes the stream and reports [`EncodeStats`].

use crate::analysis::{estimator, AnalysisSetup, EstimatorKind, FrameAnalysis, MotionEstimator};
use crate::source::VideoFormat;
use candide::{Auv, Camera, FaceState, Frame, Model};
use facecodec_protocol::packet::texture_codec;
use facecodec_protocol::{
    encode_texture, EncoderConfig, Header, Packet, ParameterEncoder, RateConfig, RateController,
    ReferenceTexture, StreamWriter, DEFAULT_TEXTURE_QUALITY, POSE_COUNT,
};
use serde::{Deserialize, Serialize};

/// Encode-session errors are the crate's one error type.
pub use crate::EncoderError as PipelineError;

/// What the user chooses.
#[derive(Debug, Clone, PartialEq)]
pub struct EncodeSettings {
    /// Target bit rate of the parameter stream, bit/s.
    pub bitrate_bps: f64,
    /// JPEG quality of the reference texture, 1..=100; None: the highest quality whose
    /// texture fits [`texture_budget_bytes`].
    pub texture_quality: Option<u8>,
    /// Animation units analysed and sent, in parameter order.
    pub units: Vec<Auv>,
    pub estimator: EstimatorKind,
}

impl Default for EncodeSettings {
    fn default() -> Self {
        EncodeSettings {
            bitrate_bps: 1000.0,
            texture_quality: None,
            units: Auv::TRACKED.to_vec(),
            estimator: EstimatorKind::Dense,
        }
    }
}

/// What `--stats` writes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EncodeStats {
    pub frames: u64,
    pub width: usize,
    pub height: usize,
    pub fps: f64,
    pub seconds: f64,
    pub target_bitrate_bps: f64,
    /// Signature + Header packet.
    pub header_bytes: u64,
    /// The ReferenceTexture packet (framing included).
    pub texture_bytes: u64,
    pub texture_quality: u8,
    /// Parameters, Refresh and End packets (framing included).
    pub parameter_bits: u64,
    pub parameter_bitrate_bps: f64,
    /// Every byte of the stream over the sequence's duration.
    pub total_bytes: u64,
    pub total_bitrate_bps: f64,
    pub coded_frames: u64,
    pub skipped_frames: u64,
    pub refresh_frames: u64,
    pub mean_q: f64,
    /// Largest 2-s window of parameter bits, and the cap it must stay under.
    pub max_window_bits: u64,
    pub window_limit_bits: f64,
    pub window_violations: u64,
    /// Frames where analysis reported tracking loss.
    pub tracking_loss_frames: u64,
    /// Recalibrations sent (each with a new reference texture).
    pub recalibrations: u64,
    pub mean_residual: f64,
    /// Frames per second of reading + analysis + coding (set by the caller that timed it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub encode_fps: Option<f64>,
}

/// How a session starts: the model, the format, the calibration on the reference frame.
#[derive(Debug, Clone)]
pub struct SessionSetup {
    pub model: Model,
    pub format: VideoFormat,
    pub camera: Camera,
    /// The state on the reference frame (pose incl. scale, shape, animation).
    pub calibration: FaceState,
    /// Number of frames, if known (goes into the header).
    pub frame_count: Option<u64>,
}

/// One frame's result.
#[derive(Debug, Clone)]
pub struct FrameOutput {
    /// Stream bytes this frame completed (may be empty: packets span frames).
    pub bytes: Vec<u8>,
    pub analysis: FrameAnalysis,
    /// The parameter vector sent for this frame (before quantisation).
    pub parameters: Vec<f32>,
}

/// A running encode.
pub struct EncodeSession {
    model: Model,
    header: Header,
    settings: EncodeSettings,
    writer: StreamWriter,
    encoder: ParameterEncoder,
    rate: RateController,
    estimator: Option<Box<dyn MotionEstimator>>,
    /// Camera and calibration kept until the reference frame arrives.
    camera: Camera,
    calibration: FaceState,
    frames: u64,
    header_bytes: u64,
    texture_bytes: u64,
    /// JPEG quality of the last texture sent.
    texture_quality: u8,
    stream_bytes: u64,
    lost_frames: u64,
    recalibrations: u64,
    residual_sum: f64,
    reconstructed: Vec<(u64, Vec<f32>)>,
    keep_reconstructed: bool,
}

/// Bytes a ReferenceTexture packet adds around the JPEG data (type, length, frame
/// index, codec, CRC), rounded up.
const TEXTURE_PACKET_OVERHEAD: usize = 32;

/// The reference texture's default budget: 3 KB for a QCIF frame, scaled with the
/// pixel count, 1 KB at least and 8 KB at most (CIF and larger).
pub fn texture_budget_bytes(width: usize, height: usize) -> usize {
    let scaled = 3072.0 * (width * height) as f64 / (176.0 * 144.0);
    scaled.clamp(1024.0, 8192.0) as usize
}

/// The highest JPEG quality (1..=95) whose texture fits `budget` bytes, by bisection
/// (the JPEG grows with the quality); quality 1 when nothing fits.
pub fn texture_within_budget(
    frame: &candide::Frame,
    budget: usize,
) -> Result<(u8, Vec<u8>), PipelineError> {
    let (mut lo, mut hi) = (1u8, 95u8);
    let mut best = (1u8, encode_texture(frame, 1)?);
    while lo <= hi {
        let q = lo + (hi - lo) / 2;
        let data = encode_texture(frame, q)?;
        if data.len() <= budget {
            best = (q, data);
            lo = q + 1;
        } else {
            hi = q - 1;
        }
    }
    Ok(best)
}

/// Cameras equal up to rounding (a calibration file's JSON may be 1 ulp off).
pub fn same_camera(a: &Camera, b: &Camera) -> bool {
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * x.abs().max(y.abs()).max(1.0);
    close(a.fx, b.fx)
        && close(a.fy, b.fy)
        && close(a.j0, b.j0)
        && close(a.i0, b.i0)
        && close(a.d, b.d)
}

/// The calibration restricted to the coded units: AUs that are not sent are zero on both
/// sides, so the decoder's picture of the reference is the encoder's.
pub fn coded_state(model: &Model, state: &FaceState, units: &[Auv]) -> FaceState {
    let mut s = state.clone();
    s.animation.iter_mut().for_each(|a| *a = 0.0);
    for &u in units {
        s.set_auv(model, u, state.auv(model, u));
    }
    s
}

/// θh θv θr th tv tr, then the units' values.
pub fn parameter_vector(model: &Model, state: &FaceState, units: &[Auv]) -> Vec<f32> {
    let mut x: Vec<f32> = state.pose.to_array().iter().map(|&v| v as f32).collect();
    x.extend(units.iter().map(|&u| state.auv(model, u) as f32));
    x
}

/// The header for a session (camera, shape, base state from the calibration, and the
/// quantiser steps that cost every parameter the same face MSE).
pub fn build_header(setup: &SessionSetup, units: &[Auv]) -> Result<Header, PipelineError> {
    let f = &setup.format;
    let mut h = Header::new(&setup.model, f.width as u32, f.height as u32, f.fps, units);
    h.pixel_aspect = f.pixel_aspect;
    h.chroma_siting = f.siting;
    h.camera = setup.camera;
    h.model_scale = setup.calibration.pose.scale;
    h.shape = setup.calibration.shape.iter().map(|&v| v as f32).collect();
    h.base = parameter_vector(&setup.model, &setup.calibration, units);
    h.quant = crate::quantiser::equal_motion_table(
        &setup.model,
        &setup.camera,
        &setup.calibration,
        units,
        f.width as u32,
    )?;
    h.frame_count = setup
        .frame_count
        .and_then(|n| u32::try_from(n).ok())
        .filter(|&n| n < u32::MAX);
    Ok(h)
}

impl EncodeSession {
    /// Sends `frame` as the reference texture (a ReferenceTexture packet) at the chosen
    /// quality, or the best that fits the budget.
    fn write_texture(
        &mut self,
        frame: &candide::Frame,
        bytes: &mut Vec<u8>,
    ) -> Result<(), PipelineError> {
        let (q, data) = match self.settings.texture_quality {
            Some(q) => (q, encode_texture(frame, q)?),
            None => {
                // The budget counts the whole packet: leave room for its framing.
                let budget = texture_budget_bytes(frame.width(), frame.height());
                texture_within_budget(frame, budget.saturating_sub(TEXTURE_PACKET_OVERHEAD))?
            }
        };
        self.texture_quality = q;
        let n = self.writer.write_into(
            &Packet::ReferenceTexture(ReferenceTexture {
                codec: texture_codec::JPEG_PLANES,
                frame_index: self.frames,
                data,
            }),
            bytes,
        )?;
        self.texture_bytes += n as u64;
        Ok(())
    }

    /// Starts a session; returns it with the first bytes (signature and Header). The
    /// reference texture is sent with the first frame pushed.
    pub fn new(
        setup: SessionSetup,
        settings: EncodeSettings,
    ) -> Result<(EncodeSession, Vec<u8>), PipelineError> {
        if !(settings.bitrate_bps.is_finite() && settings.bitrate_bps > 0.0) {
            return Err(PipelineError::Settings(format!(
                "bit rate {} must be a positive number",
                settings.bitrate_bps
            )));
        }
        for &u in &settings.units {
            if setup.model.auv_position(u).is_none() {
                return Err(PipelineError::Settings(format!(
                    "the model has no animation unit {}",
                    u.name()
                )));
            }
        }
        let calibration = coded_state(&setup.model, &setup.calibration, &settings.units);
        let setup = SessionSetup {
            calibration,
            ..setup
        };
        let header = build_header(&setup, &settings.units)?;
        header.validate()?;
        let fps = setup.format.fps_f64();
        let encoder =
            ParameterEncoder::new(&header, EncoderConfig::for_rate(settings.bitrate_bps, fps))?;
        let rate = RateController::new(RateConfig::new(settings.bitrate_bps, fps));
        let mut writer = StreamWriter::new();
        let mut bytes = Vec::new();
        writer.write_into(&Packet::Header(Box::new(header.clone())), &mut bytes)?;
        let n = bytes.len() as u64;
        let texture_quality = settings.texture_quality.unwrap_or(DEFAULT_TEXTURE_QUALITY);
        Ok((
            EncodeSession {
                model: setup.model,
                header,
                settings,
                writer,
                encoder,
                rate,
                estimator: None,
                camera: setup.camera,
                calibration: setup.calibration,
                frames: 0,
                header_bytes: n,
                texture_bytes: 0,
                texture_quality,
                stream_bytes: n,
                lost_frames: 0,
                recalibrations: 0,
                residual_sum: 0.0,
                reconstructed: Vec::new(),
                keep_reconstructed: false,
            },
            bytes,
        ))
    }

    pub fn header(&self) -> &Header {
        &self.header
    }

    /// Keep the values the decoder will show (for tests and checksums).
    pub fn keep_reconstructed(&mut self, keep: bool) {
        self.keep_reconstructed = keep;
    }

    /// (frame, values the decoder shows), in frame order, since the last call.
    pub fn take_reconstructed(&mut self) -> Vec<(u64, Vec<f32>)> {
        std::mem::take(&mut self.reconstructed)
    }

    /// Analyses and codes the next frame. The first frame is also the reference texture.
    pub fn push_frame(&mut self, frame: &Frame) -> Result<FrameOutput, PipelineError> {
        let (w, h) = (self.header.width as usize, self.header.height as usize);
        if frame.width() != w || frame.height() != h {
            return Err(PipelineError::StreamFrameSize {
                index: self.frames,
                got_w: frame.width(),
                got_h: frame.height(),
                w,
                h,
            });
        }
        let mut bytes = Vec::new();
        if self.estimator.is_none() {
            self.write_texture(frame, &mut bytes)?;
            self.estimator = Some(estimator(
                self.settings.estimator,
                AnalysisSetup {
                    model: self.model.clone(),
                    camera: self.camera,
                    reference: frame.clone(),
                    calibration: self.calibration.clone(),
                    units: self.settings.units.clone(),
                },
            )?);
        }
        let Some(est) = self.estimator.as_mut() else {
            return Err(PipelineError::Settings("no estimator".into()));
        };
        let analysis = est.analyse(frame)?;
        if analysis.event.is_some() {
            self.lost_frames += 1;
        }
        if analysis.residual.is_finite() {
            self.residual_sum += analysis.residual;
        }
        let mut x = parameter_vector(&self.model, &analysis.state, &self.settings.units);
        // A diverged fit must not stop the stream: hold the base value instead.
        for (k, v) in x.iter_mut().enumerate() {
            if !v.is_finite() || v.abs() > 1e5 {
                *v = self.header.base.get(k).copied().unwrap_or(0.0);
            }
        }
        self.rate.encode(&mut self.encoder, &x)?;
        self.drain(&mut bytes)?;
        self.frames += 1;
        Ok(FrameOutput {
            bytes,
            analysis,
            parameters: x,
        })
    }

    /// A new calibration from the next frame on (after tracking loss): `reference` (the
    /// next frame to be pushed) becomes the new reference texture and `state` the new
    /// base, sent as a Recalibration packet followed by a ReferenceTexture. The camera
    /// is the header's (a Recalibration does not carry one). Returns the bytes.
    pub fn recalibrate(
        &mut self,
        reference: &Frame,
        state: &FaceState,
    ) -> Result<Vec<u8>, PipelineError> {
        let (w, h) = (self.header.width as usize, self.header.height as usize);
        if reference.width() != w || reference.height() != h {
            return Err(PipelineError::StreamFrameSize {
                index: self.frames,
                got_w: reference.width(),
                got_h: reference.height(),
                w,
                h,
            });
        }
        if state.shape.len() != self.model.shape_units.len()
            || state.animation.len() != self.model.animation_units.len()
        {
            return Err(PipelineError::Settings(
                "recalibration state does not fit the model".into(),
            ));
        }
        let coded = coded_state(&self.model, state, &self.settings.units);
        let x = parameter_vector(&self.model, &coded, &self.settings.units);
        let shape: Vec<f32> = coded.shape.iter().map(|&v| v as f32).collect();
        let bits = self
            .encoder
            .recalibrate(coded.pose.scale, &shape, &x, true)?;
        self.rate.record_extra(bits);
        let mut bytes = Vec::new();
        self.drain(&mut bytes)?;
        self.write_texture(reference, &mut bytes)?;
        self.stream_bytes = self.writer.bytes_written();
        self.estimator = Some(estimator(
            self.settings.estimator,
            AnalysisSetup {
                model: self.model.clone(),
                camera: self.camera,
                reference: reference.clone(),
                calibration: coded.clone(),
                units: self.settings.units.clone(),
            },
        )?);
        self.calibration = coded;
        self.recalibrations += 1;
        Ok(bytes)
    }

    /// Frames pushed so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    fn drain(&mut self, bytes: &mut Vec<u8>) -> Result<(), PipelineError> {
        for p in self.encoder.take_packets() {
            self.writer.write_into(&p, bytes)?;
        }
        let r = self.encoder.take_reconstructed();
        if self.keep_reconstructed {
            self.reconstructed.extend(r);
        }
        self.stream_bytes = self.writer.bytes_written();
        Ok(())
    }

    /// Closes the stream: the last packets (and End when it fits the rate window).
    pub fn finish(&mut self) -> Result<(Vec<u8>, EncodeStats), PipelineError> {
        let mut bytes = Vec::new();
        self.rate.finish(&mut self.encoder)?;
        self.drain(&mut bytes)?;
        let report = self.rate.report();
        let fps = self.header.fps_f64();
        let seconds = self.frames as f64 / fps;
        let per_second = |bits: f64| if seconds > 0.0 { bits / seconds } else { 0.0 };
        let stats = EncodeStats {
            frames: self.frames,
            width: self.header.width as usize,
            height: self.header.height as usize,
            fps,
            seconds,
            target_bitrate_bps: self.settings.bitrate_bps,
            header_bytes: self.header_bytes,
            texture_bytes: self.texture_bytes,
            texture_quality: self.texture_quality,
            parameter_bits: report.total_bits,
            parameter_bitrate_bps: per_second(report.total_bits as f64),
            total_bytes: self.stream_bytes,
            total_bitrate_bps: per_second(self.stream_bytes as f64 * 8.0),
            coded_frames: report.coded_frames,
            skipped_frames: report.skipped_frames,
            refresh_frames: report.refresh_frames,
            mean_q: report.mean_q,
            max_window_bits: report.max_window_bits,
            window_limit_bits: report.window_limit_bits,
            window_violations: report.window_violations,
            tracking_loss_frames: self.lost_frames,
            recalibrations: self.recalibrations,
            mean_residual: if self.frames > 0 {
                self.residual_sum / self.frames as f64
            } else {
                0.0
            },
            encode_fps: None,
        };
        Ok((bytes, stats))
    }

    /// The number of parameters per frame (6 pose + units).
    pub fn parameter_count(&self) -> usize {
        POSE_COUNT + self.settings.units.len()
    }
}
