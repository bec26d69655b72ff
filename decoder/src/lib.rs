//! # facecodec decoder
//!
//! The receiving side: a sans-IO [`Decoder`] that turns the protocol's
//! [`StreamEvent`]s (from [`facecodec_protocol::StreamDecoder::feed`]) into output frames
//! — Candide-3 animated with the decoded parameters and textured with the decoded
//! reference frame (`candide::Renderer`) — plus sinks at the edges ([`sink`]: y4m, PNG)
//! and quality metrics against the original ([`metrics`]).
//!
//! ```no_run
//! use candide::Model;
//! use facecodec_decoder::{Decoder, Output};
//! use facecodec_protocol::StreamDecoder;
//! # fn chunks() -> Vec<Vec<u8>> { Vec::new() }
//! let model = Model::candide3();
//! let mut stream = StreamDecoder::new(&model);
//! let mut decoder = Decoder::new(model);
//! for chunk in chunks() {
//!     for event in stream.feed(&chunk)? {
//!         for out in decoder.push(event)? {
//!             if let Output::Frame(f) = out { /* f.frame: a 4:2:0 candide::Frame */ }
//!         }
//!     }
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Every frame index of the stream comes out exactly once and in order: frames the
//! protocol could not deliver (a gap longer than its concealment limit, missing frames
//! before the End count) are repeated from the last output, so the output has as many
//! frames as the input had (bounded by [`Decoder::max_fill`] against hostile streams).

pub mod metrics;
pub mod sink;

use candide::{Camera, FaceState, Frame, ImagePoint, Model, Pose, Renderer, ShapedFace};
use facecodec_protocol::{
    DecoderEvent, FrameOrigin, Header, ProtocolError, StreamEvent, POSE_COUNT,
};
use glam::DVec2;

/// The one error type of the decoder crate.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    #[error("{0}")]
    Protocol(#[from] ProtocolError),
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("model: {0}")]
    Model(#[from] candide::CandideError),
    #[error("y4m: {0}")]
    Y4m(String),
    #[error("png: {0}")]
    Image(#[from] image::ImageError),
    #[error("face mesh: {0}")]
    FaceMesh(#[from] facecodec_facemesh::FaceMeshError),
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
    #[error(
        "the stream's frames are {width}x{height}, more than this decoder accepts ({limit} pels)"
    )]
    TooLarge { width: u32, height: u32, limit: u64 },
    #[error("not a facecodec stream (it starts with {0:02x?}, a stream starts with \"FCDC\")")]
    NotAStream([u8; 4]),
    #[error("no stream header found: the input is empty, not a facecodec stream, or cut before its header")]
    NoHeader,
    #[error("truncated stream: the input ends inside a packet after {frames} frames")]
    Truncated { frames: u64 },
    #[error("reference video: {0}")]
    Reference(String),
}

pub type Result<T, E = DecodeError> = std::result::Result<T, E>;

/// How an output frame came about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// From the protocol (coded, interpolated, refresh, held or concealed values).
    Stream(FrameOrigin),
    /// Not delivered by the protocol (long gap, missing tail): the last frame repeated.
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

/// Something the user should hear about (stderr), none of it fatal.
#[derive(Debug, Clone, PartialEq)]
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
    /// Frames repeated because the stream did not deliver them.
    Repeated { first: u64, count: u64 },
    /// A gap too long to fill: these frames are not output.
    Dropped { first: u64, count: u64 },
    /// A new calibration applies from this frame.
    Recalibrated { frame: u64 },
}

/// What [`Decoder::push`] yields, in stream order.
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

/// Sans-IO decoder: [`StreamEvent`]s in, [`Output`]s out.
#[derive(Debug, Clone)]
pub struct Decoder {
    model: Model,
    header: Option<Header>,
    texture: Option<Frame>,
    /// The reference texture's vertex positions (the base state on it).
    source: Vec<DVec2>,
    renderer: Option<Renderer>,
    camera: Camera,
    shape: Vec<f64>,
    scale: f64,
    /// Base state as a parameter vector (for the texture's geometry).
    base: Vec<f32>,
    next_index: u64,
    last: Option<DecodedFrame>,
    warned_no_texture: bool,
    target: Vec<ImagePoint>,
    /// Most frames repeated to fill one gap (or the tail up to the End count).
    pub max_fill: u64,
    /// Largest frame (pels) accepted.
    pub max_pixels: u64,
    frames_out: u64,
}

impl Decoder {
    pub fn new(model: Model) -> Decoder {
        Decoder {
            model,
            header: None,
            texture: None,
            source: Vec::new(),
            renderer: None,
            camera: Camera::for_frame(1, 1, 1.0),
            shape: Vec::new(),
            scale: 1.0,
            base: Vec::new(),
            next_index: 0,
            last: None,
            warned_no_texture: false,
            target: Vec::new(),
            max_fill: DEFAULT_MAX_FILL,
            max_pixels: DEFAULT_MAX_PIXELS,
            frames_out: 0,
        }
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    pub fn header(&self) -> Option<&Header> {
        self.header.as_ref()
    }

    /// Frames output so far.
    pub fn frames_out(&self) -> u64 {
        self.frames_out
    }

    /// Takes one event of the stream decoder.
    pub fn push(&mut self, event: StreamEvent) -> Result<Vec<Output>> {
        let mut out = Vec::new();
        match event {
            StreamEvent::Header(h) => self.set_header(*h, &mut out)?,
            StreamEvent::Texture { frame, .. } => self.set_texture(frame)?,
            StreamEvent::Parameters(p) => self.parameters(p, &mut out)?,
            StreamEvent::Damaged(e) => out.push(Output::Notice(Notice::Damaged(e.to_string()))),
            StreamEvent::Other(_) => {}
        }
        Ok(out)
    }

    /// End of input (push the protocol's `finish` events first): frames up to the
    /// header's frame count that never came are repeated from the last one.
    pub fn finish(&mut self) -> Vec<Output> {
        let mut out = Vec::new();
        if let Some(n) = self.header.as_ref().and_then(|h| h.frame_count) {
            self.fill_to(n as u64, &mut out);
        }
        out
    }

    fn set_header(&mut self, h: Header, out: &mut Vec<Output>) -> Result<()> {
        h.check_model(&self.model)?;
        let pels = h.width as u64 * h.height as u64;
        if pels > self.max_pixels {
            return Err(DecodeError::TooLarge {
                width: h.width,
                height: h.height,
                limit: self.max_pixels,
            });
        }
        if h.shape.len() != self.model.shape_units.len() {
            return Err(DecodeError::Protocol(ProtocolError::Invalid {
                field: "header shape",
                reason: format!(
                    "{} shape values, the model has {} shape units",
                    h.shape.len(),
                    self.model.shape_units.len()
                ),
            }));
        }
        let (w, hh) = (h.width as usize, h.height as usize);
        let same_size = self
            .header
            .as_ref()
            .is_some_and(|old| old.width == h.width && old.height == h.height);
        if !same_size {
            self.renderer = Some(Renderer::new(&self.model, w, hh, h.chroma_siting));
            self.texture = None;
            self.source.clear();
        }
        self.camera = h.camera;
        self.shape = h.shape.iter().map(|&v| v as f64).collect();
        self.scale = h.model_scale;
        self.base = h.base.clone();
        if self.header.is_some() {
            // A new session in the same stream: frame indices restart.
            self.next_index = 0;
            self.last = None;
        }
        self.header = Some(h.clone());
        out.push(Output::Header(Box::new(h)));
        Ok(())
    }

    fn set_texture(&mut self, frame: Frame) -> Result<()> {
        let Some(h) = &self.header else {
            return Ok(());
        };
        if frame.width() != h.width as usize || frame.height() != h.height as usize {
            return Ok(());
        }
        let state = self.state_of(&self.base);
        let face = ShapedFace::new(&self.model, &self.shape)?;
        self.source = face.project_positions(&self.camera, &state)?;
        self.texture = Some(frame);
        Ok(())
    }

    /// The model state of a parameter vector under the current shape and scale.
    fn state_of(&self, values: &[f32]) -> FaceState {
        let mut pose = [0.0f64; POSE_COUNT];
        for (p, v) in pose.iter_mut().zip(values) {
            *p = *v as f64;
        }
        let mut state = FaceState::neutral(&self.model, Pose::from_array(pose, self.scale));
        state.shape.clone_from(&self.shape);
        if let Some(h) = &self.header {
            for (auv, &v) in h.aus.iter().zip(values.iter().skip(POSE_COUNT)) {
                state.set_auv(&self.model, *auv, v as f64);
            }
        }
        state
    }

    fn parameters(&mut self, event: DecoderEvent, out: &mut Vec<Output>) -> Result<()> {
        match event {
            DecoderEvent::Frame {
                index,
                values,
                origin,
            } => {
                if index < self.next_index {
                    return Ok(()); // stale or duplicate
                }
                self.fill_to(index, out);
                if index < self.next_index {
                    return Ok(()); // gap too long: dropped, resume at this frame
                }
                let frame = self.render(&values, index, out)?;
                self.emit(
                    DecodedFrame {
                        index,
                        frame,
                        values,
                        origin: Origin::Stream(origin),
                    },
                    out,
                );
            }
            DecoderEvent::Concealed {
                first,
                count,
                reason,
            } => out.push(Output::Notice(Notice::Concealed {
                first,
                count,
                reason,
            })),
            DecoderEvent::Ignored { reason } => out.push(Output::Notice(Notice::Damaged(format!(
                "ignored: {reason}"
            )))),
            DecoderEvent::Recalibrated(r) => {
                if r.shape.len() == self.model.shape_units.len()
                    && r.model_scale.is_finite()
                    && r.state.len() == self.base.len()
                {
                    self.shape = r.shape.iter().map(|&v| v as f64).collect();
                    self.scale = r.model_scale;
                    self.base = r.state.clone();
                    out.push(Output::Notice(Notice::Recalibrated {
                        frame: r.frame_index,
                    }));
                } else {
                    out.push(Output::Notice(Notice::Damaged(
                        "recalibration that does not fit the model: ignored".into(),
                    )));
                }
            }
            DecoderEvent::Ended { frame_count } => self.fill_to(frame_count, out),
        }
        Ok(())
    }

    /// Repeats the last frame for the indices before `index` that were not output.
    fn fill_to(&mut self, index: u64, out: &mut Vec<Output>) {
        if index <= self.next_index {
            return;
        }
        let gap = index - self.next_index;
        let Some(last) = self.last.clone() else {
            // Nothing to repeat yet (no frame decoded): a grey frame stands in.
            if let Some(h) = &self.header {
                if gap <= self.max_fill {
                    let first = self.next_index;
                    let grey = Frame::filled(h.width as usize, h.height as usize, 128, 128, 128);
                    let values = self.base.clone();
                    for i in first..index {
                        self.emit(
                            DecodedFrame {
                                index: i,
                                frame: grey.clone(),
                                values: values.clone(),
                                origin: Origin::Repeated,
                            },
                            out,
                        );
                    }
                    out.push(Output::Notice(Notice::Repeated { first, count: gap }));
                    return;
                }
            }
            out.push(Output::Notice(Notice::Dropped {
                first: self.next_index,
                count: gap,
            }));
            self.next_index = index;
            return;
        };
        if gap > self.max_fill {
            out.push(Output::Notice(Notice::Dropped {
                first: self.next_index,
                count: gap,
            }));
            self.next_index = index;
            return;
        }
        let first = self.next_index;
        for i in first..index {
            let mut f = last.clone();
            f.index = i;
            f.origin = Origin::Repeated;
            self.emit(f, out);
        }
        out.push(Output::Notice(Notice::Repeated { first, count: gap }));
    }

    fn emit(&mut self, frame: DecodedFrame, out: &mut Vec<Output>) {
        self.next_index = frame.index + 1;
        self.frames_out += 1;
        self.last = Some(frame.clone());
        out.push(Output::Frame(frame));
    }

    fn render(&mut self, values: &[f32], index: u64, out: &mut Vec<Output>) -> Result<Frame> {
        let Some(h) = &self.header else {
            return Err(DecodeError::NoHeader);
        };
        let (w, hh) = (h.width as usize, h.height as usize);
        let state = self.state_of(values);
        let face = ShapedFace::new(&self.model, &self.shape)?;
        face.project(
            &self.camera,
            &state.pose,
            &state.animation,
            &mut self.target,
        )?;
        if self.texture.is_none() {
            if !self.warned_no_texture {
                self.warned_no_texture = true;
                out.push(Output::Notice(Notice::NoTexture { frame: index }));
            }
            let grey = Frame::filled(w, hh, 128, 128, 128);
            let base = self.state_of(&self.base);
            self.source = face.project_positions(&self.camera, &base)?;
            self.texture = Some(grey);
        }
        let (Some(texture), Some(renderer)) = (&self.texture, &mut self.renderer) else {
            return Err(DecodeError::NoHeader);
        };
        let mut frame = Frame::filled(w, hh, 0, 0, 0);
        renderer.render(texture, &self.source, &self.target, &mut frame, None)?;
        Ok(frame)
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
