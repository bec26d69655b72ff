//! 8-bit planar 4:2:0 frames (Y, U, V), the unit every crate passes around.

use crate::error::{CandideError, Result};

/// One 8-bit image plane, rows packed (stride = width).
#[derive(Debug, PartialEq, Eq)]
pub struct Plane {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl Clone for Plane {
    fn clone(&self) -> Plane {
        Plane {
            width: self.width,
            height: self.height,
            data: self.data.clone(),
        }
    }

    /// Into the buffer already there (the renderer copies its reference every frame).
    fn clone_from(&mut self, source: &Plane) {
        self.width = source.width;
        self.height = source.height;
        self.data.clone_from(&source.data);
    }
}

impl Plane {
    pub fn new(width: usize, height: usize, fill: u8) -> Plane {
        Plane {
            width,
            height,
            data: vec![fill; width * height],
        }
    }

    pub fn from_data(width: usize, height: usize, data: Vec<u8>) -> Result<Plane> {
        if data.len() != width * height {
            return Err(CandideError::FrameSize(format!(
                "plane {width}x{height} needs {} bytes, got {}",
                width * height,
                data.len()
            )));
        }
        Ok(Plane {
            width,
            height,
            data,
        })
    }

    #[inline]
    pub fn get(&self, x: usize, y: usize) -> u8 {
        self.data[y * self.width + x]
    }

    /// Bilinear sample at (x, y) in pixel-centre coordinates, clamped at the borders.
    #[inline(always)]
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        let taps = self.taps(x, y);
        self.mix(&taps)
    }

    /// Catmull-Rom (bicubic) sample at (x, y), borders replicated, clamped to 0..=255:
    /// far less blur than [`Self::sample`], for pictures that are resampled again (a
    /// new reference drawn from the last one).
    pub fn sample_cubic(&self, x: f32, y: f32) -> f32 {
        let (w, h) = (self.width, self.height);
        if w < 4 || h < 4 {
            return self.sample(x, y);
        }
        let x = x.clamp(0.0, (w - 1) as f32);
        let y = y.clamp(0.0, (h - 1) as f32);
        let (xi, yi) = (truncate_coordinate(x), truncate_coordinate(y));
        let kx = catmull_rom(x - xi as f32);
        let ky = catmull_rom(y - yi as f32);
        let tap = |i: usize, d: usize, n: usize| (i + d).saturating_sub(1).min(n - 1);
        let mut sum = 0.0;
        for (dy, wy) in ky.iter().enumerate() {
            let row = tap(yi, dy, h) * w;
            let mut acc = 0.0;
            for (dx, wx) in kx.iter().enumerate() {
                acc += wx * self.data.get(row + tap(xi, dx, w)).copied().unwrap_or(0) as f32;
            }
            sum += wy * acc;
        }
        sum.clamp(0.0, 255.0)
    }

    /// [`Self::sample`] of this plane and `other` (the same size: the two chroma
    /// planes) at one point, the weights found once.
    #[inline(always)]
    pub fn sample_pair(&self, other: &Plane, x: f32, y: f32) -> (f32, f32) {
        self.mix_pair(other, &self.taps(x, y), x, y)
    }

    /// [`Self::sample`] where (x, y) is known to be inside [0, width − 1) × [0, height − 1)
    /// (no clamps; out of range reads as 0, never out of bounds).
    #[inline(always)]
    pub fn sample_inside(&self, x: f32, y: f32) -> f32 {
        let taps = self.taps_inside(x, y);
        self.mix(&taps)
    }

    /// [`Self::sample_pair`] where (x, y) is inside, as [`Self::sample_inside`].
    #[inline(always)]
    pub fn sample_pair_inside(&self, other: &Plane, x: f32, y: f32) -> (f32, f32) {
        self.mix_pair(other, &self.taps_inside(x, y), x, y)
    }

    /// This plane and `other` mixed at `taps` (this plane's), or `other` looked up on
    /// its own where its size differs.
    #[inline(always)]
    fn mix_pair(&self, other: &Plane, taps: &BilinearTaps, x: f32, y: f32) -> (f32, f32) {
        if other.width != self.width || other.height != self.height {
            return (self.mix(taps), other.sample(x, y));
        }
        (self.mix(taps), other.mix(taps))
    }

    #[inline(always)]
    fn taps_inside(&self, x: f32, y: f32) -> BilinearTaps {
        let (x0, y0) = (truncate_coordinate(x), truncate_coordinate(y));
        let top = y0 * self.width + x0;
        BilinearTaps {
            top: [top, top + 1],
            bottom: [top + self.width, top + self.width + 1],
            fx: x - x0 as f32,
            fy: y - y0 as f32,
        }
    }

    /// The clamped 2×2 neighbourhood of (x, y): the indices of its top and bottom
    /// rows' first and second tap, and the fractions (fx, fy).
    #[inline(always)]
    fn taps(&self, x: f32, y: f32) -> BilinearTaps {
        let max_x = (self.width - 1) as f32;
        let max_y = (self.height - 1) as f32;
        let x = x.clamp(0.0, max_x);
        let y = y.clamp(0.0, max_y);
        let x0 = truncate_coordinate(x);
        let y0 = truncate_coordinate(y);
        let x1 = (x0 + 1).min(self.width - 1);
        let y1 = (y0 + 1).min(self.height - 1);
        BilinearTaps {
            top: [y0 * self.width + x0, y0 * self.width + x1],
            bottom: [y1 * self.width + x0, y1 * self.width + x1],
            fx: x - x0 as f32,
            fy: y - y0 as f32,
        }
    }

    #[inline(always)]
    fn mix(&self, taps: &BilinearTaps) -> f32 {
        let at = |i: usize| self.data.get(i).copied().unwrap_or(0) as f32;
        let (a, b) = (at(taps.top[0]), at(taps.top[1]));
        let (c, d) = (at(taps.bottom[0]), at(taps.bottom[1]));
        let top = a + (b - a) * taps.fx;
        let bottom = c + (d - c) * taps.fx;
        top + (bottom - top) * taps.fy
    }

    /// Box-filter downscale by an integer factor (the supersampled renderer's last step).
    pub fn downscale(&self, factor: usize) -> Plane {
        let width = self.width / factor;
        let height = self.height / factor;
        let mut out = Plane::new(width, height, 0);
        let area = (factor * factor) as u32;
        for y in 0..height {
            for x in 0..width {
                let mut sum = 0u32;
                for dy in 0..factor {
                    let row = &self.data[(y * factor + dy) * self.width + x * factor..];
                    sum += row[..factor].iter().map(|&v| v as u32).sum::<u32>();
                }
                out.data[y * width + x] = ((sum + area / 2) / area) as u8;
            }
        }
        out
    }
}

/// Where the chroma samples of a 4:2:0 frame sit relative to the luma grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ChromaSiting {
    /// Centred between four luma samples (JPEG/MPEG-1; y4m `C420jpeg`, the y4m default).
    #[default]
    Center,
    /// Co-sited with the left luma column, vertically centred (MPEG-2; y4m `C420mpeg2`).
    Left,
    /// Co-sited with the top-left luma sample (y4m `C420paldv`).
    TopLeft,
}

impl ChromaSiting {
    /// The luma-grid position of chroma sample (0, 0).
    pub fn offset(self) -> (f32, f32) {
        match self {
            ChromaSiting::Center => (0.5, 0.5),
            ChromaSiting::Left => (0.0, 0.5),
            ChromaSiting::TopLeft => (0.0, 0.0),
        }
    }
}

/// A planar 4:2:0 frame; chroma planes are ⌈w/2⌉ x ⌈h/2⌉.
#[derive(Debug, PartialEq, Eq)]
pub struct Frame {
    pub y: Plane,
    pub u: Plane,
    pub v: Plane,
}

impl Clone for Frame {
    fn clone(&self) -> Frame {
        Frame {
            y: self.y.clone(),
            u: self.u.clone(),
            v: self.v.clone(),
        }
    }

    /// Into the buffers already there, plane by plane.
    fn clone_from(&mut self, source: &Frame) {
        self.y.clone_from(&source.y);
        self.u.clone_from(&source.u);
        self.v.clone_from(&source.v);
    }
}

impl Frame {
    /// A frame of one colour.
    pub fn filled(width: usize, height: usize, y: u8, u: u8, v: u8) -> Frame {
        let (cw, ch) = chroma_size(width, height);
        Frame {
            y: Plane::new(width, height, y),
            u: Plane::new(cw, ch, u),
            v: Plane::new(cw, ch, v),
        }
    }

    pub fn from_planes(y: Plane, u: Plane, v: Plane) -> Result<Frame> {
        let (cw, ch) = chroma_size(y.width, y.height);
        for (name, p) in [("U", &u), ("V", &v)] {
            if p.width != cw || p.height != ch {
                return Err(CandideError::FrameSize(format!(
                    "{name} plane is {}x{}, a {}x{} 4:2:0 frame needs {cw}x{ch}",
                    p.width, p.height, y.width, y.height
                )));
            }
        }
        Ok(Frame { y, u, v })
    }

    pub fn width(&self) -> usize {
        self.y.width
    }

    pub fn height(&self) -> usize {
        self.y.height
    }

    /// Bytes of one frame in raw planar 4:2:0.
    pub fn byte_len(width: usize, height: usize) -> usize {
        let (cw, ch) = chroma_size(width, height);
        width * height + 2 * cw * ch
    }

    /// Box-filter downscale of all three planes by an integer factor.
    pub fn downscale(&self, factor: usize) -> Frame {
        let y = self.y.downscale(factor);
        let (cw, ch) = chroma_size(y.width, y.height);
        let mut u = self.u.downscale(factor);
        let mut v = self.v.downscale(factor);
        // Odd luma sizes: keep chroma at exactly ⌈w/2⌉ x ⌈h/2⌉.
        for p in [&mut u, &mut v] {
            if p.width != cw || p.height != ch {
                *p = resize_nearest(p, cw, ch);
            }
        }
        Frame { y, u, v }
    }
}

fn resize_nearest(p: &Plane, width: usize, height: usize) -> Plane {
    let mut out = Plane::new(width, height, 0);
    for y in 0..height {
        for x in 0..width {
            out.data[y * width + x] = p.get(x.min(p.width - 1), y.min(p.height - 1));
        }
    }
    out
}

/// Chroma plane size of a 4:2:0 frame.
pub fn chroma_size(width: usize, height: usize) -> (usize, usize) {
    (width.div_ceil(2), height.div_ceil(2))
}

/// The integer part of a coordinate (negative ones give 0, like `as usize`), through
/// i32: one conversion on baseline x86-64, where `as usize` takes a dozen instructions
/// for its unsigned saturation (a fifth of a Catmull-Rom look-up). NaN gives 0.
#[inline(always)]
pub fn truncate_coordinate(v: f32) -> usize {
    (v as i32).max(0) as usize
}

/// Where a bilinear look-up reads (see [`Plane::taps`]).
#[derive(Debug, Clone, Copy)]
struct BilinearTaps {
    top: [usize; 2],
    bottom: [usize; 2],
    fx: f32,
    fy: f32,
}

/// Catmull-Rom weights of the 4 taps around a fractional offset `t` in [0, 1).
#[inline]
pub fn catmull_rom(t: f32) -> [f32; 4] {
    let t2 = t * t;
    let t3 = t2 * t;
    [
        0.5 * (-t3 + 2.0 * t2 - t),
        0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2),
    ]
}

#[cfg(test)]
mod tests {
    use super::Plane;

    /// The clamped bilinear look-up, written out plainly: what the fast interior path of
    /// [`Plane::sample`] must equal bit for bit.
    fn clamped_sample(plane: &Plane, x: f32, y: f32) -> f32 {
        let x = x.clamp(0.0, (plane.width - 1) as f32);
        let y = y.clamp(0.0, (plane.height - 1) as f32);
        let (x0, y0) = (x as usize, y as usize);
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let x1 = (x0 + 1).min(plane.width - 1);
        let y1 = (y0 + 1).min(plane.height - 1);
        let at = |x: usize, y: usize| plane.data[y * plane.width + x] as f32;
        let top = at(x0, y0) + (at(x1, y0) - at(x0, y0)) * fx;
        let bottom = at(x0, y1) + (at(x1, y1) - at(x0, y1)) * fx;
        top + (bottom - top) * fy
    }

    #[test]
    fn bilinear_sample_equals_the_clamped_look_up_everywhere() {
        let (w, h) = (13, 9);
        let data = (0..w * h).map(|i| ((i * 37 + 11) % 251) as u8).collect();
        let plane = Plane::from_data(w, h, data).unwrap();
        let other_data = (0..w * h).map(|i| ((i * 91 + 3) % 253) as u8).collect();
        let other = Plane::from_data(w, h, other_data).unwrap();
        let mut y = -2.0f32;
        while y < h as f32 + 2.0 {
            let mut x = -2.0f32;
            while x < w as f32 + 2.0 {
                assert_eq!(
                    plane.sample(x, y).to_bits(),
                    clamped_sample(&plane, x, y).to_bits(),
                    "({x}, {y})"
                );
                let (first, second) = plane.sample_pair(&other, x, y);
                assert_eq!(first.to_bits(), plane.sample(x, y).to_bits());
                assert_eq!(second.to_bits(), other.sample(x, y).to_bits());
                x += 0.23;
            }
            y += 0.31;
        }
    }
}
