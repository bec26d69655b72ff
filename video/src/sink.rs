//! Where frames go: a y4m stream (file or pipe) or one PNG per frame.

use crate::error::VideoError;
use crate::format::VideoFormat;
use crate::rgb::to_rgb;
use candide::Frame;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A frame consumer: a file, a pipe, a window.
pub trait FrameSink {
    /// Takes frame `index` of the video (indices come in order).
    fn write_frame(&mut self, index: u64, frame: &Frame) -> Result<(), VideoError>;

    /// Pushes buffered bytes out (a pipe consumer sees the frame now).
    fn flush(&mut self) -> Result<(), VideoError> {
        Ok(())
    }
}

/// y4m with the format's size, frame rate, pixel aspect and chroma siting.
pub struct Y4mSink<W: Write> {
    writer: W,
    format: VideoFormat,
}

impl<W: Write> Y4mSink<W> {
    /// Writes the y4m header for `format`.
    pub fn new(mut writer: W, format: &VideoFormat) -> Result<Y4mSink<W>, VideoError> {
        writer.write_all(crate::y4m_header(format).as_bytes())?;
        Ok(Y4mSink {
            writer,
            format: *format,
        })
    }

    /// The writer back (flushed).
    pub fn into_inner(mut self) -> Result<W, VideoError> {
        self.writer.flush()?;
        Ok(self.writer)
    }
}

impl<W: Write> FrameSink for Y4mSink<W> {
    fn write_frame(&mut self, index: u64, f: &Frame) -> Result<(), VideoError> {
        self.format.check(index, f)?;
        self.writer.write_all(b"FRAME\n")?;
        for p in [&f.y, &f.u, &f.v] {
            self.writer.write_all(&p.data)?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), VideoError> {
        Ok(self.writer.flush()?)
    }
}

/// One RGB PNG per frame, `DIR/frameNNNN.png` (BT.601 limited range, chroma at its
/// siting).
pub struct PngSink {
    dir: PathBuf,
    format: VideoFormat,
}

impl PngSink {
    /// Creates `dir` if needed.
    pub fn new(dir: &Path, format: &VideoFormat) -> Result<PngSink, VideoError> {
        std::fs::create_dir_all(dir).map_err(|e| {
            std::io::Error::new(e.kind(), format!("cannot create {}: {e}", dir.display()))
        })?;
        Ok(PngSink {
            dir: dir.to_path_buf(),
            format: *format,
        })
    }

    pub fn path(&self, index: u64) -> PathBuf {
        self.dir.join(format!("frame{index:04}.png"))
    }
}

impl FrameSink for PngSink {
    fn write_frame(&mut self, index: u64, f: &Frame) -> Result<(), VideoError> {
        self.format.check(index, f)?;
        let path = self.path(index);
        to_rgb(f, self.format.siting)
            .save(&path)
            .map_err(|e| VideoError::Png {
                path: path.display().to_string(),
                message: e.to_string(),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn y4m_sink_writes_header_and_whole_frames_only() {
        let format = VideoFormat::new(4, 2, (25, 1));
        let mut sink = Y4mSink::new(Vec::new(), &format).unwrap();
        sink.write_frame(0, &Frame::filled(4, 2, 1, 2, 3)).unwrap();
        assert!(matches!(
            sink.write_frame(1, &Frame::filled(2, 2, 1, 2, 3)),
            Err(VideoError::FrameSize { index: 1, .. })
        ));
        let bytes = sink.into_inner().unwrap();
        let header = "YUV4MPEG2 W4 H2 F25:1 Ip A1:1 C420jpeg\n";
        assert_eq!(&bytes[..header.len()], header.as_bytes());
        assert_eq!(bytes.len(), header.len() + 6 + 8 + 2 + 2);
    }
}
