//! # facecodec encoder
//!
//! Head-and-shoulders video in, a facecodec stream of a few hundred bit/s out. The
//! [`Encoder`] is sans-IO (frames in, typed packets out; no clock, file, socket or
//! thread of its own), in the manner of rav1e's `Context`:
//!
//! ```no_run
//! use candide::Model;
//! use facecodec_encoder::{Encoder, EncoderConfig, EncoderOutput};
//! use facecodec_video::{FileSource, FrameSource, RawOptions};
//! let mut source = FileSource::open("talk.y4m", RawOptions::default())?;
//! let mut config = EncoderConfig::new(source.format());
//! config.bitrate_bps = 600.0;
//! let mut encoder = Encoder::new(Model::candide3(), config)?;
//! let mut stream = facecodec_protocol::signature().to_vec();
//! while let Some(frame) = source.next_frame()? {
//!     encoder.send_frame(frame)?;
//!     while let Some(out) = encoder.receive() {
//!         if let EncoderOutput::Packet(p) = out {
//!             stream.extend(&p.data); // or one datagram per packet
//!         }
//!     }
//! }
//! let stats = encoder.flush()?;
//! while let Some(p) = encoder.receive_packet() {
//!     stream.extend(&p.data);
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Inside: [`calibration`] (the face mesh → Candide fit, the re-initialisation state
//! machine), [`analysis`] (the paper's estimator and the dense default), the quantiser
//! steps ([`quantiser`]), then the protocol crate's rate control and packets.

pub mod analysis;
pub mod calibration;
mod config;
mod encoder;
mod error;
mod mouth;
mod packet;
pub mod quantiser;
mod stats;
mod stream;

pub use config::{
    texture_budget_bytes, EncoderConfig, TextureUpdates, DEFAULT_MAX_PACKET_BYTES,
    DEFAULT_TEXTURE_FACE_SHARE, MAX_BITRATE_BPS, MIN_BITRATE_BPS,
};
pub use encoder::{Encoder, EncoderOutput, FrameReport, Notice};

/// How long after a texture patch a loss report may concern it (seconds): a packet of
/// up to 1 s of frames, up to a packet's interval before the gap shows, the round trip.
/// A Refresh asked for after a loss restarts the references only if a patch is that
/// recent (SPEC §4.8); a receiver that skipped an older one stays on the start-up
/// texture until the next restart, which costs quality, never a wrong picture.
pub const LOSS_REPORT_SECONDS: f64 = 3.0;
pub use error::EncoderError;
pub use packet::{EncodedPacket, PacketKind};
pub use stats::EncodeStats;
pub use stream::{build_header, same_camera, texture_within_budget};
