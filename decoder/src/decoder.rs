//! The decoder state machine.

use candide::{Camera, FaceState, Frame, Model};
use facecodec_protocol::{
    decode_packet_with, DecoderEvent, FrameOrigin, Header, Limits, ProtocolError, StreamDecoder,
    StreamEvent, StreamReader, TexturePatch,
};
use facecodec_synthesis::{SynthesisError, Synthesizer};
use std::collections::VecDeque;

/// The one error type of the decoder crate: what makes a stream undecodable. Damage is
/// never an error (it is a [`Notice`]).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// Another face model or major version, or a header that does not parse.
    #[error("{0}")]
    Protocol(#[from] ProtocolError),
    #[error("{0}")]
    Synthesis(#[from] SynthesisError),
    #[error(
        "the stream's frames are {width}x{height}, more than this decoder accepts ({limit} pels)"
    )]
    TooLarge { width: u32, height: u32, limit: u64 },
    #[error("not a facecodec stream (it starts with {0:02x?}, a stream starts with \"FCDC\")")]
    NotAStream([u8; 4]),
    #[error("no stream header found: the input is empty, not a facecodec stream, or cut before its header")]
    NoHeader,
    #[error(
        "nothing to show: the stream has a header but neither a reference texture nor any \
         frame (it is cut or damaged before its texture)"
    )]
    NothingToShow,
    /// Decoding stopped earlier for this reason (what `receive` returned then).
    #[error("{0}")]
    Stopped(String),
}

pub type Result<T, E = DecodeError> = std::result::Result<T, E>;

/// How an output frame came about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// From the protocol (coded, interpolated, refresh, held or concealed values).
    Stream(FrameOrigin),
    /// Not delivered by the protocol (long gap, missing tail): the last frame repeated,
    /// or the reference texture when no frame came before.
    Repeated,
}

/// One output frame.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedFrame {
    pub index: u64,
    pub frame: Frame,
    /// The parameter vector (6 pose + one per AU of the header) it was rendered with.
    pub values: Vec<f32>,
    pub origin: Origin,
}

/// Something the user should hear about; none of it is fatal.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Notice {
    /// Frames concealed by the protocol (lost or corrupt parameter data).
    Concealed {
        first: u64,
        count: u64,
        reason: String,
    },
    /// Corrupt bytes skipped, a texture that did not decode, etc.
    Damaged(String),
    /// Frames rendered before any reference texture arrived (flat grey texture).
    NoTexture { frame: u64 },
    /// Frames the stream did not deliver: the last frame repeated (`texture`: no frame
    /// came before, the reference texture is shown).
    Repeated {
        first: u64,
        count: u64,
        texture: bool,
    },
    /// A gap too long to fill: these frames are not output.
    Dropped { first: u64, count: u64 },
    /// A new calibration applies from this frame.
    Recalibrated { frame: u64 },
    /// A new reference texture, taken at this frame's state, applies from here.
    NewReference { frame: u64 },
    /// A texture patch (SPEC §4.2 codec 3) made this frame's picture the reference it
    /// is drawn from: routine (every few seconds), counted, not printed by `decode`.
    Patched { frame: u64 },
    /// A reference texture taken at a frame this decoder did not show (it joined
    /// later): skipped, the reference it has stays warped (SPEC §4.2). Not damage.
    ReferenceSkipped { frame: u64 },
    /// The texture patch of this frame could not be added as the encoder added it (the
    /// frame was concealed or never shown): the decoder draws from the start-up texture
    /// and skips patches until the encoder restarts (SPEC §4.8). Said once per episode.
    OutOfStep { frame: u64 },
    /// The encoder restarted from reference 0 (SPEC §4.8): patches apply again from
    /// this frame on. Routine (it follows every loss report), not printed by `decode`.
    BackInStep { frame: u64 },
    /// The encoder lost the face from this frame on: the frames show the last good
    /// face (or the face mesh's fit of the frame) until it is found again.
    FaceLost { frame: u64 },
    /// The encoder tracks the face again from this frame on.
    FaceFound { frame: u64 },
    /// The stream asked for a state clearly outside the plausible ones (SPEC §5.5): it
    /// was drawn clamped into them (said once; the count is in the summary).
    Implausible { frame: u64 },
    /// The input ends inside a packet.
    Truncated { frames: u64 },
}

impl Notice {
    /// Part of a clean stream's course (a texture patch): counted in the summary, not
    /// worth a line of its own.
    pub fn is_routine(&self) -> bool {
        matches!(self, Notice::Patched { .. } | Notice::BackInStep { .. })
    }
}

impl std::fmt::Display for Notice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let last = |first: u64, count: u64| first + count.saturating_sub(1);
        match self {
            Notice::Concealed {
                first,
                count,
                reason,
            } => write!(
                f,
                "concealed frames {first}..{} ({reason})",
                last(*first, *count)
            ),
            Notice::Damaged(what) => write!(f, "skipped damage: {what}"),
            Notice::NoTexture { frame } => write!(
                f,
                "no reference texture before frame {frame}: rendering on grey"
            ),
            Notice::Repeated {
                first,
                count,
                texture: false,
            } => write!(
                f,
                "frames {first}..{} missing from the stream: last frame repeated",
                last(*first, *count)
            ),
            Notice::Repeated {
                first,
                count,
                texture: true,
            } => write!(
                f,
                "frames {first}..{} missing from the stream: the reference texture is shown",
                last(*first, *count)
            ),
            Notice::Dropped { first, count } => {
                write!(
                    f,
                    "{count} frames from {first} missing from the stream: not output"
                )
            }
            Notice::Recalibrated { frame } => write!(f, "recalibration at frame {frame}"),
            Notice::Patched { frame } => write!(f, "texture patch at frame {frame}"),
            Notice::NewReference { frame } => {
                write!(f, "new reference texture at frame {frame}")
            }
            Notice::OutOfStep { frame } => write!(
                f,
                "the texture of frame {frame} could not be taken as the encoder took it: \
                 patches are skipped and the last whole texture drawn until the encoder \
                 restarts"
            ),
            Notice::BackInStep { frame } => write!(
                f,
                "the encoder restarted from the start-up texture at frame {frame}: texture \
                 patches apply again"
            ),
            Notice::ReferenceSkipped { frame } => write!(
                f,
                "a new reference texture taken at frame {frame}, which this decoder did not \
                 show: skipped, the reference it has stays"
            ),
            Notice::FaceLost { frame } => write!(
                f,
                "the encoder lost the face at frame {frame}: the last good face is held"
            ),
            Notice::FaceFound { frame } => {
                write!(f, "the encoder tracks the face again from frame {frame}")
            }
            Notice::Implausible { frame } => write!(
                f,
                "frame {frame} asks for an implausible face (pose, size or AU values past \
                 SPEC §5.5's bounds): drawn clamped into them"
            ),
            Notice::Truncated { frames } => write!(
                f,
                "truncated stream: the input ends inside a packet after {frames} frames"
            ),
        }
    }
}

/// What [`Decoder::receive`] yields, in stream order.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// The stream header (first, and on a changed header): sinks open here.
    Header(Box<Header>),
    Frame(DecodedFrame),
    Notice(Notice),
}

/// Largest frame the decoder renders by default (pels): 4096 × 2304.
pub const DEFAULT_MAX_PIXELS: u64 = 4096 * 2304;
/// Most frames repeated to fill one gap by default (60 s at 30 fps).
pub const DEFAULT_MAX_FILL: u64 = 1800;

/// Limits against hostile streams.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecoderConfig {
    /// Largest frame (pels) accepted.
    pub max_pixels: u64,
    /// Most frames repeated to fill one gap (or the tail up to the End count).
    pub max_fill: u64,
    /// Packet limits (SPEC §3.2).
    pub limits: Limits,
}

impl Default for DecoderConfig {
    fn default() -> Self {
        DecoderConfig {
            max_pixels: DEFAULT_MAX_PIXELS,
            max_fill: DEFAULT_MAX_FILL,
            limits: Limits::default(),
        }
    }
}

/// What the decoder is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    /// A file or pipe stream: the signature, then packets, in chunks of any size
    /// ([`Decoder::send_bytes`]).
    Stream,
    /// Whole packets one by one, no signature: datagrams ([`Decoder::send_packet`]).
    Packets,
}

/// What a decode did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DecodeSummary {
    pub frames: u64,
    pub header: bool,
    pub texture: bool,
    pub concealed_frames: u64,
    pub repeated_frames: u64,
    pub dropped_frames: u64,
    pub damage_reports: u64,
    pub recalibrations: u64,
    /// Frames whose values were clamped into the plausible states before drawing.
    pub implausible_frames: u64,
    /// Reference textures taken at a frame's state (codec 2) applied.
    pub new_references: u64,
    /// Frames output while the encoder said it had lost the face (SPEC §4.7).
    pub face_lost_frames: u64,
    /// Texture patches bound (codec 3), and switches between the two references
    /// (UseReference packets applied, SPEC §4.8).
    pub patches: u64,
    pub reference_switches: u64,
    /// Refinements of a whole texture applied (codec 4, SPEC §4.2.2).
    pub refinements: u64,
    /// Mouth-interior colours applied (MouthInterior packets, SPEC §4.9).
    pub mouth_interiors: u64,
    /// Times the decoder went out of step (a patch or a texture it could not take as the
    /// encoder did: it drew from reference 0 until the encoder restarted, SPEC §4.8).
    pub out_of_step: u64,
    pub truncated: bool,
}

impl DecodeSummary {
    /// Whether the stream was damaged or incomplete (the output is kept, but it is not
    /// what the encoder sent).
    pub fn damaged(&self) -> bool {
        self.truncated
            || self.damage_reports > 0
            || self.concealed_frames > 0
            || self.repeated_frames > 0
            || self.dropped_frames > 0
    }
}

/// Textures and reference switches that may wait for frames not yet shown.
const MAX_WAITING: usize = 16;

/// A texture bound at a frame's decoded state: a whole frame (codec 2), a patch on
/// the frame's picture (codec 3), or the refinement of the whole frame before it
/// (codec 4).
#[derive(Debug, Clone)]
enum FrameTexture {
    Whole(Frame),
    Patch(TexturePatch),
    Refinement(TexturePatch),
}

/// Frames still to repeat: indices `next..end`; output resumes at `resume`.
#[derive(Debug, Clone)]
struct Fill {
    next: u64,
    end: u64,
    resume: u64,
    frame: DecodedFrame,
}

/// The decoder of one stream.
pub struct Decoder {
    model: Model,
    config: DecoderConfig,
    stream: StreamDecoder,
    input: InputKind,
    /// Datagrams not yet parsed: they are taken one at a time as outputs are pulled,
    /// so that a packet is checked against the header's limits before it is decoded.
    datagrams: VecDeque<Vec<u8>>,
    header: Option<Header>,
    synth: Option<Synthesizer>,
    next_index: u64,
    last: Option<DecodedFrame>,
    warned_no_texture: bool,
    /// A texture taken at a frame not yet shown (codec 2 or 3), bound when it comes.
    texture_at: VecDeque<(u64, FrameTexture)>,
    /// The frame index of the whole texture that is reference 0: what a refinement
    /// (codec 4) of that index is added to.
    refinable: Option<u64>,
    /// UseReference packets (SPEC §4.8) not yet reached by the frames drawn: (first
    /// frame, reference), in stream order.
    reference_uses: VecDeque<(u64, u8, bool)>,
    /// A patch was skipped (its frame concealed or never shown): this decoder's
    /// reference 1 is not the encoder's. It draws from reference 0 and skips patches and
    /// switches to reference 1 until a restart (SPEC §4.8) or a whole texture.
    out_of_step: bool,
    /// A whole texture (codec 2) was skipped (its frame concealed or never shown): this
    /// decoder's reference 0 is not the encoder's either, so no restart puts it in step;
    /// only a whole texture it binds does.
    reference0_stale: bool,
    /// Tracking packets (SPEC §4.7) not yet reached by the frames output: (first frame,
    /// lost), in stream order; and whether the frames out now show a lost face.
    tracking: VecDeque<(u64, bool)>,
    face_lost: bool,
    /// MouthInterior packets (SPEC §4.9) not yet reached by the frames drawn: (first
    /// frame, colour), in stream order.
    mouth_interiors: VecDeque<(u64, [u8; 3])>,
    pending: VecDeque<Output>,
    fill: Option<Fill>,
    /// A frame event waiting for its fill to be output first.
    after_fill: Option<(u64, Vec<f32>, FrameOrigin)>,
    input_ended: bool,
    finalised: bool,
    /// Why decoding stopped, once it did.
    failed: Option<String>,
    summary: DecodeSummary,
    /// Picked up under way: the first frame shown sets the first index output.
    joining: bool,
}

impl Decoder {
    /// A decoder for a file or pipe stream (starting with the signature).
    pub fn new(model: Model) -> Decoder {
        Decoder::with_config(model, DecoderConfig::default(), InputKind::Stream)
    }

    /// A decoder for whole packets arriving one by one ([`Decoder::send_packet`]):
    /// datagrams, which carry no signature.
    pub fn for_packets(model: Model) -> Decoder {
        Decoder::with_config(model, DecoderConfig::default(), InputKind::Packets)
    }

    /// With limits, for either kind of input.
    pub fn with_config(model: Model, config: DecoderConfig, input: InputKind) -> Decoder {
        let reader = match input {
            InputKind::Packets => {
                let mut r = StreamReader::without_signature();
                r.set_limits(config.limits);
                r
            }
            InputKind::Stream => StreamReader::with_limits(config.limits),
        };
        Decoder {
            stream: StreamDecoder::with_reader(&model, reader),
            model,
            config,
            input,
            datagrams: VecDeque::new(),
            header: None,
            synth: None,
            next_index: 0,
            last: None,
            warned_no_texture: false,
            texture_at: VecDeque::new(),
            refinable: None,
            reference_uses: VecDeque::new(),
            out_of_step: false,
            reference0_stale: false,
            tracking: VecDeque::new(),
            face_lost: false,
            mouth_interiors: VecDeque::new(),
            pending: VecDeque::new(),
            fill: None,
            after_fill: None,
            input_ended: false,
            finalised: false,
            failed: None,
            summary: DecodeSummary::default(),
            joining: false,
        }
    }

    /// The stream is picked up under way (a receiver that connected to a call in
    /// progress): output starts at the first frame the stream can show (its next
    /// Refresh), with that frame's index; nothing is output or concealed for the frames
    /// before. Call it before sending the packets of the join.
    pub fn join(&mut self) {
        self.joining = true;
        self.stream.join();
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The model state a frame's parameter vector is drawn with under the stream's
    /// current calibration (shape, scale: what the last frame out was rendered with;
    /// clamped into SPEC §5.5's plausible states), and the camera; None before the first
    /// Header.
    pub fn state(&self, values: &[f32]) -> Option<(FaceState, Camera)> {
        self.synth
            .as_ref()
            .map(|s| (s.drawn_state(values), *s.camera()))
    }

    pub fn header(&self) -> Option<&Header> {
        self.header.as_ref()
    }

    /// The figures so far.
    pub fn summary(&self) -> &DecodeSummary {
        &self.summary
    }

    /// Stream bytes, in any chunks. Pull the outputs with [`Decoder::receive`] after
    /// each call: the input is held until it is decoded. Ignored once decoding stopped.
    pub fn send_bytes(&mut self, bytes: &[u8]) {
        if self.failed.is_some() {
            return;
        }
        match self.input {
            InputKind::Stream => self.stream.push_bytes(bytes),
            // In packet mode, bytes are one packet.
            InputKind::Packets => self.datagrams.push_back(bytes.to_vec()),
        }
    }

    /// One whole packet (a datagram; in stream mode, just bytes). A datagram that does
    /// not parse is damage. As with [`Decoder::send_bytes`], pull the outputs after
    /// each call.
    pub fn send_packet(&mut self, packet: &[u8]) {
        self.send_bytes(packet);
    }

    /// No more input will come: the rest is decoded, missing frames up to the header's
    /// frame count are repeated.
    pub fn end_of_input(&mut self) {
        self.input_ended = true;
        // Datagrams sent before still come first (they are parsed as outputs are
        // pulled): the stream ends after them.
        if self.datagrams.is_empty() {
            self.stream.end_of_input();
        }
    }

    /// The next output, or None when more input is needed (or, after `end_of_input`,
    /// the stream is over). An error stops decoding for good.
    pub fn receive(&mut self) -> Result<Option<Output>> {
        loop {
            if let Some(o) = self.pending.pop_front() {
                return Ok(Some(o));
            }
            if let Some(f) = self.next_fill() {
                return Ok(Some(Output::Frame(f)));
            }
            if let Some((index, values, origin)) = self.after_fill.take() {
                self.frame(index, values, origin);
                continue;
            }
            if self.failed.is_some() {
                return Ok(None);
            }
            match self.step() {
                Ok(true) => {}
                Ok(false) => return Ok(None),
                Err(e) => {
                    self.failed = Some(e.to_string());
                    return Err(e);
                }
            }
        }
    }

    /// Decodes the next event; false when the input so far is used up.
    fn step(&mut self) -> Result<bool> {
        if let Some(event) = self.stream.poll()? {
            self.event(event)?;
            return Ok(true);
        }
        if let Some(datagram) = self.datagrams.pop_front() {
            match decode_packet_with(&datagram, &self.config.limits) {
                Ok(p) => self.stream.push_packet(p)?,
                Err(e) => self.notice(Notice::Damaged(format!("datagram: {e}"))),
            }
            if self.input_ended && self.datagrams.is_empty() {
                self.stream.end_of_input();
            }
            return Ok(true);
        }
        if self.input_ended && !self.finalised {
            self.finalised = true;
            self.finalise();
            return Ok(true);
        }
        Ok(false)
    }

    /// After the end of input and the last output: the summary, or why the stream
    /// gave nothing to show.
    pub fn outcome(&self) -> Result<DecodeSummary> {
        if let Some(why) = &self.failed {
            return Err(DecodeError::Stopped(why.clone()));
        }
        if !self.summary.header && self.input_ended {
            return Err(DecodeError::NoHeader);
        }
        if self.summary.frames == 0 && self.finalised && self.pending.is_empty() {
            return Err(DecodeError::NothingToShow);
        }
        Ok(self.summary.clone())
    }

    fn notice(&mut self, n: Notice) {
        let s = &mut self.summary;
        // Hostile gaps reach 2^40 frames an event: the counts saturate.
        match &n {
            Notice::Concealed { count, .. } => {
                s.concealed_frames = s.concealed_frames.saturating_add(*count)
            }
            Notice::Repeated { count, .. } => {
                s.repeated_frames = s.repeated_frames.saturating_add(*count)
            }
            Notice::Dropped { count, .. } => {
                s.dropped_frames = s.dropped_frames.saturating_add(*count)
            }
            Notice::Damaged(_) => s.damage_reports = s.damage_reports.saturating_add(1),
            Notice::Recalibrated { .. } => s.recalibrations = s.recalibrations.saturating_add(1),
            Notice::Truncated { .. } => self.summary.truncated = true,
            Notice::NewReference { .. } => s.new_references = s.new_references.saturating_add(1),
            Notice::Patched { .. } => s.patches = s.patches.saturating_add(1),
            Notice::NoTexture { .. }
            | Notice::Implausible { .. }
            | Notice::FaceLost { .. }
            | Notice::FaceFound { .. }
            | Notice::ReferenceSkipped { .. }
            | Notice::OutOfStep { .. }
            | Notice::BackInStep { .. } => {}
        }
        self.pending.push_back(Output::Notice(n));
    }

    fn event(&mut self, event: StreamEvent) -> Result<()> {
        match event {
            StreamEvent::Header(h) => self.set_header(*h)?,
            StreamEvent::Texture {
                frame,
                frame_index,
                at_frame: false,
            } => {
                if let Some(s) = &mut self.synth {
                    // A texture of another size is damage, not a reason to stop.
                    match s.set_texture(frame) {
                        Ok(()) => {
                            self.summary.texture = true;
                            self.refinable = Some(frame_index);
                            // Both ends' only reference now.
                            self.out_of_step = false;
                            self.reference0_stale = false;
                        }
                        Err(e) => {
                            self.refinable = None;
                            self.notice(Notice::Damaged(e.to_string()))
                        }
                    }
                }
            }
            // Taken at the decoded state of its frame (SPEC §4.2, codec 2): bound now if
            // that frame is the last one out, else when it comes.
            StreamEvent::Texture {
                frame,
                frame_index,
                at_frame: true,
            } => self.texture_at_frame(frame_index, FrameTexture::Whole(frame)),
            // A patch on a frame's picture (SPEC §4.2, codec 3): the same, on the
            // picture the frame shows.
            StreamEvent::Patch { frame_index, patch } => {
                self.texture_at_frame(frame_index, FrameTexture::Patch(patch))
            }
            // A refinement of the whole texture of its frame index (SPEC §4.2.2, codec
            // 4): added now if that texture is reference 0, after it if it waits for its
            // frame; else (its texture was skipped or replaced) skipped.
            StreamEvent::Refinement { frame_index, patch } => {
                let waiting = self
                    .texture_at
                    .iter()
                    .any(|(at, t)| *at == frame_index && matches!(t, FrameTexture::Whole(_)));
                if waiting {
                    self.wait_for_frame(frame_index, FrameTexture::Refinement(patch));
                } else if self.refinable == Some(frame_index) {
                    self.refine(&patch);
                } else {
                    self.notice(Notice::ReferenceSkipped { frame: frame_index });
                }
            }
            StreamEvent::Parameters(p) => self.parameters(p)?,
            StreamEvent::Damaged(e) => match e {
                ProtocolError::BadMagic(m) => return Err(DecodeError::NotAStream(m)),
                ProtocolError::UnexpectedEof { .. } => self.summary.truncated = true,
                ProtocolError::Corrupt { cause, .. }
                    if matches!(*cause, ProtocolError::UnexpectedEof { .. }) =>
                {
                    self.summary.truncated = true;
                }
                e => self.notice(Notice::Damaged(e.to_string())),
            },
            StreamEvent::UseReference {
                frame_index,
                reference,
                restart,
            } => {
                if self.reference_uses.len() >= MAX_WAITING {
                    self.reference_uses.pop_front();
                    self.notice(Notice::Damaged(
                        "too many reference switches ahead of the frames: the oldest dropped"
                            .into(),
                    ));
                }
                self.reference_uses
                    .push_back((frame_index, reference, restart));
            }
            StreamEvent::Tracking { frame_index, lost } => {
                self.tracking.push_back((frame_index, lost))
            }
            StreamEvent::MouthInterior {
                frame_index,
                colour,
            } => {
                if self.mouth_interiors.len() >= MAX_WAITING {
                    self.mouth_interiors.pop_front();
                    self.notice(Notice::Damaged(
                        "too many mouth colours ahead of the frames: the oldest dropped".into(),
                    ));
                }
                self.mouth_interiors.push_back((frame_index, colour));
            }
            StreamEvent::Other(_) => {}
        }
        Ok(())
    }

    /// A texture taken at a frame not yet shown waits for it (a bounded queue: hostile
    /// streams cannot make it grow).
    fn wait_for_frame(&mut self, frame_index: u64, texture: FrameTexture) {
        if self.texture_at.len() >= MAX_WAITING {
            if let Some((at, dropped)) = self.texture_at.pop_front() {
                if !matches!(dropped, FrameTexture::Refinement(_)) {
                    self.skip_texture(at, &dropped);
                }
            }
            self.notice(Notice::Damaged(
                "too many textures ahead of the frames: the oldest dropped".into(),
            ));
        }
        self.texture_at.push_back((frame_index, texture));
    }

    fn set_header(&mut self, h: Header) -> Result<()> {
        h.check_model(&self.model)?;
        // Another stream's header (not a repeat): what waited for the old one's frames
        // is void.
        if self.header.as_ref().is_some_and(|old| *old != h) {
            self.texture_at.clear();
            self.reference_uses.clear();
            self.mouth_interiors.clear();
            if let Some(s) = &mut self.synth {
                s.set_mouth_interior(candide::MOUTH_INTERIOR_YUV);
            }
            self.refinable = None;
            self.out_of_step = false;
            self.reference0_stale = false;
        }
        let pels = h.width as u64 * h.height as u64;
        if pels > self.config.max_pixels {
            return Err(DecodeError::TooLarge {
                width: h.width,
                height: h.height,
                limit: self.config.max_pixels,
            });
        }
        match &mut self.synth {
            Some(s) => s.set_header(&h)?,
            None => self.synth = Some(Synthesizer::new(self.model.clone(), &h)?),
        }
        if self.header.is_some() {
            // A new session in the same stream: frame indices restart.
            self.next_index = 0;
            self.last = None;
            self.fill = None;
        }
        self.summary.header = true;
        self.summary.texture = self.synth.as_ref().is_some_and(Synthesizer::has_texture);
        self.header = Some(h.clone());
        self.pending.push_back(Output::Header(Box::new(h)));
        Ok(())
    }

    fn parameters(&mut self, event: DecoderEvent) -> Result<()> {
        match event {
            DecoderEvent::Frame {
                index,
                values,
                origin,
            } => {
                if std::mem::take(&mut self.joining) {
                    self.next_index = index;
                }
                if index < self.next_index {
                    return Ok(()); // stale or duplicate
                }
                if index > self.next_index {
                    self.fill_to(index, true);
                    if self.fill.is_some() {
                        // The frame comes after the repeated ones.
                        self.after_fill = Some((index, values, origin));
                        return Ok(());
                    }
                    if index < self.next_index {
                        return Ok(());
                    }
                }
                self.frame(index, values, origin);
            }
            DecoderEvent::Concealed {
                first,
                count,
                reason,
            } => self.notice(Notice::Concealed {
                first,
                count,
                reason,
            }),
            DecoderEvent::Ignored { reason } => {
                self.notice(Notice::Damaged(format!("ignored: {reason}")))
            }
            DecoderEvent::Recalibrated(r) => {
                let applied = self
                    .synth
                    .as_mut()
                    .is_some_and(|s| s.recalibrate(r.model_scale, &r.shape, &r.state));
                if applied {
                    self.notice(Notice::Recalibrated {
                        frame: r.frame_index,
                    });
                } else {
                    self.notice(Notice::Damaged(
                        "recalibration that does not fit the model: ignored".into(),
                    ));
                }
            }
            DecoderEvent::Ended { frame_count } => self.fill_to(frame_count, false),
        }
        Ok(())
    }

    /// Renders and outputs frame `index` (the next one). A state that cannot be drawn
    /// is damage: the last frame stands in for it.
    fn frame(&mut self, index: u64, values: Vec<f32>, origin: FrameOrigin) {
        if index < self.next_index {
            return;
        }
        if self.synth.is_none() {
            return; // the protocol delivers no frame before a header
        }
        // Textures of frames that went by unshown first (they are older than any switch
        // or restart of this frame): skipped.
        while let Some(&(at, _)) = self.texture_at.front() {
            if at >= index {
                break;
            }
            if let Some((at, texture)) = self.texture_at.pop_front() {
                self.skip_texture(at, &texture);
            }
        }
        while let Some(&(at, reference, restart)) = self.reference_uses.front() {
            if at > index {
                break;
            }
            self.reference_uses.pop_front();
            if restart {
                // The encoder dropped reference 1 and draws from reference 0 again: so
                // does this decoder, in step from here whatever it skipped.
                if std::mem::take(&mut self.out_of_step) && !self.reference0_stale {
                    self.notice(Notice::BackInStep { frame: at });
                }
                self.draw_from_reference0();
                continue;
            }
            if self.out_of_step && reference == 1 {
                // Not the encoder's reference 1: the one it would draw is unknown here.
                continue;
            }
            if let Some(s) = &mut self.synth {
                let before = s.current_reference();
                match s.use_reference(reference as usize) {
                    Ok(true) => {
                        if s.current_reference() != before {
                            self.summary.reference_switches += 1;
                        }
                    }
                    // A decoder that joined after the patch, or lost it (SPEC §4.8): it
                    // keeps the reference it has, out of step.
                    Ok(false) => self.skip_patch(at),
                    Err(e) => self.notice(Notice::Damaged(e.to_string())),
                }
            }
        }
        while let Some(&(at, colour)) = self.mouth_interiors.front() {
            if at > index {
                break;
            }
            self.mouth_interiors.pop_front();
            if let Some(s) = &mut self.synth {
                s.set_mouth_interior(colour);
                self.summary.mouth_interiors += 1;
            }
        }
        // Textures waiting for their frame, in stream order: the ones of frames that
        // went by unshown are skipped, this frame's are bound (a patch on the picture
        // the one before it made).
        let mut patched = None;
        while let Some(&(at, _)) = self.texture_at.front() {
            if at > index {
                break;
            }
            let Some((at, texture)) = self.texture_at.pop_front() else {
                break;
            };
            if !self.can_take(&texture, Origin::Stream(origin)) {
                self.skip_texture(at, &texture);
            } else if let Some(picture) = self.bind_texture(texture, &values, at) {
                patched = Some(picture);
            }
        }
        let Some(synth) = &mut self.synth else {
            return;
        };
        let no_texture = !synth.has_texture();
        let implausible = synth.plausibility().clearly_outside(&values);
        // A patched frame shows the new reference itself.
        let rendered = match patched {
            Some(picture) => Ok(picture),
            None => synth.render(&values),
        };
        if implausible {
            self.summary.implausible_frames += 1;
            if self.summary.implausible_frames == 1 {
                self.notice(Notice::Implausible { frame: index });
            }
        }
        if no_texture && !self.warned_no_texture {
            self.warned_no_texture = true;
            self.notice(Notice::NoTexture { frame: index });
        }
        let f = match rendered {
            Ok(frame) => DecodedFrame {
                index,
                frame,
                values,
                origin: Origin::Stream(origin),
            },
            Err(e) => {
                self.notice(Notice::Damaged(format!(
                    "frame {index} cannot be drawn ({e}): the last frame stands in"
                )));
                let Some(mut last) = self.last.clone() else {
                    self.notice(Notice::Dropped {
                        first: index,
                        count: 1,
                    });
                    self.next_index = index + 1;
                    return;
                };
                last.index = index;
                last.origin = Origin::Repeated;
                last
            }
        };
        self.emit(f.clone());
        self.pending.push_back(Output::Frame(f));
    }

    /// A texture taken at the decoded state `values` of frame `index` becomes the
    /// reference (SPEC §4.2, codecs 2 and 3); for a patch, returns the frame's picture
    /// (the new reference).
    fn bind_texture(&mut self, texture: FrameTexture, values: &[f32], index: u64) -> Option<Frame> {
        let s = self.synth.as_mut()?;
        let (bound, picture) = match texture {
            FrameTexture::Whole(frame) => {
                let state = s.drawn_state(values);
                let bound = s.set_reference(frame, &state);
                self.refinable = bound.is_ok().then_some(index);
                // A whole texture is both ends' only reference: in step again.
                if bound.is_ok() {
                    self.out_of_step = false;
                    self.reference0_stale = false;
                } else {
                    self.reference0_stale = true;
                }
                (bound, None)
            }
            FrameTexture::Refinement(patch) => {
                if self.refinable == Some(index) {
                    self.refine(&patch);
                } else {
                    self.notice(Notice::ReferenceSkipped { frame: index });
                }
                return None;
            }
            FrameTexture::Patch(patch) => match s.patch_reference(values, &patch) {
                Ok(picture) => (Ok(()), Some(picture)),
                Err(e) => {
                    // Not added as the encoder added it: out of step.
                    self.notice(Notice::Damaged(e.to_string()));
                    self.skip_patch(index);
                    return None;
                }
            },
        };
        match bound {
            Ok(()) => {
                self.summary.texture = true;
                self.notice(if picture.is_some() {
                    Notice::Patched { frame: index }
                } else {
                    Notice::NewReference { frame: index }
                });
            }
            Err(e) => self.notice(Notice::Damaged(e.to_string())),
        }
        picture
    }

    /// Whether a patch on a frame of `origin` adds to the picture the encoder drew: not
    /// when the frame's values were concealed, or a patch was skipped since the last
    /// restart (SPEC §4.8).
    fn in_step(&self, origin: Origin) -> bool {
        !self.out_of_step && !self.reference0_stale && Self::drawn_as_sent(origin)
    }

    /// A texture taken at frame `frame_index`'s decoded state (codecs 2 and 3): bound
    /// now if that frame is the last one out, waiting if it is still to come, skipped
    /// if it went by.
    fn texture_at_frame(&mut self, frame_index: u64, texture: FrameTexture) {
        match self
            .last
            .as_ref()
            .map(|l| (l.index, l.values.clone(), l.origin))
        {
            Some((index, values, origin)) if index == frame_index => {
                if self.can_take(&texture, origin) {
                    self.bind_texture(texture, &values, frame_index);
                } else {
                    self.skip_texture(frame_index, &texture);
                }
            }
            _ if frame_index >= self.next_index => self.wait_for_frame(frame_index, texture),
            _ => self.skip_texture(frame_index, &texture),
        }
    }

    /// Whether `texture` can be taken on a frame of `origin` as the encoder took it: a
    /// whole texture on a frame drawn from the encoder's values, a patch only in step
    /// too (SPEC §4.8).
    fn can_take(&self, texture: &FrameTexture, origin: Origin) -> bool {
        match texture {
            FrameTexture::Patch(_) => self.in_step(origin),
            FrameTexture::Whole(_) => Self::drawn_as_sent(origin),
            FrameTexture::Refinement(_) => true,
        }
    }

    /// A texture that cannot be taken as the encoder took it, skipped (a patch or a
    /// whole texture puts the decoder out of step).
    fn skip_texture(&mut self, frame: u64, texture: &FrameTexture) {
        match texture {
            FrameTexture::Patch(_) => self.skip_patch(frame),
            FrameTexture::Whole(_) => self.skip_whole_texture(frame),
            FrameTexture::Refinement(_) => self.notice(Notice::ReferenceSkipped { frame }),
        }
    }

    /// Whether a frame of `origin` has the encoder's values.
    fn drawn_as_sent(origin: Origin) -> bool {
        !matches!(
            origin,
            Origin::Stream(FrameOrigin::Concealed) | Origin::Repeated
        )
    }

    /// A whole texture (codec 2) this decoder cannot take at the encoder's state (its
    /// frame concealed or never shown): skipped (SPEC §4.2); the reference it has stays,
    /// and until a whole texture is bound no patch is added (SPEC §4.8).
    fn skip_whole_texture(&mut self, frame: u64) {
        self.notice(Notice::ReferenceSkipped { frame });
        self.refinable = None;
        self.reference0_stale = true;
        self.skip_patch(frame);
    }

    /// A patch this decoder cannot add as the encoder did: skipped, and from here the
    /// decoder is out of step (SPEC §4.8): it draws from reference 0 and skips patches
    /// and switches to reference 1 until the encoder restarts.
    fn skip_patch(&mut self, frame: u64) {
        if self.out_of_step {
            return;
        }
        self.notice(Notice::OutOfStep { frame });
        self.out_of_step = true;
        self.summary.out_of_step += 1;
        self.draw_from_reference0();
    }

    /// Drops the patched reference 1 and draws from reference 0, counted as a switch
    /// when it was reference 1 that was drawn from.
    fn draw_from_reference0(&mut self) {
        if let Some(s) = &mut self.synth {
            let before = s.current_reference();
            match s.forget_patched_reference() {
                Ok(()) if before != 0 => self.summary.reference_switches += 1,
                Ok(()) => {}
                Err(e) => self.notice(Notice::Damaged(e.to_string())),
            }
        }
    }

    /// Adds a refinement to reference 0 (SPEC §4.2.2), once: a residual added twice
    /// (a replay for a receiver that joins again, a duplicate) would leave the encoder's
    /// texture, so a second one for the same texture is skipped.
    fn refine(&mut self, patch: &TexturePatch) {
        self.refinable = None;
        let Some(s) = self.synth.as_mut() else {
            return;
        };
        match s.refine_texture(patch) {
            Ok(()) => self.summary.refinements += 1,
            Err(e) => self.notice(Notice::Damaged(e.to_string())),
        }
    }

    fn emit(&mut self, frame: DecodedFrame) {
        while let Some(&(at, lost)) = self.tracking.front() {
            if at > frame.index {
                break;
            }
            self.tracking.pop_front();
            if lost != self.face_lost {
                self.face_lost = lost;
                self.pending.push_back(Output::Notice(if lost {
                    Notice::FaceLost { frame: at }
                } else {
                    Notice::FaceFound { frame: at }
                }));
            }
        }
        if self.face_lost {
            self.summary.face_lost_frames += 1;
        }
        self.next_index = frame.index + 1;
        self.summary.frames += 1;
        self.last = Some(frame);
    }

    /// Plans the repetition of the frames before `index` that were not output: the
    /// last frame, or, when none came before, the texture at the base state (a grey
    /// stand-in when there is no texture but frames follow). A gap longer than
    /// `max_fill` is not output, except one frame of the texture when nothing was shown
    /// yet. `follow`: a decoded frame comes after the gap.
    fn fill_to(&mut self, index: u64, follow: bool) {
        if index <= self.next_index {
            return;
        }
        let first = self.next_index;
        let count = index - first;
        let source = match (&self.last, &mut self.synth) {
            (Some(last), _) => Some((last.clone(), false)),
            (None, Some(s)) if s.has_texture() || follow => {
                let texture = s.has_texture();
                let base = s.base().to_vec();
                s.render(&base).ok().map(|picture| {
                    let frame = DecodedFrame {
                        index: first,
                        frame: picture,
                        values: base,
                        origin: Origin::Repeated,
                    };
                    (frame, texture)
                })
            }
            _ => None,
        };
        let Some((frame, texture)) = source else {
            // Nothing to show for these frames (and, at the end, nothing at all).
            if follow {
                self.notice(Notice::Dropped { first, count });
            }
            self.next_index = index;
            return;
        };
        let shown = if count <= self.config.max_fill {
            count
        } else if self.last.is_none() {
            1
        } else {
            0
        };
        if shown > 0 {
            self.notice(Notice::Repeated {
                first,
                count: shown,
                texture,
            });
        }
        if shown < count {
            self.notice(Notice::Dropped {
                first: first + shown,
                count: count - shown,
            });
        }
        if shown == 0 {
            self.next_index = index;
            return;
        }
        self.fill = Some(Fill {
            next: first,
            end: first + shown,
            resume: index,
            frame,
        });
    }

    fn next_fill(&mut self) -> Option<DecodedFrame> {
        let fill = self.fill.as_mut()?;
        let mut f = fill.frame.clone();
        f.index = fill.next;
        f.origin = Origin::Repeated;
        fill.next += 1;
        let done = (fill.next >= fill.end).then_some(fill.resume);
        self.emit(f.clone());
        if let Some(resume) = done {
            self.fill = None;
            self.next_index = resume;
        }
        Some(f)
    }

    /// The end: frames up to the header's count that never came are repeated (the
    /// texture alone gives one frame when the count is unknown); a cut is reported.
    fn finalise(&mut self) {
        let something = self.summary.frames > 0 || self.summary.texture;
        if let (Some(h), true) = (&self.header, something) {
            let target = match h.frame_count {
                Some(n) => n as u64,
                None if self.summary.frames == 0 => 1,
                None => 0,
            };
            self.fill_to(target, false);
        }
        // With nothing to show, the outcome's error says it all.
        if self.summary.truncated && something {
            let frames = self.summary.frames + self.fill.as_ref().map_or(0, |f| f.end - f.next);
            self.pending
                .push_back(Output::Notice(Notice::Truncated { frames }));
        }
    }
}

/// FNV-1a over the little-endian bytes of every value of every frame, in order: a
/// checksum of decoded parameters for recorded-stream tests.
pub fn parameter_checksum<'a>(frames: impl IntoIterator<Item = &'a [f32]>) -> u64 {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for values in frames {
        for v in values {
            for b in v.to_le_bytes() {
                hash ^= b as u64;
                hash = hash.wrapping_mul(0x0100_0000_01b3);
            }
        }
    }
    hash
}
