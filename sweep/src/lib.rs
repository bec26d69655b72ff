//! # facecodec-sweep: rate against face PSNR, beside the codecs people already use
//!
//! A sweep is many independent points (sequence × codec × setting). Each sequence is
//! read once and its face masks found once ([`original::Original`]: the face oval of
//! the 468-point mesh on every original frame, the project's face region); every
//! point of it is then measured on those same masks and frames:
//! - facecodec through the library in-process ([`point::facecodec`]: the [`Encoder`]
//!   and [`Decoder`] of the `encode` and `decode` programs, the same stream bytes);
//! - libaom-av1 and libx264 through ffmpeg ([`ffmpeg`]), decoded back.
//!
//! The results are [`row::Row`]s (one CSV row per point), per-frame figures, and the
//! decoded frames a contact sheet shows ([`sheet`]); [`plot`] draws them. The `sweep`
//! program schedules points over the cores.
//!
//! [`Encoder`]: facecodec_encoder::Encoder
//! [`Decoder`]: facecodec_decoder::Decoder

pub mod ffmpeg;
pub mod original;
pub mod plot;
pub mod point;
pub mod row;
pub mod sheet;

/// The one error type of the sweep crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SweepError {
    #[error("{0}")]
    Video(#[from] facecodec_video::VideoError),
    #[error("quality: {0}")]
    Quality(#[from] facecodec_quality::QualityError),
    #[error("encode: {0}")]
    Encode(#[from] facecodec_encoder::EncoderError),
    #[error("decode: {0}")]
    Decode(#[from] facecodec_decoder::DecodeError),
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("CSV: {0}")]
    Csv(#[from] csv::Error),
    #[error("{0}")]
    Image(#[from] image::ImageError),
    #[error("no face found on any frame")]
    NoFace,
    #[error("the sequence has no frames")]
    Empty,
    #[error("{0}")]
    Ffmpeg(String),
    #[error("plot: {0}")]
    Plot(String),
    #[error("decoded {decoded} frames of {frames}")]
    FrameCount { decoded: u64, frames: u64 },
    #[error("decoded frame {index} came where frame {expected} was due")]
    FrameOrder { index: u64, expected: u64 },
    #[error("not a sweep.csv of this version: its header is {found}, expected {expected}")]
    Header { found: String, expected: String },
    #[error("interrupted")]
    Interrupted,
    /// A bug: the job's code panicked (the message says where).
    #[error("panicked: {0}")]
    Panicked(String),
    /// More frames than a sweep holds in memory for one sequence.
    #[error(
        "{frames} frames of {width}x{height}: over the {limit_mb} MB a sweep holds of one sequence"
    )]
    TooLarge {
        frames: u64,
        width: usize,
        height: usize,
        limit_mb: u64,
    },
}

/// How a long piece of work reports progress and hears that it should stop.
pub trait Progress: Sync {
    /// `frames` more frames done.
    fn advance(&self, frames: u64);
    /// The user asked to stop (Ctrl-C): the work ends with [`SweepError::Interrupted`].
    fn stop(&self) -> bool {
        false
    }
}

/// Progress nobody watches.
pub struct Quiet;

impl Progress for Quiet {
    fn advance(&self, _frames: u64) {}
}
