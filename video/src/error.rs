//! The one error type of the video crate: every message is a sentence for users.

use std::io;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VideoError {
    #[error("{0}")]
    Io(#[from] io::Error),
    #[error("y4m: {0}")]
    Y4m(String),
    #[error(
        "cannot tell the frame size of raw input {name}: pass --size WxH (e.g. --size 176x144) \
         or put qcif, cif or WxH in the file name"
    )]
    NoSize { name: String },
    #[error(
        "raw input {name} is {len} bytes, not a whole number of {width}x{height} 4:2:0 frames \
         ({frame} bytes each): check --size"
    )]
    PartialFile {
        name: String,
        len: u64,
        width: usize,
        height: usize,
        frame: usize,
    },
    #[error("raw input ends inside frame {index}: {got} of {frame} bytes ({width}x{height} 4:2:0); check --size")]
    PartialFrame {
        index: u64,
        got: usize,
        frame: usize,
        width: usize,
        height: usize,
    },
    #[error("unknown input format {name}: expected a .y4m or raw 4:2:0 .yuv file (raw input needs --size WxH)")]
    UnknownFormat { name: String },
    #[error("bad frame size {0}: expected WxH with 2 <= W, H <= 16384, e.g. 176x144, qcif or cif")]
    BadSize(String),
    #[error("bad frame rate {0}: expected a positive number such as 30, 29.97 or 30000/1001")]
    BadRate(String),
    /// A frame whose size is not the one the sink or source was opened with.
    #[error("frame {index} is {got_width}x{got_height}, the video is {width}x{height}")]
    FrameSize {
        index: u64,
        got_width: usize,
        got_height: usize,
        width: usize,
        height: usize,
    },
    #[error("png {path}: {message}")]
    Png { path: String, message: String },
    #[error("{0}")]
    Frame(#[from] candide::CandideError),
}
