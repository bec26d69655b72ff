//! # facecodec decoder
//!
//! The receiving side, sans-IO: stream bytes (a file, a pipe) or whole packets (one
//! per datagram) in, decoded frames and notices out. Candide-3 is animated with the
//! decoded parameters and textured with the reference frame carried in the stream
//! (`facecodec_synthesis`, the same code the encoder can render with).
//!
//! ```no_run
//! use candide::Model;
//! use facecodec_decoder::{Decoder, Output};
//! # fn chunks() -> Vec<Vec<u8>> { Vec::new() }
//! let mut decoder = Decoder::new(Model::candide3());
//! for chunk in chunks() {
//!     decoder.send_bytes(&chunk);
//!     while let Some(out) = decoder.receive()? {
//!         if let Output::Frame(f) = out { /* f.frame: a 4:2:0 candide::Frame */ }
//!     }
//! }
//! decoder.end_of_input();
//! while let Some(out) = decoder.receive()? { /* the last frames */ }
//! let summary = decoder.outcome()?; // what was decoded, and whether it was damaged
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! The damage policy is here, the same for every program: damage is never fatal (a
//! corrupt or lost packet is skipped, its frames concealed, and a [`Notice`] says so);
//! only what makes the stream undecodable is an error ([`DecodeError`]: not a stream,
//! another major version or face model, a frame size over the limit). Every frame index
//! comes out exactly once and in order: frames the stream could not deliver (a gap
//! longer than the protocol's concealment, frames missing before the end) repeat the
//! last frame, or show the reference texture when no frame came before, so the output
//! keeps the input's length (bounded by [`DecoderConfig::max_fill`]). A stream with
//! nothing to show (no texture and no frames) outputs nothing and ends in
//! [`DecodeError::NothingToShow`].
//!
//! Memory is bounded whatever arrives, as long as the caller pulls the outputs after
//! each send (what it sends is held until then): bytes and datagrams are parsed one
//! packet at a time as outputs are pulled, and repeated frames are made one per
//! [`Decoder::receive`].

mod decoder;

pub use decoder::{
    parameter_checksum, DecodeError, DecodeSummary, DecodedFrame, Decoder, DecoderConfig,
    InputKind, Notice, Origin, Output, DEFAULT_MAX_FILL, DEFAULT_MAX_PIXELS,
};
