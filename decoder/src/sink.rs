//! Where decoded frames go: a y4m stream (file or pipe) or one PNG per frame.

use crate::{DecodeError, Result};
use candide::{ChromaSiting, Frame};
use facecodec_protocol::Header;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A frame consumer.
pub trait FrameSink {
    fn write_frame(&mut self, index: u64, frame: &Frame) -> Result<()>;
    /// Pushes buffered bytes out (a pipe consumer sees the frame now).
    fn flush(&mut self) -> Result<()> {
        Ok(())
    }
}

/// y4m with the stream header's size, frame rate, pixel aspect and chroma siting
/// (written directly, so that every frame can be flushed into a pipe).
pub struct Y4mSink<W: Write> {
    writer: W,
    size: (usize, usize),
}

impl<W: Write> Y4mSink<W> {
    /// Writes the y4m header for the stream header `h`.
    pub fn new(mut writer: W, h: &Header) -> Result<Y4mSink<W>> {
        let colorspace = match h.chroma_siting {
            ChromaSiting::Center => "420jpeg",
            ChromaSiting::Left => "420mpeg2 XYSCSS=420MPEG2",
            ChromaSiting::TopLeft => "420paldv",
        };
        writeln!(
            writer,
            "YUV4MPEG2 W{} H{} F{}:{} Ip A{}:{} C{colorspace}",
            h.width, h.height, h.fps.0, h.fps.1, h.pixel_aspect.0, h.pixel_aspect.1
        )?;
        Ok(Y4mSink {
            writer,
            size: (h.width as usize, h.height as usize),
        })
    }
}

impl<W: Write> FrameSink for Y4mSink<W> {
    fn write_frame(&mut self, _index: u64, f: &Frame) -> Result<()> {
        if (f.width(), f.height()) != self.size {
            return Err(DecodeError::Y4m(format!(
                "frame is {}x{}, the y4m stream is {}x{}",
                f.width(),
                f.height(),
                self.size.0,
                self.size.1
            )));
        }
        self.writer.write_all(b"FRAME\n")?;
        for p in [&f.y, &f.u, &f.v] {
            self.writer.write_all(&p.data)?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        Ok(self.writer.flush()?)
    }
}

/// One RGB PNG per frame, `DIR/frameNNNN.png` (BT.601 limited range).
pub struct PngSink {
    dir: PathBuf,
    siting: ChromaSiting,
}

impl PngSink {
    pub fn new(dir: &Path, siting: ChromaSiting) -> Result<PngSink> {
        std::fs::create_dir_all(dir)?;
        Ok(PngSink {
            dir: dir.to_path_buf(),
            siting,
        })
    }

    pub fn path(&self, index: u64) -> PathBuf {
        self.dir.join(format!("frame{index:04}.png"))
    }
}

impl FrameSink for PngSink {
    fn write_frame(&mut self, index: u64, f: &Frame) -> Result<()> {
        to_rgb(f, self.siting).save(self.path(index))?;
        Ok(())
    }
}

/// 4:2:0 (BT.601, limited range) to RGB, chroma bilinear at its siting.
pub fn to_rgb(f: &Frame, siting: ChromaSiting) -> image::RgbImage {
    let (w, h) = (f.width(), f.height());
    let (ox, oy) = siting.offset();
    let mut img = image::RgbImage::new(w as u32, h as u32);
    for y in 0..h {
        for x in 0..w {
            let luma = f.y.data.get(y * w + x).copied().unwrap_or(16) as f32;
            // Chroma sample (i, j) sits at luma (2i + ox, 2j + oy).
            let cx = (x as f32 - ox) / 2.0;
            let cy = (y as f32 - oy) / 2.0;
            let u = f.u.sample(cx, cy) - 128.0;
            let v = f.v.sample(cx, cy) - 128.0;
            let c = 1.164 * (luma - 16.0);
            let r = c + 1.596 * v;
            let g = c - 0.392 * u - 0.813 * v;
            let b = c + 2.017 * u;
            let px = |v: f32| v.round().clamp(0.0, 255.0) as u8;
            img.put_pixel(x as u32, y as u32, image::Rgb([px(r), px(g), px(b)]));
        }
    }
    img
}
