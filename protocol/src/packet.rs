//! Packets and their payloads (SPEC.md §3-4). One packet on the wire is
//!
//! ```text
//! type (1 byte) | payload length (varint, ≤ 4 bytes) | payload | check (CRC-32 or CRC-16, LE)
//! ```
//!
//! with the check computed over type, length and payload. Bit 7 of the type byte is
//! reserved (0); bit 6 selects the 16-bit check for the short periodic packets.

use crate::bytes::{crc16, crc32, parse_varint, ByteReader, ByteWriter, VarintParse};
use crate::error::{ProtocolError, Result};
use crate::quant::{QuantTable, ADAPTIVE_PREDICTOR, MAX_Q, POSE_COUNT};
use candide::{Auv, Camera, ChromaSiting, Model};

/// Stream signature (SPEC.md §2), followed by major and minor version bytes.
pub const MAGIC: [u8; 4] = *b"FCDC";
/// Major version: a decoder refuses any other.
pub const VERSION_MAJOR: u8 = 1;
/// Minor version: additions only (new packet types, trailing payload fields).
pub const VERSION_MINOR: u8 = 7;

/// Packet type bytes (SPEC.md §3, table 1).
pub mod kind {
    pub const HEADER: u8 = 0x01;
    pub const REFERENCE_TEXTURE: u8 = 0x02;
    pub const RECALIBRATION: u8 = 0x03;
    /// Reserved for a later texture update: a whole new reference frame.
    pub const NEW_REFERENCE: u8 = 0x06;
    /// Reserved for a later texture update: a patch of the reference.
    pub const REGION_PATCH: u8 = 0x07;
    pub const REFRESH: u8 = 0x44;
    pub const PARAMETERS: u8 = 0x45;
    pub const END: u8 = 0x48;
    /// Version 1.1: whether the encoder tracks the face from a frame on.
    pub const TRACKING: u8 = 0x49;
    /// Version 1.2: which reference the frames are drawn from, from a frame on.
    pub const USE_REFERENCE: u8 = 0x4A;
    /// Version 1.4: the colour of an open mouth's interior, from a frame on.
    pub const MOUTH_INTERIOR: u8 = 0x4B;
    /// Bit 6: the packet carries CRC-16 instead of CRC-32.
    pub const SHORT_CHECK: u8 = 0x40;
    /// Bit 7: reserved, must be 0.
    pub const RESERVED_BIT: u8 = 0x80;
}

/// Hostile-input limits (SPEC.md §3.2): a length beyond them is a [`ProtocolError::Limit`]
/// and the reader resynchronises instead of waiting for (or allocating) the bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Header, Recalibration, Refresh, Parameters, End and unknown types.
    pub max_small_payload: usize,
    /// ReferenceTexture, NewReference, RegionPatch.
    pub max_texture_payload: usize,
}

impl Default for Limits {
    fn default() -> Limits {
        Limits {
            max_small_payload: 64 * 1024,
            max_texture_payload: 4 * 1024 * 1024,
        }
    }
}

impl Limits {
    pub fn max_payload(&self, kind_byte: u8) -> usize {
        match kind_byte {
            kind::REFERENCE_TEXTURE | kind::NEW_REFERENCE | kind::REGION_PATCH => {
                self.max_texture_payload
            }
            _ => self.max_small_payload,
        }
    }
}

/// Largest frame dimension accepted in a header.
pub const MAX_DIMENSION: u32 = 16_384;
/// Largest number of shape units accepted in a header or recalibration.
pub const MAX_SHAPE_UNITS: usize = 64;
/// Largest number of frames in one Parameters packet.
pub const MAX_FRAMES_PER_PACKET: u64 = 1024;

/// Everything a decoder needs before the first frame (SPEC.md §4.1).
#[derive(Debug, Clone, PartialEq)]
pub struct Header {
    pub width: u32,
    pub height: u32,
    /// Frame rate as (numerator, denominator), both non-zero.
    pub fps: (u32, u32),
    /// Pixel aspect (width / height of one pixel) as (numerator, denominator).
    pub pixel_aspect: (u32, u32),
    pub chroma_siting: ChromaSiting,
    pub camera: Camera,
    /// `candide::Model::fingerprint()` of the encoder's model.
    pub model_fingerprint: u64,
    /// m: pels per model unit (eq. 2).
    pub model_scale: f64,
    /// Shape-unit values u (one per shape unit of the model, 14 for Candide-3).
    pub shape: Vec<f32>,
    /// The animation units coded, in parameter order (parameters 6.. of every vector).
    pub aus: Vec<Auv>,
    /// The state at calibration: θh θv θr th tv tr, then one value per AU of `aus`.
    pub base: Vec<f32>,
    pub quant: QuantTable,
    /// Number of frames, if known when the header was written.
    pub frame_count: Option<u32>,
    /// The stream's minor version, as read and as written ([`Header::new`]: this
    /// library's, [`VERSION_MINOR`]). What a decoder draws follows it (SPEC §4.10: the
    /// eyes of 1.5; §4.2.1: the patches of 1.6), so a header read and written again
    /// keeps it; the adaptive predictor (α = 9, SPEC §5.2) needs 1.7.
    pub minor_version: u8,
}

impl Header {
    /// A header with the default camera for the frame (`Camera::for_frame`), square
    /// pixels, centred chroma, zero shape, a neutral frontal base state and the default
    /// quantiser table.
    pub fn new(model: &Model, width: u32, height: u32, fps: (u32, u32), aus: &[Auv]) -> Header {
        Header {
            width,
            height,
            fps,
            pixel_aspect: (1, 1),
            chroma_siting: ChromaSiting::Center,
            camera: Camera::for_frame(width, height, 1.0),
            model_fingerprint: model.fingerprint(),
            model_scale: 1.0,
            shape: vec![0.0; model.shape_units.len()],
            aus: aus.to_vec(),
            base: vec![0.0; POSE_COUNT + aus.len()],
            quant: QuantTable::default_for(width, aus.len()),
            frame_count: None,
            minor_version: VERSION_MINOR,
        }
    }

    /// Whether each parameter's predictor learns its damping (SPEC §5.2, version 1.7).
    pub fn adapts_prediction(&self) -> bool {
        self.quant.predictor_alpha8 == ADAPTIVE_PREDICTOR
    }

    /// Whether the stream's patches and refinements are deblocked (SPEC §4.2.1, from
    /// version 1.6 on).
    pub fn deblocks_patches(&self) -> bool {
        self.minor_version >= 6
    }

    /// Number of parameters per frame: 6 pose + one per AU.
    pub fn parameter_count(&self) -> usize {
        POSE_COUNT + self.aus.len()
    }

    /// Frames per second as a float.
    pub fn fps_f64(&self) -> f64 {
        self.fps.0 as f64 / self.fps.1.max(1) as f64
    }

    /// Refuses a stream made for another model (SPEC.md §4.1: the fingerprint).
    pub fn check_model(&self, model: &Model) -> Result<()> {
        let local = model.fingerprint();
        if local != self.model_fingerprint {
            return Err(ProtocolError::ModelMismatch {
                stream: self.model_fingerprint,
                local,
            });
        }
        Ok(())
    }

    /// The internal consistency every header must have (also checked on encode).
    pub fn validate(&self) -> Result<()> {
        for (what, v) in [("width", self.width), ("height", self.height)] {
            if v == 0 || v > MAX_DIMENSION {
                return Err(ProtocolError::limit(what, v as u64, MAX_DIMENSION as u64));
            }
        }
        if self.fps.0 == 0 || self.fps.1 == 0 {
            return Err(ProtocolError::invalid(
                "fps",
                "zero numerator or denominator",
            ));
        }
        if self.pixel_aspect.0 == 0 || self.pixel_aspect.1 == 0 {
            return Err(ProtocolError::invalid(
                "pixel aspect",
                "zero numerator or denominator",
            ));
        }
        if self.shape.len() > MAX_SHAPE_UNITS {
            return Err(ProtocolError::limit(
                "shape units",
                self.shape.len() as u64,
                MAX_SHAPE_UNITS as u64,
            ));
        }
        if self.aus.len() > Auv::ALL.len() {
            return Err(ProtocolError::limit(
                "animation units",
                self.aus.len() as u64,
                Auv::ALL.len() as u64,
            ));
        }
        for (i, a) in self.aus.iter().enumerate() {
            if self.aus.iter().take(i).any(|b| b == a) {
                return Err(ProtocolError::invalid(
                    "AU set",
                    format!("AUV{} listed twice", a.number()),
                ));
            }
        }
        let p = self.parameter_count();
        if self.base.len() != p || self.quant.base_steps.len() != p {
            return Err(ProtocolError::invalid(
                "header",
                format!(
                    "{p} parameters but {} base values and {} quantiser steps",
                    self.base.len(),
                    self.quant.base_steps.len()
                ),
            ));
        }
        if self
            .quant
            .base_steps
            .iter()
            .any(|s| !(s.is_finite() && *s > 0.0))
        {
            return Err(ProtocolError::invalid(
                "quantiser step",
                "every step must be finite and > 0",
            ));
        }
        if self.quant.predictor_alpha8 == ADAPTIVE_PREDICTOR {
            if self.minor_version < 7 {
                return Err(ProtocolError::invalid(
                    "predictor",
                    "the adaptive predictor is version 1.7's",
                ));
            }
        } else if self.quant.predictor_alpha8 > 8 {
            return Err(ProtocolError::invalid(
                "predictor",
                "alpha above 8/8 and not the adaptive predictor (9)",
            ));
        }
        let cam = &self.camera;
        let floats = [cam.fx, cam.fy, cam.j0, cam.i0, cam.d, self.model_scale];
        if floats.iter().any(|v| !v.is_finite())
            || self.shape.iter().chain(&self.base).any(|v| !v.is_finite())
        {
            return Err(ProtocolError::invalid("header", "non-finite number"));
        }
        Ok(())
    }

    fn write(&self, w: &mut ByteWriter) {
        w.u8(VERSION_MAJOR);
        w.u8(self.minor_version);
        w.varint(self.width as u64);
        w.varint(self.height as u64);
        w.varint(self.fps.0 as u64);
        w.varint(self.fps.1 as u64);
        w.varint(self.pixel_aspect.0 as u64);
        w.varint(self.pixel_aspect.1 as u64);
        w.u8(siting_code(self.chroma_siting));
        let c = &self.camera;
        for v in [c.fx, c.fy, c.j0, c.i0, c.d] {
            w.f64(v);
        }
        w.u64_le(self.model_fingerprint);
        w.f64(self.model_scale);
        w.u8(self.shape.len() as u8);
        for &s in &self.shape {
            w.f32(s);
        }
        w.u8(self.aus.len() as u8);
        for a in &self.aus {
            w.u8(a.number() as u8);
        }
        for &b in &self.base {
            w.f32(b);
        }
        w.u8(self.quant.predictor_alpha8);
        for &s in &self.quant.base_steps {
            w.f32(s);
        }
        w.varint(self.frame_count.map_or(0, |n| n as u64 + 1));
    }

    fn read(r: &mut ByteReader) -> Result<Header> {
        let major = r.u8("version")?;
        let minor = r.u8("version")?;
        if major != VERSION_MAJOR {
            return Err(ProtocolError::UnsupportedVersion {
                major,
                minor,
                supported: VERSION_MAJOR,
            });
        }
        let dim = MAX_DIMENSION as u64;
        let width = r.varint_max("width", dim)? as u32;
        let height = r.varint_max("height", dim)? as u32;
        let big = u32::MAX as u64;
        let fps = (
            r.varint_max("fps", big)? as u32,
            r.varint_max("fps", big)? as u32,
        );
        let pixel_aspect = (
            r.varint_max("pixel aspect", big)? as u32,
            r.varint_max("pixel aspect", big)? as u32,
        );
        let chroma_siting = match r.u8("chroma siting")? {
            0 => ChromaSiting::Center,
            1 => ChromaSiting::Left,
            2 => ChromaSiting::TopLeft,
            other => {
                return Err(ProtocolError::invalid(
                    "chroma siting",
                    format!("code {other}"),
                ))
            }
        };
        let camera = Camera {
            fx: r.f64("camera fx")?,
            fy: r.f64("camera fy")?,
            j0: r.f64("camera j0")?,
            i0: r.f64("camera i0")?,
            d: r.f64("camera d")?,
        };
        let model_fingerprint = r.u64_le("model fingerprint")?;
        let model_scale = r.f64("model scale")?;
        let shape = read_f32s(r, MAX_SHAPE_UNITS, "shape units")?;
        let au_count = r.u8("AU count")? as usize;
        if au_count > Auv::ALL.len() {
            return Err(ProtocolError::limit(
                "AU count",
                au_count as u64,
                Auv::ALL.len() as u64,
            ));
        }
        let mut aus = Vec::with_capacity(au_count);
        for _ in 0..au_count {
            let n = r.u8("AUV number")?;
            let auv = Auv::from_number(n as u32)
                .ok_or_else(|| ProtocolError::invalid("AU set", format!("no AUV{n}")))?;
            aus.push(auv);
        }
        let p = POSE_COUNT + au_count;
        let mut base = Vec::with_capacity(p);
        for _ in 0..p {
            base.push(r.f32("base state")?);
        }
        let predictor_alpha8 = r.u8("predictor")?;
        let mut base_steps = Vec::with_capacity(p);
        for _ in 0..p {
            base_steps.push(r.f32("quantiser step")?);
        }
        let frame_count = match r.varint_max("frame count", u32::MAX as u64 + 1)? {
            0 => None,
            n => Some((n - 1) as u32),
        };
        // Trailing bytes are fields of a later minor version: ignored (SPEC.md §2).
        let header = Header {
            width,
            height,
            fps,
            pixel_aspect,
            chroma_siting,
            camera,
            model_fingerprint,
            model_scale,
            shape,
            aus,
            base,
            quant: QuantTable {
                base_steps,
                predictor_alpha8,
            },
            frame_count,
            minor_version: minor,
        };
        header.validate()?;
        Ok(header)
    }
}

fn siting_code(s: ChromaSiting) -> u8 {
    match s {
        ChromaSiting::Center => 0,
        ChromaSiting::Left => 1,
        ChromaSiting::TopLeft => 2,
    }
}

fn read_f32s(r: &mut ByteReader, limit: usize, what: &'static str) -> Result<Vec<f32>> {
    let n = r.u8(what)? as usize;
    if n > limit {
        return Err(ProtocolError::limit(what, n as u64, limit as u64));
    }
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        out.push(r.f32(what)?);
    }
    Ok(out)
}

/// Texture codec ids (SPEC.md §4.2).
pub mod texture_codec {
    /// Three baseline grayscale JPEGs (Y, U, V) with shared tables (`crate::texture`),
    /// taken at the base state (of the Header or the last Recalibration).
    pub const JPEG_PLANES: u8 = 1;
    /// The same data, taken at the decoded state of the packet's frame (SPEC §4.2,
    /// version 1.1): a new reference without a Recalibration.
    pub const JPEG_PLANES_AT_FRAME: u8 = 2;
    /// A residual over a rectangle (`crate::TexturePatch`), added to the decoder's
    /// picture of the packet's frame, which becomes the reference at its decoded state
    /// (SPEC §4.2, version 1.2).
    pub const RESIDUAL_PATCH: u8 = 3;
    /// A residual over a rectangle (the same data as codec 3), added to the whole
    /// texture (codec 1 or 2) of the same frame index itself: the face at a finer step
    /// than the JPEG of the whole frame affords (SPEC §4.2.2, version 1.3).
    pub const RESIDUAL_REFINEMENT: u8 = 4;
}

/// The reference frame the decoder textures the model with (SPEC.md §4.2).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReferenceTexture {
    pub codec: u8,
    /// Index of the frame the texture was taken from.
    pub frame_index: u64,
    pub data: Vec<u8>,
}

/// A new calibration after tracking loss (SPEC.md §4.3): it replaces the header's base
/// state and shape, and restarts prediction and the entropy coder's contexts.
#[derive(Debug, Clone, PartialEq)]
pub struct Recalibration {
    /// The first frame the new state applies to.
    pub frame_index: u64,
    /// A ReferenceTexture packet follows before the next Parameters packet.
    pub texture_follows: bool,
    pub model_scale: f64,
    pub shape: Vec<f32>,
    /// The new base state: 6 pose values, then one per AU of the header's set.
    pub state: Vec<f32>,
}

/// An absolute state for one frame (SPEC.md §4.4), quantised at knob `q` as integer
/// multiples of the steps relative to the base state. It restarts prediction and contexts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refresh {
    pub frame_index: u64,
    pub q: u8,
    /// round((x_k − base_k) / step_k(q)) per parameter.
    pub levels: Vec<i64>,
}

/// Entropy-coded parameters of `frame_count` consecutive frames (SPEC.md §4.5, §5).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Parameters {
    pub first_frame: u64,
    pub frame_count: u32,
    /// The arithmetic-coded frames (SPEC.md §5.3); trailing zero bytes are omitted.
    pub data: Vec<u8>,
}

/// One packet of the stream.
#[derive(Debug, Clone, PartialEq)]
pub enum Packet {
    Header(Box<Header>),
    ReferenceTexture(ReferenceTexture),
    Recalibration(Recalibration),
    Refresh(Refresh),
    Parameters(Parameters),
    /// End of stream: the total number of frames (trailing skipped frames hold).
    End {
        frame_count: u64,
    },
    /// From `frame_index` on, the encoder has lost the face (`lost`: the frames show the
    /// last good face or the face mesh's fit of it) or tracks it again (SPEC.md §4.7).
    Tracking {
        frame_index: u64,
        lost: bool,
    },
    /// From `frame_index` on, the frames are drawn from reference `reference`: 0 the
    /// last whole texture (codec 1 or 2), 1 the last patched picture (codec 3) (SPEC.md
    /// §4.8).
    UseReference {
        frame_index: u64,
        reference: u8,
        /// Version 1.3: reference 1 is dropped, and the next patch is drawn from
        /// reference 0: a decoder that skipped a patch is in step again (SPEC.md §4.8).
        /// Coded as a trailing byte only when set.
        restart: bool,
    },
    /// Version 1.4: from `frame_index` on, the interior of an open mouth that the
    /// reference cannot texture is drawn in this colour (Y, U, V) instead of the default
    /// (SPEC.md §4.9).
    MouthInterior {
        frame_index: u64,
        colour: [u8; 3],
    },
    /// Reserved (0x06): payload kept as is for later texture-update work.
    NewReference(Vec<u8>),
    /// Reserved (0x07): payload kept as is for later texture-update work.
    RegionPatch(Vec<u8>),
    /// A type this decoder does not know (a later minor version): skip it.
    Unknown {
        kind: u8,
        payload: Vec<u8>,
    },
}

/// Largest frame index accepted (2^40 frames: 1161 years at 30 fps).
pub const MAX_FRAME_INDEX: u64 = 1 << 40;
/// Largest |level| of a Refresh or a residual (hostile-input guard; SPEC.md §5.3).
pub const MAX_LEVEL: i64 = 1 << 24;

impl Packet {
    /// The type byte.
    pub fn kind(&self) -> u8 {
        match self {
            Packet::Header(_) => kind::HEADER,
            Packet::ReferenceTexture(_) => kind::REFERENCE_TEXTURE,
            Packet::Recalibration(_) => kind::RECALIBRATION,
            Packet::Refresh(_) => kind::REFRESH,
            Packet::Parameters(_) => kind::PARAMETERS,
            Packet::End { .. } => kind::END,
            Packet::Tracking { .. } => kind::TRACKING,
            Packet::UseReference { .. } => kind::USE_REFERENCE,
            Packet::MouthInterior { .. } => kind::MOUTH_INTERIOR,
            Packet::NewReference(_) => kind::NEW_REFERENCE,
            Packet::RegionPatch(_) => kind::REGION_PATCH,
            Packet::Unknown { kind, .. } => *kind,
        }
    }

    fn payload(&self) -> Result<Vec<u8>> {
        let mut w = ByteWriter::new();
        match self {
            Packet::Header(h) => {
                h.validate()?;
                h.write(&mut w);
            }
            Packet::ReferenceTexture(t) => {
                w.u8(t.codec);
                w.varint(t.frame_index);
                w.bytes(&t.data);
            }
            Packet::Recalibration(c) => {
                w.varint(c.frame_index);
                w.u8(c.texture_follows as u8);
                w.f64(c.model_scale);
                if c.shape.len() > MAX_SHAPE_UNITS || c.state.len() > POSE_COUNT + Auv::ALL.len() {
                    return Err(ProtocolError::BadInput("recalibration too large".into()));
                }
                w.u8(c.shape.len() as u8);
                for &s in &c.shape {
                    w.f32(s);
                }
                w.u8(c.state.len() as u8);
                for &s in &c.state {
                    w.f32(s);
                }
            }
            Packet::Refresh(r) => {
                w.varint(r.frame_index);
                w.u8(r.q);
                w.u8(r.levels.len() as u8);
                for &l in &r.levels {
                    w.svarint(l);
                }
            }
            Packet::Parameters(p) => {
                w.varint(p.first_frame);
                w.varint(p.frame_count as u64);
                w.bytes(&p.data);
            }
            Packet::End { frame_count } => w.varint(*frame_count),
            Packet::Tracking { frame_index, lost } => {
                w.varint(*frame_index);
                w.u8(u8::from(*lost));
            }
            Packet::UseReference {
                frame_index,
                reference,
                restart,
            } => {
                w.varint(*frame_index);
                w.u8(*reference);
                if *restart {
                    w.u8(1);
                }
            }
            Packet::MouthInterior {
                frame_index,
                colour,
            } => {
                w.varint(*frame_index);
                for &c in colour {
                    w.u8(c);
                }
            }
            Packet::NewReference(b) | Packet::RegionPatch(b) => w.bytes(b),
            Packet::Unknown { payload, .. } => w.bytes(payload),
        }
        Ok(w.buf)
    }

    /// The packet as it goes on the wire (SPEC.md §3).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let kind_byte = self.kind();
        if kind_byte & kind::RESERVED_BIT != 0 {
            return Err(ProtocolError::InvalidType(kind_byte));
        }
        let payload = self.payload()?;
        let max = Limits::default().max_payload(kind_byte);
        if payload.len() > max {
            return Err(ProtocolError::limit(
                "payload length",
                payload.len() as u64,
                max as u64,
            ));
        }
        let mut out = Vec::with_capacity(payload.len() + 9);
        out.push(kind_byte);
        crate::bytes::write_varint(&mut out, payload.len() as u64);
        out.extend_from_slice(&payload);
        if kind_byte & kind::SHORT_CHECK != 0 {
            let c = crc16(&out);
            out.extend_from_slice(&c.to_le_bytes());
        } else {
            let c = crc32(&out);
            out.extend_from_slice(&c.to_le_bytes());
        }
        Ok(out)
    }

    /// Parses the payload of a packet whose framing and check were verified.
    pub fn from_payload(kind_byte: u8, payload: &[u8]) -> Result<Packet> {
        let mut r = ByteReader::new(payload);
        let packet = match kind_byte {
            kind::HEADER => Packet::Header(Box::new(Header::read(&mut r)?)),
            kind::REFERENCE_TEXTURE => {
                let codec = r.u8("texture codec")?;
                let frame_index = r.varint_max("frame index", MAX_FRAME_INDEX)?;
                Packet::ReferenceTexture(ReferenceTexture {
                    codec,
                    frame_index,
                    data: r.rest().to_vec(),
                })
            }
            kind::RECALIBRATION => {
                let frame_index = r.varint_max("frame index", MAX_FRAME_INDEX)?;
                let flags = r.u8("recalibration flags")?;
                let model_scale = r.f64("model scale")?;
                let shape = read_f32s(&mut r, MAX_SHAPE_UNITS, "shape units")?;
                let state = read_f32s(&mut r, POSE_COUNT + Auv::ALL.len(), "state")?;
                if state.len() < POSE_COUNT {
                    return Err(ProtocolError::invalid(
                        "recalibration",
                        "fewer than 6 pose values",
                    ));
                }
                Packet::Recalibration(Recalibration {
                    frame_index,
                    texture_follows: flags & 1 != 0,
                    model_scale,
                    shape,
                    state,
                })
            }
            kind::REFRESH => {
                let frame_index = r.varint_max("frame index", MAX_FRAME_INDEX)?;
                let q = r.u8("quantiser knob")?;
                if q > MAX_Q {
                    return Err(ProtocolError::limit(
                        "quantiser knob",
                        q as u64,
                        MAX_Q as u64,
                    ));
                }
                let n = r.u8("refresh count")? as usize;
                if n > POSE_COUNT + Auv::ALL.len() {
                    return Err(ProtocolError::limit(
                        "refresh count",
                        n as u64,
                        (POSE_COUNT + Auv::ALL.len()) as u64,
                    ));
                }
                let mut levels = Vec::with_capacity(n);
                for _ in 0..n {
                    let l = r.svarint("refresh level")?;
                    if l.unsigned_abs() > MAX_LEVEL as u64 {
                        return Err(ProtocolError::limit(
                            "refresh level",
                            l.unsigned_abs(),
                            MAX_LEVEL as u64,
                        ));
                    }
                    levels.push(l);
                }
                Packet::Refresh(Refresh {
                    frame_index,
                    q,
                    levels,
                })
            }
            kind::PARAMETERS => {
                let first_frame = r.varint_max("frame index", MAX_FRAME_INDEX)?;
                let frame_count = r.varint_max("frames per packet", MAX_FRAMES_PER_PACKET)?;
                if frame_count == 0 {
                    return Err(ProtocolError::invalid("Parameters", "zero frames"));
                }
                Packet::Parameters(Parameters {
                    first_frame,
                    frame_count: frame_count as u32,
                    data: r.rest().to_vec(),
                })
            }
            kind::END => Packet::End {
                frame_count: r.varint_max("frame count", MAX_FRAME_INDEX)?,
            },
            kind::TRACKING => {
                let frame_index = r.varint_max("frame index", MAX_FRAME_INDEX)?;
                let lost = match r.u8("tracking state")? {
                    0 => false,
                    1 => true,
                    _ => {
                        return Err(ProtocolError::invalid(
                            "Tracking",
                            "state other than 0 or 1",
                        ))
                    }
                };
                Packet::Tracking { frame_index, lost }
            }
            kind::USE_REFERENCE => {
                let frame_index = r.varint_max("frame index", MAX_FRAME_INDEX)?;
                let reference = r.u8("reference")?;
                if reference > 1 {
                    return Err(ProtocolError::invalid(
                        "UseReference",
                        "reference other than 0 or 1",
                    ));
                }
                // The flags byte of version 1.3, absent in 1.2 (a 1.2 decoder ignores it).
                let flags = r.rest().first().copied().unwrap_or(0);
                if flags & 1 != 0 && reference != 0 {
                    return Err(ProtocolError::invalid(
                        "UseReference",
                        "a restart names reference 0",
                    ));
                }
                Packet::UseReference {
                    frame_index,
                    reference,
                    restart: flags & 1 != 0,
                }
            }
            kind::MOUTH_INTERIOR => {
                let frame_index = r.varint_max("frame index", MAX_FRAME_INDEX)?;
                let colour = [r.u8("Y")?, r.u8("U")?, r.u8("V")?];
                Packet::MouthInterior {
                    frame_index,
                    colour,
                }
            }
            kind::NEW_REFERENCE => Packet::NewReference(r.rest().to_vec()),
            kind::REGION_PATCH => Packet::RegionPatch(r.rest().to_vec()),
            other if other & kind::RESERVED_BIT != 0 => {
                return Err(ProtocolError::InvalidType(other))
            }
            other => Packet::Unknown {
                kind: other,
                payload: r.rest().to_vec(),
            },
        };
        Ok(packet)
    }
}

/// Result of trying to frame one packet at the start of a buffer.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Framed {
    /// A packet and the bytes it used.
    Packet(Packet, usize),
    /// An intact packet (its check matches) whose payload does not parse, and the bytes
    /// it used: one damaged packet to pass over, not a place to resynchronise from.
    Malformed(ProtocolError, usize),
    /// The buffer holds only a prefix of a (so far plausible) packet of at least `needed` bytes.
    NeedMore { needed: usize },
}

/// Frames one packet at the start of `buf`: type check, length limit, integrity check,
/// then payload parsing. Errors mean "no valid packet starts here".
/// Only the framing decides where a packet ends: a payload that does not parse still
/// ends at its length (`Malformed`), so a reader skips exactly it and nothing after it.
pub(crate) fn frame_packet(buf: &[u8], limits: &Limits) -> Result<Framed> {
    let Some(&kind_byte) = buf.first() else {
        return Ok(Framed::NeedMore { needed: 1 });
    };
    if kind_byte & kind::RESERVED_BIT != 0 || kind_byte == 0 {
        return Err(ProtocolError::InvalidType(kind_byte));
    }
    let rest = buf.get(1..).unwrap_or(&[]);
    let (len, len_bytes) = match parse_varint(rest, 4, "payload length")? {
        VarintParse::Done(v, n) => (v, n),
        VarintParse::NeedMore => {
            return Ok(Framed::NeedMore {
                needed: buf.len() + 1,
            })
        }
    };
    let max = limits.max_payload(kind_byte);
    if len > max as u64 {
        return Err(ProtocolError::limit("payload length", len, max as u64));
    }
    let check_len = if kind_byte & kind::SHORT_CHECK != 0 {
        2
    } else {
        4
    };
    let body_end = 1 + len_bytes + len as usize;
    let total = body_end + check_len;
    if buf.len() < total {
        return Ok(Framed::NeedMore { needed: total });
    }
    let body = buf
        .get(..body_end)
        .ok_or(ProtocolError::Truncated("packet"))?;
    let check = buf
        .get(body_end..total)
        .ok_or(ProtocolError::Truncated("packet check"))?;
    let (stored, computed) = if check_len == 2 {
        let mut a = [0u8; 2];
        a.copy_from_slice(check);
        (u16::from_le_bytes(a) as u32, crc16(body) as u32)
    } else {
        let mut a = [0u8; 4];
        a.copy_from_slice(check);
        (u32::from_le_bytes(a), crc32(body))
    };
    if stored != computed {
        return Err(ProtocolError::Checksum {
            kind: kind_byte,
            stored,
            computed,
        });
    }
    let payload = body.get(1 + len_bytes..).unwrap_or(&[]);
    Ok(match Packet::from_payload(kind_byte, payload) {
        Ok(packet) => Framed::Packet(packet, total),
        Err(e) => Framed::Malformed(e, total),
    })
}

/// Decodes exactly one packet (a datagram): trailing bytes are an error.
pub fn decode_packet(bytes: &[u8]) -> Result<Packet> {
    decode_packet_with(bytes, &Limits::default())
}

/// [`decode_packet`] with other limits.
pub fn decode_packet_with(bytes: &[u8], limits: &Limits) -> Result<Packet> {
    match frame_packet(bytes, limits)? {
        Framed::Packet(_, used) | Framed::Malformed(_, used) if used != bytes.len() => {
            Err(ProtocolError::invalid(
                "datagram",
                format!("{} bytes after the packet", bytes.len() - used),
            ))
        }
        Framed::Packet(p, _) => Ok(p),
        Framed::Malformed(e, _) => Err(e),
        Framed::NeedMore { needed } => Err(ProtocolError::UnexpectedEof {
            available: bytes.len(),
            needed,
        }),
    }
}
