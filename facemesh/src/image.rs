//! The "display" space in which the networks see the picture (square pixels), and the
//! resampling of a frame into a network input.

use crate::error::{FaceMeshError, Result};
use candide::frame::chroma_size;
use candide::{ChromaSiting, Frame};
use facecodec_video::rgb::rgb_at;
use facecodec_video::VideoFormat;
use glam::DVec2;

/// How the networks see a frame's samples: a "display" space with square pixels, made
/// from the video's pixel aspect (its one definition, [`VideoFormat::pixel_aspect_f64`])
/// and chroma siting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Display {
    pub pixel_aspect: f64,
    pub siting: ChromaSiting,
}

impl Display {
    pub fn of(format: &VideoFormat) -> Display {
        Display {
            pixel_aspect: format.pixel_aspect_f64(),
            siting: format.siting,
        }
    }

    /// Frame pixel-centre coordinates to display coordinates: a continuous space with
    /// square pixels whose origin is the top-left corner of the picture.
    pub fn to_display(self, p: DVec2) -> DVec2 {
        DVec2::new((p.x + 0.5) * self.pixel_aspect, p.y + 0.5)
    }

    /// The inverse of [`Display::to_display`].
    pub fn to_frame(self, d: DVec2) -> DVec2 {
        DVec2::new(d.x / self.pixel_aspect - 0.5, d.y - 0.5)
    }

    /// The picture's size in display units.
    pub fn display_size(&self, width: usize, height: usize) -> DVec2 {
        DVec2::new(width as f64 * self.pixel_aspect, height as f64)
    }
}

/// Checks that the planes form a 4:2:0 frame, so that sampling cannot index out of range.
pub fn check_frame(frame: &Frame) -> Result<()> {
    let (w, h) = (frame.y.width, frame.y.height);
    if w == 0 || h == 0 || frame.y.data.len() != w * h {
        return Err(FaceMeshError::Frame(format!(
            "luma plane {w}x{h} with {} bytes",
            frame.y.data.len()
        )));
    }
    let (cw, ch) = chroma_size(w, h);
    for (name, p) in [("U", &frame.u), ("V", &frame.v)] {
        if p.width != cw || p.height != ch || p.data.len() != cw * ch {
            return Err(FaceMeshError::Frame(format!(
                "{name} plane {}x{} ({} bytes) in a {w}x{h} 4:2:0 frame",
                p.width,
                p.height,
                p.data.len()
            )));
        }
    }
    Ok(())
}

/// Resamples a square of display space into an `n`x`n` NCHW RGB tensor.
/// `map(a, b)` gives the display position of the normalised square coordinate
/// (a, b) ∈ [0, 1]²; `texel` is the size of one output pixel in display units, which
/// picks the number of sub-samples per output pixel (area filter when shrinking).
/// Outside the picture the value is `pad`; `scale`, `offset` map 0..255 to the network's
/// range.
pub(crate) fn resample_square(
    frame: &Frame,
    format: &Display,
    n: usize,
    texel: f64,
    map: impl Fn(f64, f64) -> DVec2,
    scale: f32,
    offset: f32,
    pad: f32,
) -> Vec<f32> {
    let size = format.display_size(frame.width(), frame.height());
    // One sub-sample per source pixel or so: enough to avoid aliasing when shrinking.
    let sub = (texel.ceil() as usize).clamp(1, 4);
    let plane = n * n;
    let mut out = vec![0f32; 3 * plane];
    let inv = 1.0 / (n * sub) as f64;
    for v in 0..n {
        for u in 0..n {
            let mut acc = [0f32; 3];
            for sv in 0..sub {
                for su in 0..sub {
                    let a = ((u * sub + su) as f64 + 0.5) * inv;
                    let b = ((v * sub + sv) as f64 + 0.5) * inv;
                    let d = map(a, b);
                    let rgb = if d.x >= 0.0 && d.y >= 0.0 && d.x < size.x && d.y < size.y {
                        let p = format.to_frame(d);
                        rgb_at(frame, format.siting, p.x as f32, p.y as f32)
                            .map(|c| c * scale + offset)
                    } else {
                        [pad; 3]
                    };
                    for c in 0..3 {
                        acc[c] += rgb[c];
                    }
                }
            }
            let k = 1.0 / (sub * sub) as f32;
            for c in 0..3 {
                out[c * plane + v * n + u] = acc[c] * k;
            }
        }
    }
    out
}
