//! y4m reading and writing for tests and tools (4:2:0, 8-bit), on the `y4m` crate.

use crate::ToolError;
use candide::{ChromaSiting, Frame, Plane};
use std::io::{Read, Write};

/// What a y4m header says about its frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VideoInfo {
    pub width: usize,
    pub height: usize,
    pub fps: [u32; 2],
    /// Pixel aspect ratio as (num, den); (1, 1) for square pixels.
    pub pixel_aspect: [u32; 2],
    pub siting: ChromaSiting,
}

impl VideoInfo {
    pub fn pixel_aspect_f64(&self) -> f64 {
        if self.pixel_aspect[0] == 0 || self.pixel_aspect[1] == 0 {
            1.0
        } else {
            self.pixel_aspect[0] as f64 / self.pixel_aspect[1] as f64
        }
    }
}

/// Reads a whole 4:2:0 y4m stream.
pub fn read_y4m(reader: impl Read) -> Result<(VideoInfo, Vec<Frame>), ToolError> {
    let mut decoder = y4m::decode(reader).map_err(|e| ToolError::Y4m(format!("{e:?}")))?;
    let siting = match decoder.get_colorspace() {
        // Plain `C420` is centred as in ffmpeg's reader.
        y4m::Colorspace::C420jpeg | y4m::Colorspace::C420 => ChromaSiting::Center,
        y4m::Colorspace::C420mpeg2 => ChromaSiting::Left,
        y4m::Colorspace::C420paldv => ChromaSiting::TopLeft,
        other => {
            return Err(ToolError::Y4m(format!(
                "only 8-bit 4:2:0 is supported, not {other:?}"
            )))
        }
    };
    let aspect = decoder.get_pixel_aspect();
    let rate = decoder.get_framerate();
    let info = VideoInfo {
        width: decoder.get_width(),
        height: decoder.get_height(),
        fps: [rate.num as u32, rate.den as u32],
        pixel_aspect: [aspect.num as u32, aspect.den as u32],
        siting,
    };
    let (cw, ch) = candide::frame::chroma_size(info.width, info.height);
    let mut frames = Vec::new();
    loop {
        match decoder.read_frame() {
            Ok(f) => frames.push(Frame::from_planes(
                Plane::from_data(info.width, info.height, f.get_y_plane().to_vec())?,
                Plane::from_data(cw, ch, f.get_u_plane().to_vec())?,
                Plane::from_data(cw, ch, f.get_v_plane().to_vec())?,
            )?),
            Err(y4m::Error::EOF) => break,
            Err(e) => return Err(ToolError::Y4m(format!("{e:?}"))),
        }
    }
    Ok((info, frames))
}

/// Writes frames as a 4:2:0 y4m stream.
pub fn write_y4m<'a>(
    writer: impl Write,
    info: &VideoInfo,
    frames: impl IntoIterator<Item = &'a Frame>,
) -> Result<(), ToolError> {
    let mut encoder = y4m_encoder(writer, info)?;
    for f in frames {
        write_frame(&mut encoder, f)?;
    }
    Ok(())
}

/// An encoder with the header written, for streaming frame by frame.
pub fn y4m_encoder<W: Write>(writer: W, info: &VideoInfo) -> Result<y4m::Encoder<W>, ToolError> {
    let colorspace = match info.siting {
        ChromaSiting::Center => y4m::Colorspace::C420jpeg,
        ChromaSiting::Left => y4m::Colorspace::C420mpeg2,
        ChromaSiting::TopLeft => y4m::Colorspace::C420paldv,
    };
    y4m::encode(
        info.width,
        info.height,
        y4m::Ratio::new(info.fps[0] as usize, info.fps[1] as usize),
    )
    .with_colorspace(colorspace)
    .with_pixel_aspect(y4m::Ratio::new(
        info.pixel_aspect[0] as usize,
        info.pixel_aspect[1] as usize,
    ))
    .write_header(writer)
    .map_err(|e| ToolError::Y4m(format!("{e:?}")))
}

pub fn write_frame<W: Write>(encoder: &mut y4m::Encoder<W>, f: &Frame) -> Result<(), ToolError> {
    encoder
        .write_frame(&y4m::Frame::new([&f.y.data, &f.u.data, &f.v.data], None))
        .map_err(|e| ToolError::Y4m(format!("{e:?}")))
}
