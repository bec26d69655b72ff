//! # facecodec-video: frames in and out
//!
//! The one home of video I/O and pixel conversion for every crate and tool:
//!
//! - [`VideoFormat`]: size, frame rate, pixel aspect and chroma siting of a video (what a
//!   stream header carries), with [`parse_size`], [`parse_rate`] and [`size_from_name`].
//! - [`FrameSource`]: frames one at a time; [`FileSource`] reads y4m and raw planar 4:2:0
//!   (I420) from files, pipes and stdin. A camera implements the same trait.
//! - [`FrameSink`]: frames out; [`Y4mSink`] (a file or pipe, flushed frame by frame) and
//!   [`PngSink`]. A window implements the same trait.
//! - [`rgb`]: BT.601 limited-range YUV ↔ RGB with the chroma at its true siting.
//! - [`draw`]: lines, upscaling and contact sheets for pictures meant for people.
//!
//! Frames themselves are [`candide::Frame`] (planar 8-bit 4:2:0).

pub mod draw;
mod error;
mod format;
pub mod rgb;
mod sink;
mod source;
mod y4m_io;

pub use error::VideoError;
pub use format::{parse_rate, parse_size, size_from_name, VideoFormat};
pub use sink::{FrameSink, PngSink, Y4mSink};
pub use source::{read_all, FileSource, FrameSource, RawOptions};
pub use y4m_io::y4m_header;
