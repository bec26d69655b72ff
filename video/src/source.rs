//! Frame sources: 8-bit 4:2:0 frames one at a time, so that no reader holds a whole video.
//!
//! [`FileSource::open`] picks the reader: `.y4m` → y4m, `.yuv` → raw planar I420 (size
//! from [`RawOptions::size`] or a token of the file name, see [`crate::size_from_name`]);
//! anything else, and stdin, is sniffed for the y4m signature. A raw file whose length is
//! not a whole number of frames is refused up front; a raw pipe that ends inside a frame
//! is an error when that frame is read.

use crate::error::VideoError;
use crate::format::{size_from_name, VideoFormat};
use crate::y4m_io::Y4mReader;
use candide::frame::chroma_size;
use candide::{ChromaSiting, Frame, Plane};
use std::io::{self, BufRead, BufReader, Read};
use std::path::Path;
use std::time::Duration;

/// Anything that delivers frames: a file, a pipe, a camera.
pub trait FrameSource {
    /// The format of every frame this source delivers.
    fn format(&self) -> VideoFormat;

    /// The next frame, or None at the end of the input.
    fn next_frame(&mut self) -> Result<Option<Frame>, VideoError>;

    /// Number of frames, when known before reading (files of known length).
    fn frame_count(&self) -> Option<u64> {
        None
    }

    /// When the last frame returned was captured, from the source's own clock (a
    /// camera driver's timestamp); None for files, whose frames sit at their frame rate.
    fn timestamp(&self) -> Option<Duration> {
        None
    }
}

/// How to read raw input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawOptions {
    /// Frame size; None: from the file name.
    pub size: Option<(usize, usize)>,
    pub fps: (u32, u32),
}

impl Default for RawOptions {
    fn default() -> Self {
        RawOptions {
            size: None,
            fps: (30, 1),
        }
    }
}

enum Reader {
    Y4m(Y4mReader),
    Raw { reader: Box<dyn Read>, buf: Vec<u8> },
}

/// Frames from a y4m or raw 4:2:0 file, pipe or stdin.
pub struct FileSource {
    reader: Reader,
    format: VideoFormat,
    frame_count: Option<u64>,
    next: u64,
}

const Y4M_MAGIC: &[u8] = b"YUV4MPEG2";

impl FileSource {
    /// Opens `path` (`-` = stdin). `.y4m` and `.yuv` decide by extension, other names
    /// (and stdin) by sniffing the y4m signature; raw input needs a size from `raw.size`
    /// or from the file name.
    pub fn open(path: &str, raw: RawOptions) -> Result<FileSource, VideoError> {
        if path == "-" {
            return FileSource::from_reader(Box::new(io::stdin().lock()), "stdin", raw, None);
        }
        let file = std::fs::File::open(path)
            .map_err(|e| io::Error::new(e.kind(), format!("cannot open {path}: {e}")))?;
        let len = file.metadata().ok().map(|m| m.len());
        let ext = Path::new(path)
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        let reader: Box<dyn Read> = Box::new(BufReader::with_capacity(1 << 16, file));
        match ext.as_deref() {
            Some("y4m") => FileSource::y4m(reader, len),
            Some("yuv") => FileSource::raw(reader, path, raw, len),
            _ => FileSource::from_reader(reader, path, raw, len),
        }
    }

    /// Sniffs the y4m signature; otherwise raw if a size is known, else an error.
    /// `len`: the input's length in bytes, when known (it gives the frame count).
    pub fn from_reader(
        reader: Box<dyn Read>,
        name: &str,
        raw: RawOptions,
        len: Option<u64>,
    ) -> Result<FileSource, VideoError> {
        let mut reader = BufReader::with_capacity(1 << 16, reader);
        let head = reader.fill_buf()?;
        let is_y4m = head.starts_with(Y4M_MAGIC);
        let reader: Box<dyn Read> = Box::new(reader);
        if is_y4m {
            FileSource::y4m(reader, len)
        } else if raw.size.is_some() || size_from_name(name).is_some() {
            FileSource::raw(reader, name, raw, len)
        } else {
            Err(VideoError::UnknownFormat {
                name: name.to_string(),
            })
        }
    }

    /// A y4m file of known length whose frames carry no parameters holds exactly
    /// (length − header) / (6 + frame bytes) frames: the count goes into the stream
    /// header, so a decoder that loses the last packets still outputs every frame.
    fn y4m(reader: Box<dyn Read>, len: Option<u64>) -> Result<FileSource, VideoError> {
        let y4m = Y4mReader::new(reader)?;
        let format = y4m.format();
        let frame_count = len.and_then(|len| {
            let per = format.frame_bytes() as u64 + 6;
            let body = len.saturating_sub(y4m.header_bytes());
            body.is_multiple_of(per).then_some(body / per)
        });
        Ok(FileSource {
            reader: Reader::Y4m(y4m),
            format,
            frame_count,
            next: 0,
        })
    }

    fn raw(
        reader: Box<dyn Read>,
        name: &str,
        raw: RawOptions,
        len: Option<u64>,
    ) -> Result<FileSource, VideoError> {
        let Some((width, height)) = raw.size.or_else(|| size_from_name(name)) else {
            return Err(VideoError::NoSize {
                name: name.to_string(),
            });
        };
        let format = VideoFormat {
            width,
            height,
            fps: raw.fps,
            pixel_aspect: (1, 1),
            siting: ChromaSiting::Center,
        };
        let frame = format.frame_bytes();
        let mut frame_count = None;
        if let Some(len) = len {
            if !len.is_multiple_of(frame as u64) {
                return Err(VideoError::PartialFile {
                    name: name.to_string(),
                    len,
                    width,
                    height,
                    frame,
                });
            }
            frame_count = Some(len / frame as u64);
        }
        Ok(FileSource {
            reader: Reader::Raw {
                reader,
                buf: vec![0; frame],
            },
            format,
            frame_count,
            next: 0,
        })
    }

    /// Whether the input is y4m (else raw planar 4:2:0).
    pub fn is_y4m(&self) -> bool {
        matches!(self.reader, Reader::Y4m(_))
    }
}

impl FrameSource for FileSource {
    fn format(&self) -> VideoFormat {
        self.format
    }

    fn frame_count(&self) -> Option<u64> {
        self.frame_count
    }

    fn next_frame(&mut self) -> Result<Option<Frame>, VideoError> {
        let (w, h) = (self.format.width, self.format.height);
        let frame = match &mut self.reader {
            Reader::Y4m(r) => match r.next_frame(self.next)? {
                Some(f) => f,
                None => return Ok(None),
            },
            Reader::Raw { reader, buf } => {
                let got = read_full(reader, buf)?;
                if got == 0 {
                    return Ok(None);
                }
                if got < buf.len() {
                    return Err(VideoError::PartialFrame {
                        index: self.next,
                        got,
                        frame: buf.len(),
                        width: w,
                        height: h,
                    });
                }
                let (cw, ch) = chroma_size(w, h);
                let (y, rest) = buf.split_at(w * h);
                let (u, v) = rest.split_at(cw * ch);
                Frame::from_planes(
                    Plane::from_data(w, h, y.to_vec())?,
                    Plane::from_data(cw, ch, u.to_vec())?,
                    Plane::from_data(cw, ch, v.to_vec())?,
                )?
            }
        };
        self.next += 1;
        Ok(Some(frame))
    }
}

impl Iterator for FileSource {
    type Item = Result<Frame, VideoError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_frame().transpose()
    }
}

/// A whole video file read into memory (tests and tools on short clips).
pub fn read_all(path: impl AsRef<Path>) -> Result<(VideoFormat, Vec<Frame>), VideoError> {
    let path = path.as_ref();
    let name = path.to_string_lossy();
    let source = FileSource::open(&name, RawOptions::default())?;
    let format = source.format();
    let frames = source.collect::<Result<Vec<_>, _>>()?;
    Ok((format, frames))
}

/// Reads until `buf` is full or the input ends; returns the bytes read.
fn read_full(reader: &mut dyn Read, buf: &mut [u8]) -> io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match reader.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_frames_are_cut_and_partial_files_refused() {
        let format = (6usize, 4usize);
        let frame = Frame::byte_len(format.0, format.1);
        let data: Vec<u8> = (0..frame * 2).map(|i| i as u8).collect();
        let raw = RawOptions {
            size: Some(format),
            fps: (25, 1),
        };
        let mut s = FileSource::raw(
            Box::new(io::Cursor::new(data.clone())),
            "x.yuv",
            raw,
            Some(data.len() as u64),
        )
        .unwrap();
        assert_eq!(s.frame_count(), Some(2));
        let f0 = s.next_frame().unwrap().unwrap();
        assert_eq!(f0.y.data[..], data[..24]);
        assert_eq!(f0.u.data[..], data[24..30]);
        let f1 = s.next_frame().unwrap().unwrap();
        assert_eq!(f1.v.data[..], data[frame + 30..frame * 2]);
        assert!(s.next_frame().unwrap().is_none());

        let short = data[..frame + 5].to_vec();
        let e = FileSource::raw(
            Box::new(io::Cursor::new(short.clone())),
            "x.yuv",
            raw,
            Some(short.len() as u64),
        )
        .err()
        .unwrap();
        assert!(
            e.to_string().contains(&format!("{frame} bytes each")),
            "{e}"
        );
        // Without a known length (a pipe) the partial frame is found when read.
        let mut s = FileSource::raw(Box::new(io::Cursor::new(short)), "-", raw, None).unwrap();
        assert!(s.next_frame().unwrap().is_some());
        assert!(matches!(
            s.next_frame(),
            Err(VideoError::PartialFrame { got: 5, .. })
        ));
    }

    #[test]
    fn y4m_length_gives_the_frame_count() {
        let format = VideoFormat::new(6, 4, (30, 1));
        let mut bytes = crate::y4m_header(&format).into_bytes();
        for _ in 0..3 {
            bytes.extend_from_slice(b"FRAME\n");
            bytes.extend(std::iter::repeat_n(7u8, format.frame_bytes()));
        }
        let len = bytes.len() as u64;
        let s = FileSource::from_reader(
            Box::new(io::Cursor::new(bytes)),
            "-",
            RawOptions::default(),
            Some(len),
        )
        .unwrap();
        assert!(s.is_y4m());
        assert_eq!(s.frame_count(), Some(3));
        assert_eq!(s.count(), 3);
    }
}
