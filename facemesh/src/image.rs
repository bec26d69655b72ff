//! Reading RGB out of a BT.601 limited-range 4:2:0 frame, and the "display" space in
//! which the networks see the picture (square pixels).

use crate::error::{FaceMeshError, Result};
use candide::frame::chroma_size;
use candide::{ChromaSiting, Frame};
use glam::DVec2;

/// How a frame's samples sit in the picture: pixel aspect ratio and chroma siting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameFormat {
    /// Pixel width / pixel height (y4m `A128:117` → 128/117); 1 for square pixels.
    pub pixel_aspect: f64,
    pub siting: ChromaSiting,
}

impl Default for FrameFormat {
    fn default() -> Self {
        FrameFormat {
            pixel_aspect: 1.0,
            siting: ChromaSiting::Center,
        }
    }
}

impl FrameFormat {
    pub fn new(pixel_aspect: f64, siting: ChromaSiting) -> FrameFormat {
        // A nonsensical aspect from a file header must not poison every coordinate.
        let pixel_aspect =
            if pixel_aspect.is_finite() && pixel_aspect > 0.01 && pixel_aspect < 100.0 {
                pixel_aspect
            } else {
                1.0
            };
        FrameFormat {
            pixel_aspect,
            siting,
        }
    }

    /// Frame pixel-centre coordinates to display coordinates: a continuous space with
    /// square pixels whose origin is the top-left corner of the picture.
    pub fn to_display(&self, p: DVec2) -> DVec2 {
        DVec2::new((p.x + 0.5) * self.pixel_aspect, p.y + 0.5)
    }

    /// The inverse of [`FrameFormat::to_display`].
    pub fn to_frame(&self, d: DVec2) -> DVec2 {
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

/// Bilinear RGB (0..255) at a frame position, chroma interpolated at its true siting.
/// The frame must have passed [`check_frame`].
#[inline]
pub fn rgb_at(frame: &Frame, siting: ChromaSiting, x: f32, y: f32) -> [f32; 3] {
    let (ox, oy) = siting.offset();
    // Chroma sample k sits at luma position 2k + offset.
    let cx = (x - ox) * 0.5;
    let cy = (y - oy) * 0.5;
    let luma = (frame.y.sample(x, y) - 16.0) * (255.0 / 219.0);
    let u = (frame.u.sample(cx, cy) - 128.0) * (255.0 / 224.0);
    let v = (frame.v.sample(cx, cy) - 128.0) * (255.0 / 224.0);
    // BT.601: R = Y + 1.402 V, G = Y − 0.344136 U − 0.714136 V, B = Y + 1.772 U.
    [
        (luma + 1.402 * v).clamp(0.0, 255.0),
        (luma - 0.344_136 * u - 0.714_136 * v).clamp(0.0, 255.0),
        (luma + 1.772 * u).clamp(0.0, 255.0),
    ]
}

/// Resamples a square of display space into an `n`x`n` NCHW RGB tensor.
/// `map(a, b)` gives the display position of the normalised square coordinate
/// (a, b) ∈ [0, 1]²; `texel` is the size of one output pixel in display units, which
/// picks the number of sub-samples per output pixel (area filter when shrinking).
/// Outside the picture the value is `pad`; `scale`, `offset` map 0..255 to the network's
/// range.
pub(crate) fn resample_square(
    frame: &Frame,
    format: &FrameFormat,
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
