//! # facecodec-protocol: the facecodec bitstream
//!
//! Sans-IO (bytes in, structs out): no files, no sockets. The byte layout is specified in
//! `protocol/SPEC.md`; section numbers in comments refer to it.
//!
//! - [`packet`]: the packets (Header, ReferenceTexture, Recalibration, Refresh,
//!   Parameters, End, reserved NewReference / RegionPatch) and their framing.
//! - [`stream`]: [`StreamWriter`] (packets → bytes) and the incremental, resynchronising
//!   [`StreamReader`] (byte chunks → packets).
//! - [`params`]: [`ParameterEncoder`] / [`ParameterDecoder`]: closed-loop DPCM,
//!   quantisation, skip/interpolation, concealment, adaptive binary arithmetic coding.
//! - [`rate`]: [`RateController`], the 2-s sliding-window rate control.
//! - [`texture`]: the reference texture as three grayscale JPEG planes.
//! - [`csv`]: parameter vectors as CSV rows (the CLIs' `--parameters`).
//! - [`session`]: [`StreamDecoder`], the receiving side in one object (bytes → header,
//!   texture, per-frame parameters, damage reports).

pub mod arith;
pub mod bytes;
pub mod csv;
pub mod error;
pub mod packet;
pub mod params;
pub mod quant;
pub mod rate;
pub mod session;
pub mod stream;
pub mod texture;
pub mod trajectories;

pub use csv::{parameters_csv_header, parameters_csv_row};
pub use error::{ProtocolError, Result};
pub use packet::{
    decode_packet, Header, Limits, Packet, Parameters, Recalibration, ReferenceTexture, Refresh,
};
pub use params::{
    DecoderEvent, FrameControl, FrameKind, FrameOrigin, PacketConfig, ParameterDecoder,
    ParameterEncoder, PushReport, Trial, MIN_PACKET_BYTES,
};
pub use quant::{QuantTable, MAX_Q, POSE_COUNT};
pub use rate::{RateConfig, RateController, RateReport};
pub use session::{StreamDecoder, StreamEvent};
pub use stream::{StreamReader, StreamWriter};
pub use texture::{decode_texture, encode_texture, DEFAULT_TEXTURE_QUALITY};
