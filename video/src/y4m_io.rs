//! y4m (YUV4MPEG2), 8-bit 4:2:0 only: the header's colour-space tag ↔ chroma siting,
//! the streaming reader behind [`crate::FileSource`], and the header writer of
//! [`crate::Y4mSink`].

use crate::error::VideoError;
use crate::format::VideoFormat;
use candide::frame::chroma_size;
use candide::{ChromaSiting, Frame, Plane};
use std::cell::Cell;
use std::io::Read;
use std::rc::Rc;

/// The siting of a y4m colour space; anything but 8-bit 4:2:0 is refused.
fn siting_of(colorspace: y4m::Colorspace) -> Result<ChromaSiting, VideoError> {
    match colorspace {
        // Plain `C420` is centred, as in ffmpeg's reader.
        y4m::Colorspace::C420jpeg | y4m::Colorspace::C420 => Ok(ChromaSiting::Center),
        y4m::Colorspace::C420mpeg2 => Ok(ChromaSiting::Left),
        y4m::Colorspace::C420paldv => Ok(ChromaSiting::TopLeft),
        other => Err(VideoError::Y4m(format!(
            "only 8-bit 4:2:0 is supported, this file is {other:?}"
        ))),
    }
}

/// The y4m stream header of `format` (one line, with its newline). Written by hand
/// rather than by the y4m crate so that a sink can flush every frame into a pipe.
pub fn y4m_header(format: &VideoFormat) -> String {
    let colorspace = match format.siting {
        ChromaSiting::Center => "420jpeg",
        ChromaSiting::Left => "420mpeg2 XYSCSS=420MPEG2",
        ChromaSiting::TopLeft => "420paldv",
    };
    format!(
        "YUV4MPEG2 W{} H{} F{}:{} Ip A{}:{} C{colorspace}\n",
        format.width,
        format.height,
        format.fps.0,
        format.fps.1,
        format.pixel_aspect.0,
        format.pixel_aspect.1
    )
}

/// Counts the bytes the y4m decoder takes, to tell a clean end from a cut frame (the
/// y4m crate reports both as EOF).
pub(crate) struct Counting {
    inner: Box<dyn Read>,
    count: Rc<Cell<u64>>,
}

impl Read for Counting {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.count.set(self.count.get() + n as u64);
        Ok(n)
    }
}

/// Frames of a y4m stream, one at a time.
pub(crate) struct Y4mReader {
    decoder: Box<y4m::Decoder<Counting>>,
    count: Rc<Cell<u64>>,
    /// Bytes taken when the last whole frame was read.
    at_frame: u64,
    format: VideoFormat,
}

impl Y4mReader {
    pub(crate) fn new(reader: Box<dyn Read>) -> Result<Y4mReader, VideoError> {
        let count = Rc::new(Cell::new(0));
        let counting = Counting {
            inner: reader,
            count: count.clone(),
        };
        let decoder = y4m::decode(counting).map_err(|e| VideoError::Y4m(y4m_error(&e)))?;
        let siting = siting_of(decoder.get_colorspace())?;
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
            return Err(VideoError::Y4m(format!(
                "frame size {}x{} is out of range",
                format.width, format.height
            )));
        }
        Ok(Y4mReader {
            at_frame: count.get(),
            decoder: Box::new(decoder),
            count,
            format,
        })
    }

    pub(crate) fn format(&self) -> VideoFormat {
        self.format
    }

    /// Bytes of the stream header (all that was read before the first frame).
    pub(crate) fn header_bytes(&self) -> u64 {
        self.at_frame
    }

    /// Frame `index` (for messages), or None at a clean end.
    pub(crate) fn next_frame(&mut self, index: u64) -> Result<Option<Frame>, VideoError> {
        let (w, h) = (self.format.width, self.format.height);
        let (cw, ch) = chroma_size(w, h);
        match self.decoder.read_frame() {
            Ok(f) => {
                let frame = Frame::from_planes(
                    Plane::from_data(w, h, f.get_y_plane().to_vec())?,
                    Plane::from_data(cw, ch, f.get_u_plane().to_vec())?,
                    Plane::from_data(cw, ch, f.get_v_plane().to_vec())?,
                )?;
                self.at_frame = self.count.get();
                Ok(Some(frame))
            }
            Err(y4m::Error::EOF) if self.count.get() == self.at_frame => Ok(None),
            Err(y4m::Error::EOF) => Err(VideoError::Y4m(format!(
                "the input ends inside frame {index} ({} bytes of a {}-byte frame)",
                self.count.get() - self.at_frame,
                self.format.frame_bytes() + 6
            ))),
            Err(e) => Err(VideoError::Y4m(format!("frame {index}: {}", y4m_error(&e)))),
        }
    }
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
    fn header_round_trips_through_the_reader() {
        for siting in [
            ChromaSiting::Center,
            ChromaSiting::Left,
            ChromaSiting::TopLeft,
        ] {
            let format = VideoFormat {
                width: 6,
                height: 4,
                fps: (30000, 1001),
                pixel_aspect: (128, 117),
                siting,
            };
            let mut bytes = y4m_header(&format).into_bytes();
            bytes.extend_from_slice(b"FRAME\n");
            bytes.extend((0..format.frame_bytes()).map(|i| i as u8));
            let mut r = Y4mReader::new(Box::new(std::io::Cursor::new(bytes))).unwrap();
            assert_eq!(r.format(), format);
            let f = r.next_frame(0).unwrap().unwrap();
            assert_eq!(f.y.data[5], 5);
            assert!(r.next_frame(1).unwrap().is_none());
        }
    }

    #[test]
    fn other_colour_spaces_are_refused() {
        let bytes = b"YUV4MPEG2 W4 H4 F30:1 C444\nFRAME\n".to_vec();
        let e = Y4mReader::new(Box::new(std::io::Cursor::new(bytes)))
            .err()
            .map(|e| e.to_string());
        assert!(
            e.as_deref().is_some_and(|e| e.contains("only 8-bit 4:2:0")),
            "{e:?}"
        );
    }
}
