//! One calibrated stream, sans-IO: the header, the reference texture, and per frame
//! motion analysis → parameter vector → rate control → packets. The [`crate::Encoder`]
//! opens it once the face is calibrated and drives it.

use crate::analysis::TrackingEvent;
use crate::analysis::{estimator, AnalysisSetup, FrameAnalysis, MotionEstimator};
use crate::config::{texture_budget_bytes, EncoderConfig};
use crate::mouth::MouthColour;
use crate::packet::{EncodedPacket, PacketKind};
use crate::stats::EncodeStats;
use crate::EncoderError;
use candide::{Camera, FaceState, Frame, Model};
use facecodec_protocol::texture_codec;
use facecodec_protocol::{
    decode_patch, decode_texture, encode_patch, encode_texture, Header, Packet, PacketConfig,
    ParameterEncoder, RateConfig, RateController, ReferenceTexture, TexturePatch, MAX_STEP_INDEX,
};
use facecodec_protocol::{POSE_COUNT, SIGNATURE_LEN};
use facecodec_synthesis::{
    coded_state, parameter_vector, state_from_parameters, Plausibility, Synthesizer,
};
use std::collections::VecDeque;

/// Bytes a ReferenceTexture packet adds around the JPEG data (type, length, frame
/// index, codec, CRC), rounded up.
const TEXTURE_PACKET_OVERHEAD: usize = 32;

/// The highest JPEG quality (1..=95) whose texture fits `budget` bytes, by bisection
/// (the JPEG grows with the quality); quality 1 when nothing fits.
pub fn texture_within_budget(frame: &Frame, budget: usize) -> Result<(u8, Vec<u8>), EncoderError> {
    match highest_quality_within(budget, |q| encode_texture(frame, q))? {
        Some(best) => Ok(best),
        None => Ok((1, encode_texture(frame, 1)?)),
    }
}

/// The highest JPEG quality (1..=95) whose data from `encode` fits `budget` bytes, by
/// bisection; None when not even quality 1 fits.
fn highest_quality_within(
    budget: usize,
    encode: impl Fn(u8) -> facecodec_protocol::Result<Vec<u8>>,
) -> Result<Option<(u8, Vec<u8>)>, EncoderError> {
    let (mut lo, mut hi) = (1u8, 95u8);
    let mut best = None;
    while lo <= hi {
        let q = lo + (hi - lo) / 2;
        let data = encode(q)?;
        if data.len() <= budget {
            best = Some((q, data));
            lo = q + 1;
        } else {
            hi = q - 1;
        }
    }
    Ok(best)
}

/// The patch at the finest step (SPEC §4.2's step index, by bisection: the data shrink
/// as the step grows) whose data fit `budget` bytes; None when not even the coarsest
/// does.
fn finest_patch_within(
    patch: &TexturePatch,
    budget: usize,
) -> Result<Option<Vec<u8>>, EncoderError> {
    let (mut lo, mut hi) = (0u8, MAX_STEP_INDEX);
    let mut best = None;
    while lo <= hi {
        let index = lo + (hi - lo) / 2;
        let data = encode_patch(patch, index)?;
        if data.len() <= budget {
            best = Some(data);
            if index == 0 {
                break;
            }
            hi = index - 1;
        } else {
            lo = index + 1;
        }
    }
    Ok(best)
}

/// Squared luma error of `picture` against `frame` over the patch's rectangle.
fn box_squared_error(frame: &Frame, picture: &Frame, patch: &TexturePatch) -> f64 {
    let (w, h) = patch.size();
    let mut sum = 0.0;
    for row in patch.y..patch.y + h {
        let start = row * frame.width() + patch.x;
        let a = &frame.y.data[start..start + w];
        let b = &picture.y.data[start..start + w];
        sum += a
            .iter()
            .zip(b)
            .map(|(&a, &b)| {
                let d = a as f64 - b as f64;
                d * d
            })
            .sum::<f64>();
    }
    sum
}

/// The luma PSNR of a squared error summed over a patch's rectangle.
fn box_psnr(squared_error: f64, patch: &TexturePatch) -> f64 {
    let (w, h) = patch.size();
    let mse = squared_error / (w * h).max(1) as f64;
    10.0 * (255.0 * 255.0 / mse.max(1e-3)).log10()
}

/// Frames between two looks at the decoder's picture (a render each).
const PATCH_PROBE_FRAMES: u64 = 4;

/// How much better (dB) the other reference must show the face for a switch.
const REFERENCE_SWITCH_DB: f64 = 0.5;

/// Frames to wait after a patch that was not worth sending.
const PATCH_RETRY_FRAMES: u64 = 15;

/// Margin around the face's box that a patch covers, in parts of the box: the skirt
/// reaches 20 % past the outline, and the face oval lies inside the outline.
const PATCH_MARGIN: f64 = 0.12;

/// Cameras equal up to rounding (a calibration file's JSON may be 1 ulp off).
pub fn same_camera(a: &Camera, b: &Camera) -> bool {
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * x.abs().max(y.abs()).max(1.0);
    close(a.fx, b.fx)
        && close(a.fy, b.fy)
        && close(a.j0, b.j0)
        && close(a.i0, b.i0)
        && close(a.d, b.d)
}

/// The header of a stream (camera, shape, base state from the calibration, and the
/// quantiser steps that cost every parameter the same face MSE: by its motion, the
/// eyes closing by its picture of `reference`).
pub fn build_header(
    model: &Model,
    config: &EncoderConfig,
    camera: &Camera,
    calibration: &FaceState,
    reference: &Frame,
) -> Result<Header, EncoderError> {
    let f = &config.format;
    let units = &config.units;
    let mut h = Header::new(model, f.width as u32, f.height as u32, f.fps, units);
    h.pixel_aspect = f.pixel_aspect;
    h.chroma_siting = f.siting;
    h.camera = *camera;
    h.model_scale = calibration.pose.scale;
    h.shape = calibration.shape.iter().map(|&v| v as f32).collect();
    h.base = parameter_vector(model, calibration, units);
    h.quant =
        crate::quantiser::equal_motion_table(model, camera, calibration, units, f.width as u32)?;
    crate::quantiser::weigh_closing_lids(model, &mut h, reference)?;
    h.frame_count = config
        .frame_count
        .and_then(|n| u32::try_from(n).ok())
        .filter(|&n| n < u32::MAX);
    Ok(h)
}

/// After a loss of the face, the mouth's colour is neither measured nor sent for this
/// long (seconds).
const MOUTH_SETTLE_SECONDS: f64 = 2.0;

/// After a loss of the face, no texture patch for this long (seconds): a patch becomes
/// the picture every later frame is drawn from, and one made on a fit that has not
/// settled paints its misfit into all of them (foreman_cif's patch at frame 176, four
/// frames after a loss, drew dark eye holes and a red mouth on frames 177-186).
const PATCH_SETTLE_SECONDS: f64 = 1.0;

/// Most a head turns between two frames (radians; 17°, 500°/s at 30 fps): a fit that
/// jumps further has lost the face.
const MAX_TURN_PER_FRAME: f64 = 0.3;
/// Most the face's size changes between two frames (the factor).
const MAX_SIZE_STEP: f64 = 1.25;
/// Most the face moves between two frames, as a fraction of the frame width.
const MAX_SHIFT_PER_FRAME: f64 = 0.25;

/// The parameter packets' target: what the texture patches leave of the rate.
fn parameter_target(config: &EncoderConfig) -> f64 {
    config.bitrate_bps - patch_rate(config)
}

/// The patches' rate: their share of the target above the parameters' floor.
fn patch_rate(config: &EncoderConfig) -> f64 {
    let t = &config.texture_updates;
    t.share * (config.bitrate_bps - t.parameter_floor_bps).max(0.0)
}

/// The largest patch, bits: `patch_bytes`, or at high rates what the patches' rate
/// brings in a second (fewer, finer patches: each new reference is one more resampling).
fn patch_cap_bits(config: &EncoderConfig) -> f64 {
    (config.texture_updates.patch_bytes as f64 * 8.0).max(patch_rate(config))
}

/// The patches' bits in any 10-s window: their rate + 10 %.
fn patch_window_limit(config: &EncoderConfig) -> f64 {
    1.1 * patch_rate(config) * 10.0
}

/// A re-fit after a loss that brings a new reference texture: its state (at the
/// stream's shape and scale) and whether the texture is a recovery texture (SPEC §6.1).
#[derive(Debug, Clone)]
struct PendingReference {
    fit: FaceState,
    recovery: bool,
}

/// The largest sum of bits over any window of `window` consecutive frame slots.
#[derive(Debug, Clone)]
struct WindowMeter {
    window: u64,
    /// (slot, bits, the limit in force then) of the slots in the current window, oldest
    /// first: a window is held to the highest limit in force during it (the target of a
    /// call can change).
    slots: VecDeque<(u64, u64, f64)>,
    sum: u64,
    max: u64,
    limit: f64,
    violations: u64,
}

impl WindowMeter {
    fn new(window: u64, limit: f64) -> WindowMeter {
        WindowMeter {
            window: window.max(1),
            slots: VecDeque::new(),
            sum: 0,
            max: 0,
            limit,
            violations: 0,
        }
    }

    /// Bits in the window that ends at `slot` (the slots before it that are still in).
    fn sum_at(&self, slot: u64) -> u64 {
        self.slots
            .iter()
            .filter(|&&(s, _, _)| s + self.window > slot)
            .map(|&(_, b, _)| b)
            .sum()
    }

    /// `bits` in `slot` (slots never go back).
    fn add(&mut self, slot: u64, bits: u64) {
        while let Some(&(s, b, _)) = self.slots.front() {
            if s + self.window > slot {
                break;
            }
            self.sum -= b;
            self.slots.pop_front();
        }
        match self.slots.back_mut() {
            Some((s, b, _)) if *s == slot => *b += bits,
            _ => self.slots.push_back((slot, bits, self.limit)),
        }
        self.sum += bits;
        self.max = self.max.max(self.sum);
        let limit = self.slots.iter().map(|s| s.2).fold(self.limit, f64::max);
        if bits > 0 && self.sum as f64 > limit {
            self.violations += 1;
        }
    }
}

pub(crate) struct Stream {
    model: Model,
    config: EncoderConfig,
    header: Header,
    params: ParameterEncoder,
    rate: RateController,
    estimator: Box<dyn MotionEstimator>,
    camera: Camera,
    /// The coded calibration whose frame is the reference texture.
    reference_state: FaceState,
    frames: u64,
    header_bytes: u64,
    texture_bytes: u64,
    /// Of `texture_bytes`, the face's refinement (codec 4).
    texture_refinement_bytes: u64,
    recalibration_texture_bytes: u64,
    texture_quality: u8,
    stream_bytes: u64,
    lost_frames: u64,
    recalibrations: u64,
    mesh_shown_frames: u64,
    recalibration_textures: u64,
    missing_frames: u64,
    residual_sum: f64,
    largest_packet: u64,
    /// Every byte after the start-up texture, by slot (SPEC §6.1's 10-s rule).
    all_bytes: WindowMeter,
    recovery_texture_bytes: u64,
    /// Slot of the last recovery texture (one per 10 s at most).
    last_recovery: Option<u64>,
    /// The last parameter vector coded (a missing slot repeats it, skipped).
    last_parameters: Vec<f32>,
    /// The last vector of a well-tracked frame: held while the face is lost.
    last_good: Vec<f32>,
    /// Whether the previous frame was tracked well (the jump check compares with it).
    previous_good: bool,
    /// SPEC §5.5's bounds for the current base state.
    bounds: Plausibility,
    /// A new reference texture to send with the next frame.
    pending_reference: Option<PendingReference>,
    /// Tracking packets waiting for room in the 2-s window: (first frame, lost).
    tracking_signals: VecDeque<(u64, bool)>,
    reconstructed: Vec<(u64, Vec<f32>)>,
    keep_reconstructed: bool,
    /// The decoder's synthesis, mirrored: the reference it holds, to draw what it
    /// draws (closed loop: a patch is the residual against that picture).
    synth: Synthesizer,
    /// Texture-update bits by slot (SPEC §6.2: at most 1.1 × the patch rate × 10 s in
    /// every 10-s window).
    patch_meter: WindowMeter,
    /// Patch budget built up, bits (1.1 × the patch rate a second, one patch at most).
    patch_tokens: f64,
    /// Face-box luma PSNR of the decoder's picture of the reference's own frame: a
    /// patch is due when the pictures fall far below it.
    reference_psnr: [f64; 2],
    reference_switches: u64,
    /// Restarts sent (UseReference with restart: a receiver joined or lost its way).
    restarts: u64,
    /// The slot of the last patch sent.
    last_patch_slot: Option<u64>,
    /// A Refresh was asked for: the next frame goes back to reference 0.
    back_to_whole_texture: bool,
    /// No patch is tried before this slot (the last one tried was not worth it).
    patch_retry_at: u64,
    patch_bytes: u64,
    patches: u64,
    /// The new references' pictures (frame, picture), kept with the reconstructed values.
    reference_pictures: Vec<(u64, Frame)>,
    /// The mouth's interior colour the frames show, and the one in force (SPEC §4.9).
    mouth: MouthColour,
    /// This frame's pixels of the decoder's flat mouth fill.
    mouth_pixels: Vec<usize>,
    /// The last frame slot analysis lost the face.
    last_lost_slot: Option<u64>,
    finished: Option<EncodeStats>,
}

impl Stream {
    /// Opens the stream on its reference frame: the Header and the ReferenceTexture
    /// packets go to `out`.
    pub(crate) fn new(
        model: Model,
        config: EncoderConfig,
        camera: Camera,
        calibration: &FaceState,
        reference: &Frame,
        out: &mut VecDeque<EncodedPacket>,
    ) -> Result<Stream, EncoderError> {
        for &u in &config.units {
            if model.auv_position(u).is_none() {
                return Err(EncoderError::MissingUnit(u.name()));
            }
        }
        let calibration = coded_state(&model, calibration, &config.units);
        let header = build_header(&model, &config, &camera, &calibration, reference)?;
        header.validate()?;
        let fps = config.format.fps_f64();
        let mut packets = PacketConfig::frames(config.frames_per_packet());
        packets.max_packet_bytes = Some(config.max_packet_bytes);
        let params = ParameterEncoder::new(&header, packets)?;
        let mut rate_config = RateConfig::new(parameter_target(&config), fps);
        rate_config.anchor_packet_ends = config.anchor_packet_ends;
        let rate = RateController::new(rate_config);
        let estimator = estimator(
            config.estimator,
            AnalysisSetup {
                model: model.clone(),
                camera,
                reference: reference.clone(),
                calibration: calibration.clone(),
                units: config.units.clone(),
            },
        )?;
        let model_for_synthesis = model.clone();
        let mut stream = Stream {
            last_parameters: header.base.clone(),
            last_good: header.base.clone(),
            previous_good: true,
            pending_reference: None,
            tracking_signals: VecDeque::new(),
            bounds: Plausibility::new(
                &camera,
                config.format.width,
                config.format.height,
                &header.base,
                &config.units,
            ),
            model,
            header: header.clone(),
            params,
            rate,
            estimator,
            camera,
            reference_state: calibration,
            frames: 0,
            header_bytes: SIGNATURE_LEN as u64,
            texture_bytes: 0,
            texture_refinement_bytes: 0,
            recalibration_texture_bytes: 0,
            texture_quality: 0,
            stream_bytes: SIGNATURE_LEN as u64,
            lost_frames: 0,
            recalibrations: 0,
            mesh_shown_frames: 0,
            recalibration_textures: 0,
            missing_frames: 0,
            residual_sum: 0.0,
            largest_packet: 0,
            all_bytes: WindowMeter::new(
                (10.0 * fps).round() as u64,
                1.1 * config.bitrate_bps * 10.0,
            ),
            recovery_texture_bytes: 0,
            last_recovery: None,
            reconstructed: Vec::new(),
            keep_reconstructed: false,
            synth: Synthesizer::new(model_for_synthesis, &header)?,
            patch_meter: WindowMeter::new((10.0 * fps).round() as u64, patch_window_limit(&config)),
            // Half a patch to start with: the first one comes as soon as the face has
            // changed (the start-up frames decay fastest), the rate stays near the target
            // on a short clip too.
            patch_tokens: 0.5 * patch_cap_bits(&config),
            reference_psnr: [f64::NAN; 2],
            reference_switches: 0,
            restarts: 0,
            last_patch_slot: None,
            back_to_whole_texture: false,
            patch_retry_at: 0,
            patch_bytes: 0,
            patches: 0,
            mouth: MouthColour::new(header.fps_f64(), candide::MOUTH_INTERIOR_YUV),
            mouth_pixels: Vec::new(),
            last_lost_slot: None,
            reference_pictures: Vec::new(),
            finished: None,
            config,
        };
        let n = stream.emit(Packet::Header(Box::new(header)), out)?;
        stream.header_bytes += n;
        let start_state = stream.reference_state.clone();
        let (n, texture) = stream.write_texture(reference, &start_state, false, false, out)?;
        stream.texture_bytes = n;
        stream.synth.set_texture(texture)?;
        Ok(stream)
    }

    pub(crate) fn header(&self) -> &Header {
        &self.header
    }

    /// A Refresh as soon as the rate allows. `always_restart`: a receiver that joins
    /// has the whole texture, not the last patch: both ends go back to it (SPEC §4.8).
    /// Else (a loss) only if a patch was made lately, which the receiver may have lost.
    pub(crate) fn request_refresh(&mut self, always_restart: bool) {
        self.rate.request_refresh();
        let lately = (crate::LOSS_REPORT_SECONDS * self.config.format.fps_f64()).ceil() as u64;
        let recent_patch = self
            .last_patch_slot
            .is_some_and(|p| self.frames <= p.saturating_add(lately));
        if always_restart || recent_patch {
            self.back_to_whole_texture = true;
        }
    }

    pub(crate) fn set_bitrate(&mut self, bps: f64) {
        self.config.bitrate_bps = bps;
        self.rate.set_target_bps(parameter_target(&self.config));
        self.all_bytes.limit = 1.1 * bps * 10.0;
        self.patch_meter.limit = patch_window_limit(&self.config);
    }

    pub(crate) fn set_max_packet_bytes(&mut self, bytes: usize) {
        self.config.max_packet_bytes = bytes;
        self.params.set_max_packet_bytes(Some(bytes));
    }

    pub(crate) fn frames(&self) -> u64 {
        self.frames
    }

    pub(crate) fn keep_reconstructed(&mut self, keep: bool) {
        self.keep_reconstructed = keep;
    }

    pub(crate) fn take_reconstructed(&mut self) -> Vec<(u64, Vec<f32>)> {
        std::mem::take(&mut self.reconstructed)
    }

    pub(crate) fn take_reference_pictures(&mut self) -> Vec<(u64, Frame)> {
        std::mem::take(&mut self.reference_pictures)
    }

    /// Frames a packet: its bytes, its slot, whether it must arrive. Packets after the
    /// start-up texture count in the 10-s windows, unless `apart` (a recovery texture).
    fn emit_as(
        &mut self,
        packet: Packet,
        apart: bool,
        out: &mut VecDeque<EncodedPacket>,
    ) -> Result<u64, EncoderError> {
        let data = packet.to_bytes()?;
        let n = data.len() as u64;
        // The header and the start-up texture come before `texture_bytes` is set.
        if self.texture_bytes > 0 && !apart {
            self.all_bytes.add(self.frames, n * 8);
        }
        self.stream_bytes += n;
        self.largest_packet = self.largest_packet.max(n);
        let kind = PacketKind::of(&packet).ok_or_else(|| {
            EncoderError::Settings("the encoder made a packet of no known kind".into())
        })?;
        out.push_back(EncodedPacket {
            kind,
            reliable: kind.must_arrive() || data.len() > self.config.max_packet_bytes,
            packet,
            data,
            frame: self.frames,
        });
        Ok(n)
    }

    fn emit(
        &mut self,
        packet: Packet,
        out: &mut VecDeque<EncodedPacket>,
    ) -> Result<u64, EncoderError> {
        self.emit_as(packet, false, out)
    }

    /// Sends `frame` as the reference texture at the chosen quality, or the best that
    /// fits the budget, its face refined (codec 4) with `texture_face_share` of it;
    /// returns the packets' bytes and the texture the decoder decodes. `at_frame`: taken
    /// at the decoded state of this frame (codec 2), not the base's. `face`: the state
    /// the texture shows (where its face's box is).
    fn write_texture(
        &mut self,
        frame: &Frame,
        face: &FaceState,
        apart: bool,
        at_frame: bool,
        out: &mut VecDeque<EncodedPacket>,
    ) -> Result<(u64, Frame), EncoderError> {
        let budget = texture_budget_bytes(frame.width(), frame.height());
        let face_box = match self.config.texture_quality {
            None if self.config.texture_face_share > 0.0 => self.face_box(face)?,
            _ => None,
        };
        let (q, data) = match self.config.texture_quality {
            Some(q) => (q, encode_texture(frame, q)?),
            None => {
                let share = if face_box.is_some() {
                    self.config.texture_face_share
                } else {
                    0.0
                };
                // The budget counts the whole packet: leave room for its framing.
                let jpeg_budget = ((1.0 - share) * budget as f64) as usize;
                texture_within_budget(frame, jpeg_budget.saturating_sub(TEXTURE_PACKET_OVERHEAD))?
            }
        };
        if self.texture_bytes == 0 {
            // The start-up texture's (`texture_bytes` is its size).
            self.texture_quality = q;
        }
        let mut decoded = decode_texture(&data, frame.width(), frame.height())?;
        let frame_index = self.frames;
        let mut n = self.emit_as(
            Packet::ReferenceTexture(ReferenceTexture {
                codec: if at_frame {
                    texture_codec::JPEG_PLANES_AT_FRAME
                } else {
                    texture_codec::JPEG_PLANES
                },
                frame_index,
                data,
            }),
            apart,
            out,
        )?;
        if let Some((x, y, w, h)) = face_box {
            let refinement = TexturePatch::between(frame, &decoded, x, y, w, h)?;
            let room = (budget as u64).saturating_sub(n + TEXTURE_PACKET_OVERHEAD as u64);
            if let Some(data) = finest_patch_within(&refinement, room as usize)? {
                // What the decoder adds: the coded residual, not the exact one.
                decode_patch(
                    &data,
                    frame.width(),
                    frame.height(),
                    self.header.deblocks_patches(),
                )?
                .apply(&mut decoded)?;
                let refinement_bytes = self.emit_as(
                    Packet::ReferenceTexture(ReferenceTexture {
                        codec: texture_codec::RESIDUAL_REFINEMENT,
                        frame_index,
                        data,
                    }),
                    apart,
                    out,
                )?;
                if self.texture_bytes == 0 {
                    self.texture_refinement_bytes = refinement_bytes;
                }
                n += refinement_bytes;
            }
        }
        Ok((n, decoded))
    }

    /// Analyses and codes the next frame slot.
    /// `seen`: a face-mesh fit of this frame (made while the face was lost): where a
    /// plausible one is, the analysis starts from it, and it is shown instead of the last
    /// good face when the analysis cannot track the frame.
    pub(crate) fn push(
        &mut self,
        frame: &Frame,
        seen: Option<&FaceState>,
        out: &mut VecDeque<EncodedPacket>,
    ) -> Result<(FrameAnalysis, Vec<f32>), EncoderError> {
        if let Some(pending) = self.pending_reference.take() {
            return self.push_reference(frame, pending, out);
        }
        // Also when the rate leaves patches nothing now: reference 1 may be kept from
        // before, and the next patch must mean the same at both ends.
        if std::mem::take(&mut self.back_to_whole_texture)
            && (patch_rate(&self.config) > 0.0 || self.synth.has_reference(1))
        {
            // A receiver that lost a patch's frame skipped it and every one after: a
            // restart (SPEC §4.8) puts both ends back on reference 0, in step.
            self.send_use_reference(0, true, out)?;
            self.synth.forget_patched_reference()?;
            self.reference_psnr[1] = f64::NAN;
        }
        // A plausible face the mesh saw while the face was lost is where this frame's
        // analysis starts: the analysis draws it better than the fit itself (foreman_cif
        // +0.09-0.13 dB at 300-1000 bit/s), and finds a face that came back far from where
        // it was held (a_face_seen_while_lost_is_where_the_analysis_starts).
        let seen = seen
            .map(|fit| {
                let state = self.stream_state(fit);
                let v = self.coded_vector(&state);
                (state, v)
            })
            .filter(|(_, v)| self.bounds.contains(v));
        if let Some((state, _)) = &seen {
            self.estimator.set_state(state.clone());
        }
        let mut analysis = self.estimator.analyse(frame)?;
        if analysis.residual.is_finite() {
            self.residual_sum += analysis.residual;
        }
        let mut x = self.coded_vector(&analysis.state);
        let implausible = self.implausibility(&x);
        if analysis.event.is_none() {
            analysis.event = implausible.clone();
        }
        if analysis.event.is_some() {
            self.lost_frames += 1;
            self.last_lost_slot = Some(self.frames);
            // The decoder holds the last good face rather than draw a lost fit; a fit
            // that is no face restarts the tracker from it too.
            x.clone_from(&self.last_good);
            match seen {
                // The mesh saw a plausible face: show it, and track on from it.
                Some((state, v)) => {
                    self.estimator.set_state(state);
                    self.last_good.clone_from(&v);
                    x = v;
                    self.mesh_shown_frames += 1;
                }
                None if implausible.is_some() => self.estimator.reset(self.state_of(&x)),
                None => {}
            }
            self.previous_good = false;
        } else {
            self.last_good.clone_from(&x);
            let steady = self.previous_good;
            self.observe_mouth(frame, &x)?;
            self.previous_good = true;
            if steady {
                if let Some(budget) = self.patch_budget(frame, &x, out)? {
                    if let Some(decoded) = self.push_with_patch(frame, &x, budget, out)? {
                        self.last_good = decoded;
                        self.send_tracking_signals(out)?;
                        self.send_mouth_colour(out)?;
                        self.frames += 1;
                        self.last_parameters.clone_from(&x);
                        return Ok((analysis, x));
                    }
                }
            }
        }
        self.rate.encode(&mut self.params, &x)?;
        self.drain(out)?;
        self.send_tracking_signals(out)?;
        self.send_mouth_colour(out)?;
        self.frames += 1;
        self.last_parameters.clone_from(&x);
        Ok((analysis, x))
    }

    /// The mouth's interior (SPEC §4.9): measured on this well-tracked frame where the
    /// decoder fills the opening flat, except while the track settles after a loss (a
    /// recalibration, its bits): the opening may not be the mouth's yet.
    fn observe_mouth(&mut self, frame: &Frame, x: &[f32]) -> Result<(), EncoderError> {
        if !self.config.mouth_colour || self.mouth_settling() {
            return Ok(());
        }
        self.synth
            .mouth_interior_pixels(x, &mut self.mouth_pixels)?;
        self.mouth.observe(frame, &self.mouth_pixels);
        Ok(())
    }

    /// Within [`MOUTH_SETTLE_SECONDS`] of the last loss of the face.
    fn mouth_settling(&self) -> bool {
        self.settling(MOUTH_SETTLE_SECONDS)
    }

    /// Within `seconds` of the last loss of the face.
    fn settling(&self, seconds: f64) -> bool {
        let settle = (seconds * self.header.fps_f64()).round() as u64;
        self.last_lost_slot
            .is_some_and(|lost| self.frames < lost + settle)
    }

    /// Once this frame is coded: the colour, if it has moved, from the next frame on (so
    /// that every picture of a frame is drawn in one colour at both ends), when this
    /// slot's 2-s window of parameter packets has room (SPEC §6.1).
    fn send_mouth_colour(&mut self, out: &mut VecDeque<EncodedPacket>) -> Result<(), EncoderError> {
        if self.mouth_settling() {
            return Ok(());
        }
        let from = self.frames + 1;
        let Some(colour) = self.mouth.due(from) else {
            return Ok(());
        };
        let packet = Packet::MouthInterior {
            frame_index: from,
            colour,
        };
        let bits = packet.to_bytes()?.len() as f64 * 8.0;
        if bits > self.rate.room_for_extra(&self.params) {
            return Ok(());
        }
        let n = self.emit(packet, out)?;
        self.rate.record_extra(n * 8);
        self.synth.set_mouth_interior(colour);
        self.mouth.sent(from, colour);
        Ok(())
    }

    /// Why `x` (its AUs clamped) is no plausible face: a pose outside SPEC §5.5's
    /// bounds, or (after a well-tracked frame) further from it than a head moves in one
    /// frame.
    fn implausibility(&self, x: &[f32]) -> Option<TrackingEvent> {
        const NAMES: [&str; POSE_COUNT] = ["θh", "θv", "θr", "th", "tv", "tr"];
        if let Some(k) = self.bounds.first_outside(x) {
            let name = match NAMES.get(k) {
                Some(n) => n.to_string(),
                None => self
                    .config
                    .units
                    .get(k - POSE_COUNT)
                    .map_or("an AU", |u| u.name())
                    .to_string(),
            };
            return Some(TrackingEvent::Implausible {
                what: format!("{name} = {} is past its bound", x[k]),
            });
        }
        if !self.previous_good {
            return None;
        }
        let last = &self.last_good;
        let turn = (0..3)
            .map(|k| (x[k] - last[k]).abs() as f64)
            .fold(0.0, f64::max);
        let d = self.camera.d;
        let (z, z_last) = (d - x[5] as f64, d - last[5] as f64);
        let size = z_last / z;
        let shift = (self.camera.fx * (x[3] as f64 / z - last[3] as f64 / z_last))
            .hypot(self.camera.fy * (x[4] as f64 / z - last[4] as f64 / z_last));
        let width = self.config.format.width as f64;
        let what = if turn > MAX_TURN_PER_FRAME {
            format!("it turned {:.0}° in one frame", turn.to_degrees())
        } else if !(1.0 / MAX_SIZE_STEP..=MAX_SIZE_STEP).contains(&size) {
            format!("its size changed {size:.2}× in one frame")
        } else if shift > MAX_SHIFT_PER_FRAME * width {
            format!("it moved {shift:.0} pels in one frame")
        } else {
            return None;
        };
        Some(TrackingEvent::Implausible { what })
    }

    /// Tells the decoder that from `frame` on the face is lost (`lost`: it is shown the
    /// last good face, or the mesh's fit) or tracked again (SPEC §4.7). The packet goes
    /// at the first frame whose 2-s window of parameter packets has room for it.
    pub(crate) fn signal_tracking(
        &mut self,
        frame: u64,
        lost: bool,
        out: &mut VecDeque<EncodedPacket>,
    ) -> Result<(), EncoderError> {
        self.tracking_signals.push_back((frame, lost));
        self.send_tracking_signals(out)
    }

    fn send_tracking_signals(
        &mut self,
        out: &mut VecDeque<EncodedPacket>,
    ) -> Result<(), EncoderError> {
        while let Some(&(frame_index, lost)) = self.tracking_signals.front() {
            let packet = Packet::Tracking { frame_index, lost };
            let bits = packet.to_bytes()?.len() as f64 * 8.0;
            if bits > self.rate.room_for_extra(&self.params) {
                break;
            }
            self.tracking_signals.pop_front();
            let n = self.emit(packet, out)?;
            self.rate.record_extra(n * 8);
        }
        Ok(())
    }

    /// Whether a new texture now would be a recovery texture (SPEC §6.1: the face lost
    /// for over a second, none in the last 10 s), counted apart from the windows.
    pub(crate) fn recovery_texture_allowed(&self, lost_frames: u64) -> bool {
        let fps = self.config.format.fps_f64();
        let ten_seconds = (10.0 * fps).round() as u64;
        lost_frames > fps.ceil() as u64
            && self
                .last_recovery
                .is_none_or(|s| self.frames >= s + ten_seconds)
    }

    /// Whether a new texture of the start-up budget fits the 10-s windows of all bytes
    /// now (SPEC §6.1) with the next 10 s at the rate of the last: at high targets
    /// (20 000 bit/s on a calm face) it does; at 300-2000 bit/s it never does, and a new
    /// texture waits for a loss of over a second (a recovery texture, counted apart).
    pub(crate) fn texture_fits_window(&self) -> bool {
        let (w, h) = (self.config.format.width, self.config.format.height);
        let texture_bits = texture_budget_bytes(w, h) as f64 * 8.0;
        let recent = self.all_bytes.sum_at(self.frames) as f64;
        2.0 * recent + texture_bits <= self.all_bytes.limit
    }

    /// A face-mesh fit as a state of this stream: its coded AUs only, at the stream's
    /// shape and scale.
    fn stream_state(&self, fit: &FaceState) -> FaceState {
        self.with_stream_geometry(&coded_state(&self.model, fit, &self.config.units))
    }

    /// The parameter vector an encoder codes for a state: AUs at their plausible bounds
    /// (SPEC §5.5).
    fn coded_vector(&self, state: &FaceState) -> Vec<f32> {
        let mut x = parameter_vector(&self.model, state, &self.config.units);
        self.bounds.clamp_units(&mut x);
        x
    }

    /// A fit (with its own shape and scale) as a state of this stream's shape and
    /// scale m: the same rotation and AUs, the depth that gives the face the same
    /// projected size (m / (d − tr) = s / (d − tr')), and the shift that keeps its
    /// centre where it was.
    fn with_stream_geometry(&self, fit: &FaceState) -> FaceState {
        let d = self.camera.d;
        let m = self.reference_state.pose.scale;
        let mut s = fit.clone();
        s.shape.clone_from(&self.reference_state.shape);
        let t = fit.pose.translation;
        let fit_distance = d - t.z;
        let distance = m * fit_distance / fit.pose.scale.max(1e-9);
        s.pose.scale = m;
        s.pose.translation.z = d - distance;
        s.pose.translation.x = t.x * distance / fit_distance;
        s.pose.translation.y = t.y * distance / fit_distance;
        s
    }

    /// The state of the last frame whose face was tracked (what the decoder holds while
    /// the face is lost).
    pub(crate) fn last_good_state(&self) -> FaceState {
        self.state_of(&self.last_good)
    }

    /// The tracker's state of a parameter vector (the stream's shape and scale).
    fn state_of(&self, x: &[f32]) -> FaceState {
        state_from_parameters(
            &self.model,
            x,
            &self.config.units,
            &self.reference_state.shape,
            self.reference_state.pose.scale,
        )
    }

    /// A frame slot with no frame (a live source's late frame): sent as skipped, so
    /// the decoder interpolates it.
    pub(crate) fn skip_slot(
        &mut self,
        out: &mut VecDeque<EncodedPacket>,
    ) -> Result<(), EncoderError> {
        let x = self.last_parameters.clone();
        self.rate.skip(&mut self.params, &x)?;
        self.drain(out)?;
        self.frames += 1;
        self.missing_frames += 1;
        Ok(())
    }

    /// A new fit `state` of the next frame (after tracking loss), at the stream's shape
    /// and scale (the person has not changed). Without `new_texture` the reference
    /// texture stays and tracking restarts from the fit; with it, the next frame
    /// becomes the reference texture, taken at its decoded state. No Recalibration
    /// packet either way. `lost_frames`: how long the face was lost: a texture after
    /// more than a second is a recovery texture (SPEC §6.1), counted apart if none came
    /// in the last 10 s.
    pub(crate) fn recalibrate(
        &mut self,
        state: &FaceState,
        new_texture: bool,
        lost_frames: u64,
    ) -> Result<(), EncoderError> {
        if state.shape.len() != self.model.shape_units.len()
            || state.animation.len() != self.model.animation_units.len()
        {
            return Err(EncoderError::Settings(
                "recalibration state does not fit the model".into(),
            ));
        }
        let coded = self.stream_state(state);
        if !new_texture {
            // The person and the texture stay: tracking restarts from the fit. Nothing
            // is sent for it: the next frames code the new state against the prediction
            // at the stream's own precision, like any motion.
            self.estimator.reset(coded.clone());
            let x = parameter_vector(&self.model, &coded, &self.config.units);
            self.last_good.clone_from(&x);
            // The first analysis from the fit (after a loss or a requested re-fit) is not
            // held to it as to a tracked frame: the mesh's fit of a turned head draws it
            // up to 1.4 times larger than the reference texture matches, and rejecting the
            // analysis for that "jump" showed the fit at 13 dB where the analysis gives 19
            // (foreman_cif 149-151).
            self.previous_good = false;
            self.recalibrations += 1;
            return Ok(());
        }
        // A new reference texture: the next frame is coded as a Refresh of the fit (at
        // the stream's shape and scale: no Recalibration packet), and the texture, sent
        // just before it, is taken at its decoded state (SPEC §4.2, codec 2).
        self.pending_reference = Some(PendingReference {
            fit: coded,
            recovery: self.recovery_texture_allowed(lost_frames),
        });
        self.recalibrations += 1;
        Ok(())
    }

    /// The frame becomes the new reference (see [`Self::recalibrate`]).
    fn push_reference(
        &mut self,
        frame: &Frame,
        pending: PendingReference,
        out: &mut VecDeque<EncodedPacket>,
    ) -> Result<(FrameAnalysis, Vec<f32>), EncoderError> {
        let x = self.coded_vector(&pending.fit);
        let slot = self.frames;
        let (n, texture) = self.write_texture(frame, &pending.fit, pending.recovery, true, out)?;
        // A texture sent inside the windows is a texture update: its bits come out of
        // the patches' budget.
        if !pending.recovery {
            self.patch_meter.add(slot, n * 8);
            self.patch_tokens -= n as f64 * 8.0;
        }
        self.recalibration_texture_bytes += n;
        if pending.recovery {
            self.recovery_texture_bytes += n;
            self.last_recovery = Some(slot);
        }
        self.recalibration_textures += 1;
        self.rate.encode_refresh(&mut self.params, &x)?;
        let decoded = self
            .drain(out)?
            .into_iter()
            .find(|(n, _)| *n == slot)
            .map(|(_, v)| v)
            .ok_or_else(|| {
                EncoderError::Settings("the reference frame's Refresh is missing".into())
            })?;
        let state = self.synth.drawn_state(&decoded);
        self.synth.set_reference(texture.clone(), &state)?;
        self.reference_psnr = [f64::NAN; 2];
        if self.keep_reconstructed {
            self.reference_pictures.push((slot, texture));
        }
        self.rebase_estimator(frame, &decoded)?;
        self.last_good.clone_from(&decoded);
        self.previous_good = true;
        self.frames += 1;
        self.last_parameters.clone_from(&x);
        let analysis = FrameAnalysis {
            frame: slot,
            state: pending.fit,
            residual: 0.0,
            event: None,
        };
        Ok((analysis, x))
    }

    /// The tracker's reference becomes what the decoder now draws from: `frame` at its
    /// decoded state `decoded`.
    fn rebase_estimator(&mut self, frame: &Frame, decoded: &[f32]) -> Result<(), EncoderError> {
        self.estimator = estimator(
            self.config.estimator,
            AnalysisSetup {
                model: self.model.clone(),
                camera: self.camera,
                reference: frame.clone(),
                calibration: self.state_of(decoded),
                units: self.config.units.clone(),
            },
        )?;
        Ok(())
    }

    /// Builds up the patch budget by one frame; the bytes a patch may have now, if one
    /// is due (its budget has built up and the 10-s windows have room).
    /// At a probe frame, the decoder's picture is drawn from each reference it keeps
    /// and, if the other one shows the face clearly better, a UseReference packet goes
    /// out (SPEC §4.8): the face back in the start-up pose, or a patch that did not
    /// hold up.
    fn patch_budget(
        &mut self,
        frame: &Frame,
        x: &[f32],
        out: &mut VecDeque<EncodedPacket>,
    ) -> Result<Option<usize>, EncoderError> {
        let t = self.config.texture_updates;
        let rate = patch_rate(&self.config);
        if rate <= 0.0 || self.pending_reference.is_some() {
            return Ok(None);
        }
        let per_frame = 1.1 * rate / self.config.format.fps_f64();
        let cap = patch_cap_bits(&self.config);
        self.patch_tokens = (self.patch_tokens + per_frame).min(cap);
        let room = self.patch_meter.limit - self.patch_meter.sum_at(self.frames) as f64;
        let bytes = (room.min(self.patch_tokens) / 8.0).floor() as usize;
        if !self.frames.is_multiple_of(PATCH_PROBE_FRAMES) {
            return Ok(None);
        }
        let state = self.synth.drawn_state(x);
        let Some(rect) = self.face_box(&state)? else {
            return Ok(None);
        };
        let mut psnr = self.probe_psnr(frame, x, rect)?;
        let current = self.synth.current_reference();
        let other = 1 - current;
        if self.synth.has_reference(other) {
            self.synth.use_reference(other)?;
            let other_psnr = self.probe_psnr(frame, x, rect)?;
            if other_psnr > psnr + REFERENCE_SWITCH_DB {
                self.send_use_reference(other as u8, false, out)?;
                psnr = other_psnr;
            } else {
                self.synth.use_reference(current)?;
            }
        }
        let current = self.synth.current_reference();
        if self.reference_psnr[current].is_nan() {
            // The start-up texture's frame: the first probe stands for it.
            self.reference_psnr[current] = psnr;
        }
        // A switch just sent came out of the same budget.
        let room = self.patch_meter.limit - self.patch_meter.sum_at(self.frames) as f64;
        let bytes = bytes.min((room.min(self.patch_tokens) / 8.0).floor().max(0.0) as usize);
        // While the track settles after a loss, no new picture: switching between the
        // references kept (both made before the loss) is still allowed above.
        if self.frames < self.patch_retry_at
            || bytes < t.min_patch_bytes
            || self.settling(PATCH_SETTLE_SECONDS)
        {
            return Ok(None);
        }
        // Worth a patch: the decoder's picture of this frame (drawn here as it will be
        // there) fell far below the reference's own.
        let drop = self.reference_psnr[current] - psnr;
        let full = self.patch_tokens >= cap && drop >= t.full_drop_db;
        Ok((full || drop >= t.urgent_drop_db).then_some(bytes))
    }

    /// Tells the decoder to draw from `reference` from this frame on (SPEC §4.8), out of
    /// the texture updates' budget; `restart`: reference 1 dropped at both ends.
    fn send_use_reference(
        &mut self,
        reference: u8,
        restart: bool,
        out: &mut VecDeque<EncodedPacket>,
    ) -> Result<(), EncoderError> {
        self.restarts += u64::from(restart);
        let packet = Packet::UseReference {
            frame_index: self.frames,
            reference,
            restart,
        };
        let n = self.emit(packet, out)?;
        self.patch_meter.add(self.frames, n * 8);
        self.patch_tokens -= n as f64 * 8.0;
        self.patch_bytes += n;
        self.reference_switches += 1;
        Ok(())
    }

    /// The face-box luma PSNR of the decoder's picture of `x` (its current reference).
    fn probe_psnr(
        &mut self,
        frame: &Frame,
        x: &[f32],
        rect: (usize, usize, usize, usize),
    ) -> Result<f64, EncoderError> {
        // Only the box's luma is compared: only it is drawn (a third of a render).
        let (x0, y0) = (rect.0 & !1, rect.1 & !1);
        let region = [x0, y0, rect.0 + rect.2 + 1, rect.1 + rect.3 + 1];
        let picture = self.synth.render_luma_in(x, region)?;
        let probe = TexturePatch::between(frame, &picture, rect.0, rect.1, rect.2, rect.3)?;
        Ok(box_psnr(box_squared_error(frame, &picture, &probe), &probe))
    }

    /// Codes the frame `x` (predicted, never skipped) with a texture patch of at most `budget` bytes
    /// (packet included) before it: the residual of `frame` against the decoder's
    /// picture of the frame, over the face's box (SPEC §4.2, codec 3). Returns the
    /// decoded values, or None (nothing sent) when no patch fits.
    fn push_with_patch(
        &mut self,
        frame: &Frame,
        x: &[f32],
        budget: usize,
        out: &mut VecDeque<EncodedPacket>,
    ) -> Result<Option<Vec<f32>>, EncoderError> {
        let slot = self.frames;
        let state = self.synth.drawn_state(x);
        let Some((bx, by, bw, bh)) = self.face_box(&state)? else {
            return Ok(None);
        };
        // The patch is coded against the picture of the frame's decoded values: coded
        // (not skipped), they are known as soon as the frame is, on a copy of the coder.
        let mut refresh = self.params.clone();
        let mut rate = self.rate.clone();
        if rate.encode_anchor(&mut refresh, x)?.is_none() {
            return Ok(None);
        }
        let known = refresh.take_reconstructed();
        let Some(decoded) = known
            .iter()
            .find(|(n, _)| *n == slot)
            .map(|(_, v)| v.clone())
        else {
            return Ok(None);
        };
        let predicted = self.synth.render_for_reference(&decoded)?;
        let residual = TexturePatch::between(frame, &predicted, bx, by, bw, bh)?;
        let data_budget = budget.saturating_sub(TEXTURE_PACKET_OVERHEAD);
        let Some(data) = finest_patch_within(&residual, data_budget)? else {
            return Ok(None);
        };
        let patch = decode_patch(
            &data,
            frame.width(),
            frame.height(),
            self.header.deblocks_patches(),
        )?;
        // What the decoder will draw: the prediction plus the patch (SPEC §4.2's codec 3,
        // as `Synthesizer::patch_reference` does it).
        let mut picture = predicted.clone();
        patch.apply(&mut picture)?;
        let before = box_squared_error(frame, &predicted, &patch);
        let after = box_squared_error(frame, &picture, &patch);
        let gain_db = 10.0 * (before / after.max(1.0)).log10();
        if gain_db < self.config.texture_updates.min_gain_db {
            // Not worth its bits (the warp still shows the face): look again later.
            self.patch_retry_at = slot + PATCH_RETRY_FRAMES;
            return Ok(None);
        }
        let reference_state = self.synth.drawn_state(&decoded);
        self.synth
            .set_patched_reference(picture.clone(), &reference_state)?;
        let n = self.emit(
            Packet::ReferenceTexture(ReferenceTexture {
                codec: texture_codec::RESIDUAL_PATCH,
                frame_index: slot,
                data,
            }),
            out,
        )?;
        self.patch_meter.add(slot, n * 8);
        self.patch_tokens -= n as f64 * 8.0;
        self.patch_bytes += n;
        self.patches += 1;
        self.last_patch_slot = Some(slot);
        // The frame itself, now for real (the same values: the coder is deterministic).
        self.params = refresh;
        self.rate = rate;
        self.drain(out)?;
        if self.keep_reconstructed {
            self.reconstructed.extend(known);
            self.reference_pictures.push((slot, picture));
        }
        self.reference_psnr[1] = box_psnr(after, &patch);
        // The tracker keeps its reference: re-anchoring it on each patched frame
        // inherited that frame's tracking error (foreman_cif lost 2.3 dB at 1000 bit/s).
        Ok(Some(decoded))
    }

    /// The box a patch covers for `state`: the projected face with a margin, in the
    /// frame; None when the face is not in it.
    fn face_box(
        &self,
        state: &FaceState,
    ) -> Result<Option<(usize, usize, usize, usize)>, EncoderError> {
        let face = candide::ShapedFace::new(&self.model, &state.shape)?;
        let points = face.project_positions(&self.camera, state)?;
        let (low, high) = crate::analysis::used_bounds(points.iter(), &self.model.used_vertices);
        let (x0, y0, x1, y1) = (low.x, low.y, high.x, high.y);
        let (w, h) = (
            self.config.format.width as f64,
            self.config.format.height as f64,
        );
        let (mx, my) = ((x1 - x0) * PATCH_MARGIN, (y1 - y0) * PATCH_MARGIN);
        let (x0, y0) = ((x0 - mx).max(0.0), (y0 - my).max(0.0));
        let (x1, y1) = ((x1 + mx).min(w), (y1 + my).min(h));
        if !(x1 - x0 >= 8.0 && y1 - y0 >= 8.0) {
            return Ok(None);
        }
        Ok(Some((
            x0 as usize,
            y0 as usize,
            (x1 - x0).ceil() as usize,
            (y1 - y0).ceil() as usize,
        )))
    }

    /// Emits the packets made; returns the frames whose decoded values became known.
    fn drain(
        &mut self,
        out: &mut VecDeque<EncodedPacket>,
    ) -> Result<Vec<(u64, Vec<f32>)>, EncoderError> {
        for p in self.params.take_packets() {
            self.emit(p, out)?;
        }
        let r = self.params.take_reconstructed();
        if self.keep_reconstructed {
            self.reconstructed.extend(r.iter().cloned());
        }
        Ok(r)
    }

    /// Closes the stream: the last packets (and End when it fits the rate window).
    pub(crate) fn finish(
        &mut self,
        out: &mut VecDeque<EncodedPacket>,
    ) -> Result<EncodeStats, EncoderError> {
        if let Some(s) = &self.finished {
            return Ok(s.clone());
        }
        self.rate.finish(&mut self.params)?;
        self.drain(out)?;
        let stats = self.stats();
        self.finished = Some(stats.clone());
        Ok(stats)
    }

    /// The figures so far (final after `finish`).
    pub(crate) fn stats(&self) -> EncodeStats {
        let report = self.rate.report();
        let fps = self.header.fps_f64();
        let seconds = self.frames as f64 / fps;
        let per_second = |bits: f64| if seconds > 0.0 { bits / seconds } else { 0.0 };
        let after_texture = self.stream_bytes - self.header_bytes - self.texture_bytes;
        EncodeStats {
            frames: self.frames,
            width: self.header.width as usize,
            height: self.header.height as usize,
            fps,
            seconds,
            target_bitrate_bps: self.config.bitrate_bps,
            header_bytes: self.header_bytes,
            texture_bytes: self.texture_bytes,
            texture_quality: self.texture_quality,
            texture_refinement_bytes: self.texture_refinement_bytes,
            recalibration_texture_bytes: self.recalibration_texture_bytes,
            parameter_bits: report.total_bits,
            parameter_bitrate_bps: per_second(report.total_bits as f64),
            total_bytes: self.stream_bytes,
            total_bitrate_bps: per_second(self.stream_bytes as f64 * 8.0),
            after_texture_bitrate_bps: per_second(after_texture as f64 * 8.0),
            coded_frames: report.coded_frames,
            skipped_frames: report.skipped_frames,
            refresh_frames: report.refresh_frames,
            mean_q: report.mean_q,
            max_window_bits: report.max_window_bits,
            window_limit_bits: report.window_limit_bits,
            window_violations: report.window_violations,
            max_window_10s_bits: self.all_bytes.max,
            window_10s_limit_bits: self.all_bytes.limit,
            window_10s_violations: self.all_bytes.violations,
            recovery_texture_bytes: self.recovery_texture_bytes,
            patch_bytes: self.patch_bytes,
            patches: self.patches,
            reference_switches: self.reference_switches,
            reference_restarts: self.restarts,
            mouth_interiors: self.mouth.updates,
            tracking_loss_frames: self.lost_frames,
            recalibrations: self.recalibrations,
            mesh_shown_frames: self.mesh_shown_frames,
            mesh_frames: 0,
            recalibration_textures: self.recalibration_textures,
            frames_before_face: 0,
            missing_frames: self.missing_frames,
            mean_residual: if self.frames > 0 {
                self.residual_sum / self.frames as f64
            } else {
                0.0
            },
            largest_packet_bytes: self.largest_packet,
            max_packet_bytes: self.config.max_packet_bytes as u64,
            encode_fps: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::WindowMeter;

    #[test]
    fn window_meter_finds_the_largest_window() {
        let mut m = WindowMeter::new(3, 25.0);
        for (slot, bits) in [(0, 10), (0, 5), (1, 0), (2, 10), (3, 1), (5, 20), (6, 1)] {
            m.add(slot, bits);
        }
        // Slots 0..=2 hold 25; 3..=5 hold 21; 4..=6 hold 21.
        assert_eq!(m.max, 25);
        assert_eq!(m.violations, 0);
        m.add(7, 10);
        assert_eq!(m.max, 31, "slots 5..=7");
        assert_eq!(m.violations, 1);
    }
}
