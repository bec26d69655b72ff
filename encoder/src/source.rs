//! Frame sources: 8-bit 4:2:0 frames read one at a time from a y4m stream or from raw
//! planar `.yuv` (I420), so that the encoder never holds the whole input.
//!
//! - [`FrameSource::open`] picks the reader: `.y4m` → y4m, `.yuv` → raw (size from
//!   `--size` or from a token of the file name, see [`size_from_name`]); anything else is
//!   sniffed for the y4m signature.
//! - A raw file whose length is not a whole number of frames is refused up front; a raw
//!   pipe that ends inside a frame is an error when that frame is read.

use candide::frame::chroma_size;
use candide::{ChromaSiting, Frame, Plane};
use std::io::{self, BufRead, BufReader, Read};
use std::path::Path;

/// The frame format of a source (what the stream header will carry).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VideoFormat {
    pub width: usize,
    pub height: usize,
    /// Frame rate as (numerator, denominator).
    pub fps: (u32, u32),
    /// Pixel aspect (pixel width / height) as (numerator, denominator).
    pub pixel_aspect: (u32, u32),
    pub siting: ChromaSiting,
}

impl VideoFormat {
    pub fn fps_f64(&self) -> f64 {
        self.fps.0 as f64 / self.fps.1.max(1) as f64
    }

    pub fn pixel_aspect_f64(&self) -> f64 {
        if self.pixel_aspect.0 == 0 || self.pixel_aspect.1 == 0 {
            1.0
        } else {
            self.pixel_aspect.0 as f64 / self.pixel_aspect.1 as f64
        }
    }

    /// Bytes of one raw 4:2:0 frame.
    pub fn frame_bytes(&self) -> usize {
        Frame::byte_len(self.width, self.height)
    }

    /// What the face networks need to know of the pixels: aspect and chroma siting.
    pub fn frame_format(&self) -> facecodec_facemesh::FrameFormat {
        facecodec_facemesh::FrameFormat::new(self.pixel_aspect_f64(), self.siting)
    }
}

/// Frame-source errors are the crate's one error type.
pub use crate::EncoderError as SourceError;

/// Parses `WxH`, `qcif`, `cif`, `sqcif`, `4cif` (case-insensitive).
pub fn parse_size(text: &str) -> Result<(usize, usize), SourceError> {
    size_token(text).ok_or_else(|| SourceError::BadSize(text.to_string()))
}

fn size_token(token: &str) -> Option<(usize, usize)> {
    let t = token.to_ascii_lowercase();
    let named = match t.as_str() {
        "sqcif" => Some((128, 96)),
        "qcif" => Some((176, 144)),
        "cif" => Some((352, 288)),
        "4cif" => Some((704, 576)),
        "16cif" => Some((1408, 1152)),
        _ => None,
    };
    if named.is_some() {
        return named;
    }
    let (w, h) = t.split_once('x')?;
    if w.is_empty() || h.is_empty() || !w.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    if !h.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let (w, h): (usize, usize) = (w.parse().ok()?, h.parse().ok()?);
    ((2..=16_384).contains(&w) && (2..=16_384).contains(&h)).then_some((w, h))
}

/// The frame size named by a whole token of a file name (tokens are delimited by
/// anything not alphanumeric): `carphone_qcif.yuv` → 176x144, `foo-352x288.yuv` →
/// 352x288; `qcif` is not read as `cif`. The first token that names a size wins.
pub fn size_from_name(name: &str) -> Option<(usize, usize)> {
    let file = Path::new(name)
        .file_name()
        .and_then(|f| f.to_str())
        .unwrap_or(name);
    file.split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|t| !t.is_empty())
        .find_map(size_token)
}

/// Parses a frame rate: `30`, `29.97`, `30000/1001`, `25:1`.
pub fn parse_rate(text: &str) -> Result<(u32, u32), SourceError> {
    let bad = || SourceError::BadRate(text.to_string());
    if let Some((n, d)) = text.split_once(['/', ':']) {
        let n: u32 = n.trim().parse().map_err(|_| bad())?;
        let d: u32 = d.trim().parse().map_err(|_| bad())?;
        return if n > 0 && d > 0 {
            Ok((n, d))
        } else {
            Err(bad())
        };
    }
    let v: f64 = text.trim().parse().map_err(|_| bad())?;
    if !(v.is_finite() && v > 0.0 && v <= 1000.0) {
        return Err(bad());
    }
    if (v - v.round()).abs() < 1e-9 {
        return Ok((v.round() as u32, 1));
    }
    // 29.97 → 30000/1001 and friends, else a millesimal fraction.
    for base in [24.0f64, 30.0, 60.0, 120.0] {
        if (v - base * 1000.0 / 1001.0).abs() < 0.006 {
            return Ok(((base * 1000.0) as u32, 1001));
        }
    }
    Ok(((v * 1000.0).round() as u32, 1000))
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

/// Counts the bytes the y4m decoder takes, to tell a clean end from a cut frame (the
/// y4m crate reports both as EOF).
struct Counting {
    inner: Box<dyn Read>,
    count: std::rc::Rc<std::cell::Cell<u64>>,
}

impl Read for Counting {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.count.set(self.count.get() + n as u64);
        Ok(n)
    }
}

enum Inner {
    Y4m {
        decoder: Box<y4m::Decoder<Counting>>,
        count: std::rc::Rc<std::cell::Cell<u64>>,
        /// Bytes taken when the last whole frame was read.
        at_frame: u64,
    },
    Raw {
        reader: Box<dyn Read>,
        buf: Vec<u8>,
    },
}

/// Frames one at a time from a y4m or raw 4:2:0 input.
pub struct FrameSource {
    inner: Inner,
    format: VideoFormat,
    /// Frames in the input, when known in advance (raw files).
    frame_count: Option<u64>,
    next: u64,
}

const Y4M_MAGIC: &[u8] = b"YUV4MPEG2";

impl FrameSource {
    /// Opens `path` (`-` = stdin). `.y4m` and `.yuv` decide by extension, other names
    /// (and stdin) by sniffing the y4m signature; raw input needs a size from `raw.size`
    /// or from the file name.
    pub fn open(path: &str, raw: RawOptions) -> Result<FrameSource, SourceError> {
        if path == "-" {
            return FrameSource::from_reader(Box::new(io::stdin().lock()), "stdin", raw, None);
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
            Some("y4m") => FrameSource::y4m(reader).map(|s| s.with_y4m_length(len)),
            Some("yuv") => FrameSource::raw(reader, path, raw, len),
            _ => FrameSource::from_reader(reader, path, raw, len),
        }
    }

    /// Sniffs the y4m signature; otherwise raw if a size is known, else an error.
    pub fn from_reader(
        reader: Box<dyn Read>,
        name: &str,
        raw: RawOptions,
        len: Option<u64>,
    ) -> Result<FrameSource, SourceError> {
        let mut reader = BufReader::with_capacity(1 << 16, reader);
        let head = reader.fill_buf()?;
        let is_y4m = head.starts_with(Y4M_MAGIC);
        let reader: Box<dyn Read> = Box::new(reader);
        if is_y4m {
            FrameSource::y4m(reader).map(|s| s.with_y4m_length(len))
        } else if raw.size.is_some() || size_from_name(name).is_some() {
            FrameSource::raw(reader, name, raw, len)
        } else {
            Err(SourceError::UnknownFormat {
                name: name.to_string(),
            })
        }
    }

    fn y4m(reader: Box<dyn Read>) -> Result<FrameSource, SourceError> {
        let count = std::rc::Rc::new(std::cell::Cell::new(0));
        let counting = Counting {
            inner: reader,
            count: count.clone(),
        };
        let decoder = y4m::decode(counting).map_err(|e| SourceError::Y4m(y4m_error(&e)))?;
        let siting = match decoder.get_colorspace() {
            y4m::Colorspace::C420jpeg | y4m::Colorspace::C420 => ChromaSiting::Center,
            y4m::Colorspace::C420mpeg2 => ChromaSiting::Left,
            y4m::Colorspace::C420paldv => ChromaSiting::TopLeft,
            other => {
                return Err(SourceError::Y4m(format!(
                    "only 8-bit 4:2:0 is supported, this file is {other:?}"
                )))
            }
        };
        let rate = decoder.get_framerate();
        let aspect = decoder.get_pixel_aspect();
        let fit = |v: usize| u32::try_from(v).unwrap_or(0);
        let (mut fps, mut par) = (
            (fit(rate.num), fit(rate.den)),
            (fit(aspect.num), fit(aspect.den)),
        );
        if fps.0 == 0 || fps.1 == 0 {
            fps = (30, 1);
        }
        if par.0 == 0 || par.1 == 0 {
            par = (1, 1);
        }
        let format = VideoFormat {
            width: decoder.get_width(),
            height: decoder.get_height(),
            fps,
            pixel_aspect: par,
            siting,
        };
        if !(2..=16_384).contains(&format.width) || !(2..=16_384).contains(&format.height) {
            return Err(SourceError::Y4m(format!(
                "frame size {}x{} is out of range",
                format.width, format.height
            )));
        }
        Ok(FrameSource {
            inner: Inner::Y4m {
                at_frame: count.get(),
                decoder: Box::new(decoder),
                count,
            },
            format,
            frame_count: None,
            next: 0,
        })
    }

    fn raw(
        reader: Box<dyn Read>,
        name: &str,
        raw: RawOptions,
        len: Option<u64>,
    ) -> Result<FrameSource, SourceError> {
        let (width, height) = match raw.size.or_else(|| size_from_name(name)) {
            Some(s) => s,
            None => {
                return Err(SourceError::NoSize {
                    name: name.to_string(),
                })
            }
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
                return Err(SourceError::PartialFile {
                    name: name.to_string(),
                    len,
                    width,
                    height,
                    frame,
                });
            }
            frame_count = Some(len / frame as u64);
        }
        Ok(FrameSource {
            inner: Inner::Raw {
                reader,
                buf: vec![0; frame],
            },
            format,
            frame_count,
            next: 0,
        })
    }

    /// A y4m file of known length whose frames carry no parameters holds exactly
    /// (length − header) / (6 + frame bytes) frames: the count goes into the stream
    /// header, so a decoder that loses the last packets still outputs every frame.
    fn with_y4m_length(mut self, len: Option<u64>) -> FrameSource {
        if let (Some(len), Inner::Y4m { at_frame, .. }) = (len, &self.inner) {
            let per = self.format.frame_bytes() as u64 + 6;
            let body = len.saturating_sub(*at_frame);
            if body.is_multiple_of(per) {
                self.frame_count = Some(body / per);
            }
        }
        self
    }

    pub fn format(&self) -> VideoFormat {
        self.format
    }

    /// Number of frames, when known before reading (raw files).
    pub fn frame_count(&self) -> Option<u64> {
        self.frame_count
    }

    /// The next frame, or None at the end of the input.
    pub fn next_frame(&mut self) -> Result<Option<Frame>, SourceError> {
        let (w, h) = (self.format.width, self.format.height);
        let (cw, ch) = chroma_size(w, h);
        let frame = match &mut self.inner {
            Inner::Y4m {
                decoder,
                count,
                at_frame,
            } => match decoder.read_frame() {
                Ok(f) => {
                    let frame = Frame::from_planes(
                        Plane::from_data(w, h, f.get_y_plane().to_vec())?,
                        Plane::from_data(cw, ch, f.get_u_plane().to_vec())?,
                        Plane::from_data(cw, ch, f.get_v_plane().to_vec())?,
                    )?;
                    *at_frame = count.get();
                    frame
                }
                Err(y4m::Error::EOF) if count.get() == *at_frame => return Ok(None),
                Err(y4m::Error::EOF) => {
                    return Err(SourceError::Y4m(format!(
                        "the input ends inside frame {} ({} bytes of a {}-byte frame)",
                        self.next,
                        count.get() - *at_frame,
                        self.format.frame_bytes() + 6
                    )))
                }
                Err(e) => {
                    return Err(SourceError::Y4m(format!(
                        "frame {}: {}",
                        self.next,
                        y4m_error(&e)
                    )))
                }
            },
            Inner::Raw { reader, buf } => {
                let got = read_full(reader, buf)?;
                if got == 0 {
                    return Ok(None);
                }
                if got < buf.len() {
                    return Err(SourceError::PartialFrame {
                        index: self.next,
                        got,
                        frame: buf.len(),
                        width: w,
                        height: h,
                    });
                }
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

impl Iterator for FrameSource {
    type Item = Result<Frame, SourceError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_frame().transpose()
    }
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

fn y4m_error(e: &y4m::Error) -> String {
    match e {
        y4m::Error::EOF => "the input ends before the y4m header or inside a frame".into(),
        y4m::Error::BadInput => "malformed y4m header".into(),
        y4m::Error::UnknownColorspace => "unknown y4m colour space".into(),
        y4m::Error::ParseError(p) => format!("malformed y4m header ({p})"),
        y4m::Error::IoError(io) => format!("{io}"),
        y4m::Error::OutOfMemory => "y4m frame too large".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_come_from_whole_name_tokens() {
        assert_eq!(size_from_name("carphone_qcif.yuv"), Some((176, 144)));
        assert_eq!(size_from_name("/a/b/akiyo_cif.yuv"), Some((352, 288)));
        assert_eq!(size_from_name("clip-640x480-30.yuv"), Some((640, 480)));
        assert_eq!(size_from_name("QCIF.yuv"), Some((176, 144)));
        // "qcif" is not "cif"; "xcif" and "mycif" are no sizes at all.
        assert_eq!(size_from_name("mycif.yuv"), None);
        assert_eq!(size_from_name("clip.yuv"), None);
        assert_eq!(size_from_name("0x0.yuv"), None);
        // Directories do not count.
        assert_eq!(size_from_name("/data/qcif/clip.yuv"), None);
    }

    #[test]
    fn rates_parse_as_fractions() {
        assert_eq!(parse_rate("30").ok(), Some((30, 1)));
        assert_eq!(parse_rate("29.97").ok(), Some((30000, 1001)));
        assert_eq!(parse_rate("30000/1001").ok(), Some((30000, 1001)));
        assert_eq!(parse_rate("12.5").ok(), Some((12500, 1000)));
        assert!(parse_rate("0").is_err());
        assert!(parse_rate("fast").is_err());
        assert!(parse_rate("1/0").is_err());
    }

    #[test]
    fn raw_frames_are_cut_and_partial_files_refused() {
        let format = (6usize, 4usize);
        let frame = Frame::byte_len(format.0, format.1);
        let data: Vec<u8> = (0..frame * 2).map(|i| i as u8).collect();
        let raw = RawOptions {
            size: Some(format),
            fps: (25, 1),
        };
        let mut s = FrameSource::raw(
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
        let e = FrameSource::raw(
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
        let mut s = FrameSource::raw(Box::new(io::Cursor::new(short)), "-", raw, None).unwrap();
        assert!(s.next_frame().unwrap().is_some());
        assert!(matches!(
            s.next_frame(),
            Err(SourceError::PartialFrame { got: 5, .. })
        ));
    }
}
