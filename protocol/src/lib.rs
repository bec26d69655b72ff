//! # facecodec-protocol: the facecodec bitstream
//!
//! Sans-IO (bytes in, structs out): no files, no sockets. The byte layout is specified in
//! `protocol/SPEC.md`; section numbers in comments refer to it.
//!
//! - The packets ([`Packet`]: Header, ReferenceTexture, Recalibration, Refresh,
//!   Parameters, End, the reserved NewReference / RegionPatch) and their framing
//!   ([`decode_packet`], [`Packet::to_bytes`], the limits [`Limits`]).
//! - [`StreamWriter`] (packets → bytes) and the incremental, resynchronising
//!   [`StreamReader`] (byte chunks → packets); [`signature`] starts a file stream.
//! - [`ParameterEncoder`] / [`ParameterDecoder`]: closed-loop DPCM, quantisation,
//!   skip/interpolation, concealment, adaptive binary arithmetic coding; [`PacketConfig`]
//!   says how frames go into packets (and how large one may be).
//! - [`RateController`], the 2-s sliding-window rate control.
//! - The reference texture as three grayscale JPEG planes ([`encode_texture`],
//!   [`decode_texture`]).
//! - Parameter vectors as CSV rows ([`parameters_csv_header`], the CLIs' `--parameters`).
//! - [`StreamDecoder`], the receiving side in one object (bytes or packets → header,
//!   texture, per-frame parameters, damage reports), one packet at a time.
//! - [`trajectories`]: synthetic parameter signals for tests and examples.

mod arith;
mod bytes;
mod csv;
mod error;
mod packet;
mod params;
mod patch;
mod quant;
mod rate;
mod session;
mod stream;
mod texture;
pub mod trajectories;

pub use bytes::{crc16, crc32, push_varint, read_varint};
pub use csv::{parameters_csv_header, parameters_csv_row};
pub use error::{ProtocolError, Result};
pub use packet::{
    decode_packet, decode_packet_with, kind, texture_codec, Header, Limits, Packet, Parameters,
    Recalibration, ReferenceTexture, Refresh, MAGIC, MAX_DIMENSION, MAX_FRAMES_PER_PACKET,
    MAX_SHAPE_UNITS, VERSION_MAJOR, VERSION_MINOR,
};
pub use params::{
    DecoderEvent, FrameControl, FrameKind, FrameOrigin, PacketConfig, ParameterDecoder,
    ParameterEncoder, PushReport, Trial, MIN_PACKET_BYTES,
};
pub use patch::{
    decode_patch, encode_patch, patch_step, ResidualPlane, TexturePatch, MAX_STEP_INDEX,
};
pub use quant::{knob_factor, QuantTable, ADAPTIVE_PREDICTOR, MAX_Q, POSE_COUNT};
pub use rate::{RateConfig, RateController, RateReport};
pub use session::{StreamDecoder, StreamEvent};
pub use stream::{signature, StreamReader, StreamWriter, SIGNATURE_LEN};
pub use texture::{decode_texture, encode_texture, DEFAULT_TEXTURE_QUALITY};
