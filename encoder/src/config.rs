//! What a user chooses for an encode.

use crate::analysis::EstimatorKind;
use crate::calibration::{Calibration, ReinitOptions};
use crate::EncoderError;
use candide::Auv;
use facecodec_protocol::{PacketConfig, MAX_FRAMES_PER_PACKET, MIN_PACKET_BYTES};
use facecodec_video::VideoFormat;

/// The lowest `--bitrate` the rate control can hold within +10 % (measured: the framing
/// of one packet a second and a Refresh every 10 s leave too little below it).
pub const MIN_BITRATE_BPS: f64 = 200.0;
/// The highest `--bitrate` accepted: above it every parameter is sent at its finest step
/// already (about 2 kbit/s), so a larger target changes nothing.
pub const MAX_BITRATE_BPS: f64 = 100_000.0;
/// The default maximum packet size: what fits a QUIC datagram on any Internet path
/// (1200-byte minimum MTU of QUIC, less its headers).
pub const DEFAULT_MAX_PACKET_BYTES: usize = 1100;

/// Everything an [`crate::Encoder`] needs to know before the first frame.
#[derive(Debug, Clone, PartialEq)]
pub struct EncoderConfig {
    /// The frames that will be sent (size, rate, pixel aspect, chroma siting).
    pub format: VideoFormat,
    /// Target bit rate, bit/s ([`MIN_BITRATE_BPS`]..=[`MAX_BITRATE_BPS`]; the design range
    /// is 300-2000). SPEC §6.1 says what it bounds: the rate control holds the parameter
    /// packets within it in every 2-s window; the 10-s windows of all bytes after the
    /// start-up texture (recalibration textures too) are measured and reported.
    pub bitrate_bps: f64,
    /// JPEG quality of the reference texture, 1..=100; None: the highest quality whose
    /// texture fits [`texture_budget_bytes`].
    pub texture_quality: Option<u8>,
    /// Of that budget, the share that refines the face (SPEC §4.2.2, codec 4: a
    /// residual over the face's box, added to the JPEG of the whole frame), 0..=0.9;
    /// 0: the whole budget for the JPEG. Face PSNR counts the face only, and the JPEG
    /// spends most of its bytes on the background. Unused with `texture_quality`.
    pub texture_face_share: f64,
    /// Animation units analysed and sent, in parameter order.
    pub units: Vec<Auv>,
    pub estimator: EstimatorKind,
    /// Number of frames, if known in advance (goes into the header: a decoder that
    /// loses the last packets still outputs every frame).
    pub frame_count: Option<u64>,
    /// Largest packet that may travel as a datagram (bytes, framing included): the
    /// datagram packets (Refresh, Parameters, End) are never larger; a packet that is
    /// (a texture, usually) is marked reliable. At least [`MIN_PACKET_BYTES`].
    pub max_packet_bytes: usize,
    /// A calibration made earlier (no face networks at start-up); None: the encoder
    /// waits for a face and fits the model to it.
    pub calibration: Option<Calibration>,
    /// The re-initialisation policy: when a re-fit after tracking loss may keep the
    /// reference texture, and how long after a calibration the next attempt may come
    /// (one second by default; 0: every frame).
    pub reinit: ReinitOptions,
    /// Queue a [`crate::FrameReport`] per frame (analysed state, parameters sent).
    pub frame_reports: bool,
    /// Seconds of frames per parameter packet; None: by the rate (1 s below 500 bit/s,
    /// ½ s up to 1200, ¼ s above). A frame waits up to this long in the encoder, so it
    /// is most of a live call's delay; each packet costs about 56 bits of framing.
    pub packet_interval_s: Option<f64>,
    /// Never end a packet with a skipped frame when the window allows
    /// ([`facecodec_protocol::RateConfig::anchor_packet_ends`]): no frame waits for the
    /// next packet. On for low delay.
    pub anchor_packet_ends: bool,
    /// Timed frames before the first face: true, the slots from the first frame's time
    /// to the face's are sent as copies of the face frame (the video keeps its length);
    /// false, the stream starts at the face (a live camera: no burst of copies, no delay).
    pub backfill_before_face: bool,
    /// Texture patches after the start-up texture (SPEC §4.2, codec 3): how much of the
    /// rate they get and how large they are.
    pub texture_updates: TextureUpdates,
    /// Send the colour of an open mouth's interior (SPEC §4.9) when the frames show it.
    /// On for files and pipes; off with `encode --send` unless asked, and always off in
    /// `call`: it lifts a loss-free call by 0.57 dB and one at 20 % loss by about
    /// nothing (its concealed frames are off the face), so that the loss costs up to
    /// 2.2 dB against loss-free instead of 1.2-1.3 (README, Calls), although the lossy
    /// call itself is no worse.
    pub mouth_colour: bool,
}

/// The share of `--bitrate` spent on texture patches, and their sizes. Above
/// `parameter_floor_bps` the patches get `share` of the rest (P = share × (target −
/// floor)) and at most 1.1 × P × 10 s in every 10-s window; the parameter packets'
/// rate control runs at target − P (SPEC §6.2: both together within the target + 10 %).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TextureUpdates {
    /// Fraction of the target for patches, 0..=0.9; 0: no patches.
    pub share: f64,
    /// A patch is sent once this many bytes of its budget have built up.
    pub patch_bytes: usize,
    /// Smallest patch worth its packet; a patch that cannot be this small waits.
    pub min_patch_bytes: usize,
    /// The parameters keep this much of the target before patches get a share (below
    /// it the parameters lose more than a patch buys).
    pub parameter_floor_bps: f64,
    /// A patch is sent when its budget is full and the decoder's picture of the face
    /// is this much (dB, face-box luma PSNR) below the reference's own, or at once (with
    /// the budget there is) past `urgent_drop_db`.
    pub full_drop_db: f64,
    pub urgent_drop_db: f64,
    /// A patch is sent only if it lowers the box's luma error by this much (dB) on its
    /// own frame: each new reference is a resampled copy, a little softer than the last.
    pub min_gain_db: f64,
}

impl Default for TextureUpdates {
    fn default() -> Self {
        TextureUpdates {
            // Measured on the six shared sequences at 300/1000/2000 bit/s (shares 0.4,
            // 0.6, 0.8; patches of 150, 250, 400 bytes): the highest median at 1000.
            share: 0.6,
            patch_bytes: 250,
            min_patch_bytes: 80,
            parameter_floor_bps: 300.0,
            full_drop_db: 2.0,
            urgent_drop_db: 4.0,
            min_gain_db: 0.7,
        }
    }
}

impl TextureUpdates {
    /// No patches: the parameters get the whole rate.
    pub fn off() -> Self {
        TextureUpdates {
            share: 0.0,
            ..TextureUpdates::default()
        }
    }
}

impl EncoderConfig {
    /// The defaults for video of `format`: 1000 bit/s, texture within its budget, the
    /// eight tracked AUs, the dense estimator, automatic calibration.
    pub fn new(format: VideoFormat) -> EncoderConfig {
        EncoderConfig {
            format,
            bitrate_bps: 1000.0,
            texture_quality: None,
            texture_face_share: DEFAULT_TEXTURE_FACE_SHARE,
            units: Auv::TRACKED.to_vec(),
            estimator: EstimatorKind::Dense,
            frame_count: None,
            max_packet_bytes: DEFAULT_MAX_PACKET_BYTES,
            calibration: None,
            reinit: ReinitOptions {
                // At most one re-fit a second: a face-mesh run is 10-30 ms.
                min_gap_frames: format.fps_f64().ceil() as u64,
                ..ReinitOptions::default()
            },
            frame_reports: false,
            packet_interval_s: None,
            anchor_packet_ends: false,
            backfill_before_face: true,
            texture_updates: TextureUpdates::default(),
            mouth_colour: true,
        }
    }

    /// Frames per parameter packet (at least 1).
    pub fn frames_per_packet(&self) -> u32 {
        let fps = self.format.fps_f64();
        match self.packet_interval_s {
            Some(s) => ((s * fps).round() as u32).clamp(1, MAX_FRAMES_PER_PACKET as u32),
            None => PacketConfig::for_rate(self.bitrate_bps, fps).frames_per_packet,
        }
    }

    /// Checks the settings; every error is a sentence naming the setting.
    pub fn validate(&self) -> Result<(), EncoderError> {
        let b = self.bitrate_bps;
        if !(b.is_finite() && (MIN_BITRATE_BPS..=MAX_BITRATE_BPS).contains(&b)) {
            return Err(EncoderError::Bitrate {
                bps: b,
                min: MIN_BITRATE_BPS,
                max: MAX_BITRATE_BPS,
            });
        }
        let (w, h) = (self.format.width, self.format.height);
        if !(2..=16_384).contains(&w) || !(2..=16_384).contains(&h) {
            return Err(EncoderError::Settings(format!(
                "frame size {w}x{h} is out of range (2..=16384)"
            )));
        }
        if self.format.fps.0 == 0 || self.format.fps.1 == 0 {
            return Err(EncoderError::Settings(format!(
                "frame rate {}/{} is not a rate",
                self.format.fps.0, self.format.fps.1
            )));
        }
        if self.max_packet_bytes < MIN_PACKET_BYTES {
            return Err(EncoderError::Settings(format!(
                "maximum packet size {} bytes is under the {MIN_PACKET_BYTES} bytes one frame may need",
                self.max_packet_bytes
            )));
        }
        if let Some(s) = self.packet_interval_s {
            let longest = MAX_FRAMES_PER_PACKET as f64 / self.format.fps_f64();
            if !(s.is_finite() && s > 0.0 && s <= longest) {
                return Err(EncoderError::Settings(format!(
                    "packet interval {s} s is not in (0, {longest:.1}] s"
                )));
            }
        }
        let t = &self.texture_updates;
        if !(t.share.is_finite() && (0.0..=0.9).contains(&t.share)) {
            return Err(EncoderError::Settings(format!(
                "texture share {} is not in 0..=0.9",
                t.share
            )));
        }
        if t.min_patch_bytes > t.patch_bytes {
            return Err(EncoderError::Settings(format!(
                "the smallest patch ({} bytes) is larger than the patch size ({} bytes)",
                t.min_patch_bytes, t.patch_bytes
            )));
        }
        if !(0.0..=0.9).contains(&self.texture_face_share) {
            return Err(EncoderError::Settings(format!(
                "the texture's face share {} is not in 0..=0.9",
                self.texture_face_share
            )));
        }
        if let Some(q) = self.texture_quality.filter(|q| !(1..=100).contains(q)) {
            return Err(EncoderError::Settings(format!(
                "texture quality {q} is not in 1..=100"
            )));
        }
        if let Some(c) = &self.calibration {
            if c.frame_size != [w, h] {
                return Err(EncoderError::CalibrationSize {
                    calibrated: (c.frame_size[0], c.frame_size[1]),
                    input: (w, h),
                });
            }
        }
        Ok(())
    }
}

/// The default [`EncoderConfig::texture_face_share`].
pub const DEFAULT_TEXTURE_FACE_SHARE: f64 = 0.4;

/// The start-up texture's budget: 3 KB for a QCIF frame, scaled with the pixel count,
/// 1 KB at least and 8 KB at most (CIF and larger).
pub fn texture_budget_bytes(width: usize, height: usize) -> usize {
    let scaled = 3072.0 * (width * height) as f64 / (176.0 * 144.0);
    scaled.clamp(1024.0, 8192.0) as usize
}
