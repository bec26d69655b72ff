//! Luminance images for analysis: f32 planes with Sobel gradients, and pyramids.

use candide::frame::{catmull_rom, truncate_coordinate};
use candide::Plane;

/// One f32 image with its Sobel gradients (per pixel, i.e. the Sobel sums / 8).
#[derive(Debug, Clone, Default)]
pub struct GradientImage {
    pub width: usize,
    pub height: usize,
    pub value: Vec<f32>,
    /// Per pixel (I, ∂I/∂j, ∂I/∂i, 0): one load per bilinear tap for all three (the
    /// look-ups are a fifth of the analysis). Empty for an image without gradients.
    texels: Vec<[f32; 4]>,
}

/// What one bilinear look-up of an image and its gradients returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub value: f32,
    pub gx: f32,
    pub gy: f32,
}

/// Bilinear weights (w00, w10, w01, w11) at fractional offsets (fx, fy).
#[inline(always)]
fn bilinear_weights(fx: f32, fy: f32) -> [f32; 4] {
    [
        (1.0 - fx) * (1.0 - fy),
        fx * (1.0 - fy),
        (1.0 - fx) * fy,
        fx * fy,
    ]
}

impl GradientImage {
    pub fn from_plane(plane: &Plane) -> GradientImage {
        let value: Vec<f32> = plane.data.iter().map(|&v| v as f32).collect();
        GradientImage::from_values(plane.width, plane.height, value)
    }

    /// The image without its gradients (they read as zero): for levels whose gradients
    /// are never looked up, as the render-and-compare finest level of the current frame.
    /// No zero planes are allocated: that was 5 % of a QCIF analysis.
    pub fn without_gradients(width: usize, height: usize, value: Vec<f32>) -> GradientImage {
        GradientImage {
            width,
            height,
            value,
            texels: Vec::new(),
        }
    }

    pub fn from_values(width: usize, height: usize, value: Vec<f32>) -> GradientImage {
        let mut img = GradientImage {
            width,
            height,
            texels: value.iter().map(|&v| [v, 0.0, 0.0, 0.0]).collect(),
            value,
        };
        img.compute_sobel();
        img
    }

    /// Sobel operator (the paper's choice for the luminance derivatives), borders
    /// replicated.
    fn compute_sobel(&mut self) {
        let (w, h) = (self.width, self.height);
        if w == 0 || h == 0 {
            return;
        }
        let v = &self.value;
        if w >= 3 && h >= 3 {
            // The interior without the border clamps (6 % of a QCIF analysis): each
            // output row reads three whole input rows.
            for y in 1..h - 1 {
                let (above, row, below) = (
                    &v[(y - 1) * w..y * w],
                    &v[y * w..(y + 1) * w],
                    &v[(y + 1) * w..(y + 2) * w],
                );
                let out = &mut self.texels[y * w + 1..(y + 1) * w - 1];
                for (x, texel) in out.iter_mut().enumerate() {
                    // x is the output column minus 1: taps x, x + 1, x + 2.
                    let sx = (above[x + 2] - above[x])
                        + 2.0 * (row[x + 2] - row[x])
                        + (below[x + 2] - below[x]);
                    let sy = (below[x] - above[x])
                        + 2.0 * (below[x + 1] - above[x + 1])
                        + (below[x + 2] - above[x + 2]);
                    texel[1] = sx / 8.0;
                    texel[2] = sy / 8.0;
                }
            }
        }
        // The border: replicated taps.
        for y in 0..h {
            let interior_row = w >= 3 && h >= 3 && y >= 1 && y + 1 < h;
            let ym = y.saturating_sub(1) * w;
            let y0 = y * w;
            let yp = (y + 1).min(h - 1) * w;
            let step = if interior_row { w - 1 } else { 1 };
            for x in (0..w).step_by(step) {
                let xm = x.saturating_sub(1);
                let xp = (x + 1).min(w - 1);
                let gx = (v[ym + xp] - v[ym + xm])
                    + 2.0 * (v[y0 + xp] - v[y0 + xm])
                    + (v[yp + xp] - v[yp + xm]);
                let gy = (v[yp + xm] - v[ym + xm])
                    + 2.0 * (v[yp + x] - v[ym + x])
                    + (v[yp + xp] - v[ym + xp]);
                self.texels[y0 + x][1] = gx / 8.0;
                self.texels[y0 + x][2] = gy / 8.0;
            }
        }
    }

    /// Half-size image by 2x2 box filter (the next pyramid level), with or without its
    /// gradients.
    pub fn downsample(&self, gradients: bool) -> GradientImage {
        let (w, h) = (self.width / 2, self.height / 2);
        let mut value = vec![0.0; w * h];
        for y in 0..h {
            for x in 0..w {
                let i = 2 * y * self.width + 2 * x;
                value[y * w + x] = 0.25
                    * (self.value[i]
                        + self.value[i + 1]
                        + self.value[i + self.width]
                        + self.value[i + self.width + 1]);
            }
        }
        if gradients {
            GradientImage::from_values(w, h, value)
        } else {
            GradientImage::without_gradients(w, h, value)
        }
    }

    /// Is (x, y) inside the image, away from the border by `margin` pixels?
    #[inline]
    pub fn contains(&self, x: f32, y: f32, margin: f32) -> bool {
        x >= margin
            && y >= margin
            && x <= self.width as f32 - 1.0 - margin
            && y <= self.height as f32 - 1.0 - margin
    }

    /// The top-left index of the 2x2 neighbourhood of (x, y), clamped, and its bilinear
    /// weights (w00, w10, w01, w11).
    #[inline(always)]
    fn bilinear(&self, x: f32, y: f32) -> (usize, [f32; 4]) {
        let x = x.clamp(0.0, (self.width - 1) as f32);
        let y = y.clamp(0.0, (self.height - 1) as f32);
        let x0 = truncate_coordinate(x).min(self.width.saturating_sub(2));
        let y0 = truncate_coordinate(y).min(self.height.saturating_sub(2));
        let fx = x - x0 as f32;
        let fy = y - y0 as f32;
        (y0 * self.width + x0, bilinear_weights(fx, fy))
    }

    #[inline(always)]
    fn interpolate(&self, plane: &[f32], i: usize, w: [f32; 4]) -> f32 {
        let j = i + self.width;
        w[0] * plane[i] + w[1] * plane[i + 1] + w[2] * plane[j] + w[3] * plane[j + 1]
    }

    /// Bilinear look-up of value and gradients; (x, y) must be inside (see `contains`).
    #[inline(always)]
    pub fn sample(&self, x: f32, y: f32) -> Sample {
        let (i, w) = self.bilinear(x, y);
        if self.texels.is_empty() {
            return Sample {
                value: self.interpolate(&self.value, i, w),
                gx: 0.0,
                gy: 0.0,
            };
        }
        self.mix_texels(i, w)
    }

    /// The bilinear mix of value and gradients of the 2x2 texels from index `i`.
    #[inline(always)]
    fn mix_texels(&self, i: usize, w: [f32; 4]) -> Sample {
        let j = i + self.width;
        let (a, b, c, d) = (
            self.texels[i],
            self.texels[i + 1],
            self.texels[j],
            self.texels[j + 1],
        );
        let mix = |k: usize| w[0] * a[k] + w[1] * b[k] + w[2] * c[k] + w[3] * d[k];
        Sample {
            value: mix(0),
            gx: mix(1),
            gy: mix(2),
        }
    }

    /// [`Self::sample`]'s gradients with [`Self::value_cubic`]'s value, the same bits,
    /// the coordinates worked out once for both (the render-and-compare level reads
    /// both at every sample); (x, y) must be inside (see `contains`).
    #[inline(always)]
    pub fn sample_with_cubic_value(&self, x: f32, y: f32) -> Sample {
        let (xi, yi) = (truncate_coordinate(x), truncate_coordinate(y));
        // 1 ≤ x < w − 2 and 1 ≤ y < h − 2 (so w, h ≥ 4): neither look-up's clamps move
        // (x, y), and both read from (xi, yi). NaN truncates to 0, which is not inside.
        if !self.texels.is_empty()
            && xi >= 1
            && yi >= 1
            && xi + 2 < self.width
            && yi + 2 < self.height
        {
            let (fx, fy) = (x - xi as f32, y - yi as f32);
            let mut sample = self.mix_texels(yi * self.width + xi, bilinear_weights(fx, fy));
            sample.value = self.cubic_interior(xi, yi, catmull_rom(fx), catmull_rom(fy));
            return sample;
        }
        Sample {
            value: self.value_cubic(x, y),
            ..self.sample(x, y)
        }
    }

    /// The Catmull-Rom sum of the 4x4 taps around (xi, yi), all inside.
    #[inline(always)]
    fn cubic_interior(&self, xi: usize, yi: usize, kx: [f32; 4], ky: [f32; 4]) -> f32 {
        let w = self.width;
        let mut sum = 0.0;
        for (dy, wy) in ky.iter().enumerate() {
            let start = (yi + dy - 1) * w + xi - 1;
            let row = &self.value[start..start + 4];
            sum += wy * (kx[0] * row[0] + kx[1] * row[1] + kx[2] * row[2] + kx[3] * row[3]);
        }
        sum
    }

    /// Catmull-Rom (bicubic) look-up of the value: far less blur than bilinear.
    /// Borders replicated.
    #[inline(always)]
    pub fn value_cubic(&self, x: f32, y: f32) -> f32 {
        let (w, h) = (self.width, self.height);
        if w < 4 || h < 4 {
            return self.value_at(x, y);
        }
        // (w, h ≥ 4 from here: every tap below is in range.)
        // Clamped first, so truncation is the floor and every tap index stays in range.
        let x = x.clamp(0.0, (w - 1) as f32);
        let y = y.clamp(0.0, (h - 1) as f32);
        let (xi, yi) = (truncate_coordinate(x), truncate_coordinate(y));
        let kx = catmull_rom(x - xi as f32);
        let ky = catmull_rom(y - yi as f32);
        if xi >= 1 && yi >= 1 && xi + 2 < w && yi + 2 < h {
            // Interior: no per-tap clamping.
            return self.cubic_interior(xi, yi, kx, ky);
        }
        let tap = |i: usize, d: usize, n: usize| (i + d).saturating_sub(1).min(n - 1);
        let mut sum = 0.0;
        for (dy, wy) in ky.iter().enumerate() {
            let row = &self.value[tap(yi, dy, h) * w..][..w];
            let mut acc = 0.0;
            for (dx, wx) in kx.iter().enumerate() {
                acc += wx * row[tap(xi, dx, w)];
            }
            sum += wy * acc;
        }
        sum
    }

    /// Bilinear look-up of the value only (nearest pixel on an image under 2×2, 0 on an
    /// empty one).
    #[inline]
    pub fn value_at(&self, x: f32, y: f32) -> f32 {
        if self.width < 2 || self.height < 2 {
            let column = (x.max(0.0) as usize).min(self.width.saturating_sub(1));
            let row = (y.max(0.0) as usize).min(self.height.saturating_sub(1));
            return self
                .value
                .get(row * self.width + column)
                .copied()
                .unwrap_or(0.0);
        }
        let (i, w) = self.bilinear(x, y);
        self.interpolate(&self.value, i, w)
    }
}

/// A coarse-to-fine pyramid: level 0 is full size, each next level half the size.
#[derive(Debug, Clone, Default)]
pub struct Pyramid {
    pub levels: Vec<GradientImage>,
}

impl Pyramid {
    pub fn new(plane: &Plane, levels: usize) -> Pyramid {
        Pyramid::with_gradients_from(plane, levels, 0)
    }

    /// Levels below `first_with_gradients` carry zero gradients: Sobel there is wasted
    /// work when only their values are read (6 % of a dense QCIF analysis).
    pub fn with_gradients_from(
        plane: &Plane,
        levels: usize,
        first_with_gradients: usize,
    ) -> Pyramid {
        let value: Vec<f32> = plane.data.iter().map(|&v| v as f32).collect();
        let (w, h) = (plane.width, plane.height);
        let first = if first_with_gradients == 0 {
            GradientImage::from_values(w, h, value)
        } else {
            GradientImage::without_gradients(w, h, value)
        };
        let mut out = vec![first];
        for level in 1..levels.max(1) {
            let Some(last) = out.last() else { break };
            if last.width < 16 || last.height < 16 {
                break;
            }
            let next = last.downsample(level >= first_with_gradients);
            out.push(next);
        }
        Pyramid { levels: out }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sobel_interior_and_border_equal_the_replicated_operator() {
        for (w, h) in [(2, 2), (2, 5), (3, 3), (17, 11)] {
            let values: Vec<f32> = (0..w * h).map(|i| ((i * 53 + 7) % 97) as f32).collect();
            let image = GradientImage::from_values(w, h, values.clone());
            let at = |x: isize, y: isize| {
                let x = x.clamp(0, w as isize - 1) as usize;
                let y = y.clamp(0, h as isize - 1) as usize;
                values[y * w + x]
            };
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let gx = (at(x + 1, y - 1) - at(x - 1, y - 1))
                        + 2.0 * (at(x + 1, y) - at(x - 1, y))
                        + (at(x + 1, y + 1) - at(x - 1, y + 1));
                    let gy = (at(x - 1, y + 1) - at(x - 1, y - 1))
                        + 2.0 * (at(x, y + 1) - at(x, y - 1))
                        + (at(x + 1, y + 1) - at(x + 1, y - 1));
                    let s = image.sample(x as f32, y as f32);
                    assert_eq!(s.value, at(x, y), "{w}x{h} value at ({x}, {y})");
                    assert_eq!(s.gx, gx / 8.0, "{w}x{h} gx at ({x}, {y})");
                    assert_eq!(s.gy, gy / 8.0, "{w}x{h} gy at ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn catmull_rom_reproduces_a_linear_ramp_and_replicates_borders() {
        let (w, h) = (16, 12);
        let ramp: Vec<f32> = (0..w * h)
            .map(|i| 2.0 * (i % w) as f32 + 0.5 * (i / w) as f32)
            .collect();
        let image = GradientImage::without_gradients(w, h, ramp);
        for &(x, y) in &[(3.25f32, 4.5f32), (7.9, 1.1), (12.5, 9.75), (1.0, 1.0)] {
            let expected = 2.0 * x + 0.5 * y;
            assert!(
                (image.value_cubic(x, y) - expected).abs() < 1e-3,
                "({x}, {y})"
            );
        }
        // Outside: clamped to the border pixel.
        assert!((image.value_cubic(-5.0, 0.0) - 0.0).abs() < 1e-4);
        assert!((image.value_cubic(100.0, 100.0) - image.value[w * h - 1]).abs() < 1e-4);
    }

    /// On a grid of fractions, and on the edge cases crossed: whole coordinates at and
    /// around the interior's ends, beyond the image, infinite, NaN; with and without
    /// gradients, and on the smallest image with an interior.
    #[test]
    fn the_joint_look_up_gives_the_two_look_ups_bits() {
        for (w, h) in [(13usize, 9usize), (4, 4)] {
            let values: Vec<f32> = (0..w * h).map(|i| ((i * 37 + 11) % 101) as f32).collect();
            let images = [
                GradientImage::from_values(w, h, values.clone()),
                GradientImage::without_gradients(w, h, values),
            ];
            let edges = |n: usize| {
                let n = n as f32;
                [
                    f32::NEG_INFINITY,
                    -1.5,
                    -0.0,
                    0.0,
                    0.5,
                    1.0,
                    1.5,
                    n - 3.0,
                    n - 2.5,
                    n - 2.0,
                    n - 1.5,
                    n - 1.0,
                    n + 3.0,
                    1e10,
                    f32::INFINITY,
                    f32::NAN,
                ]
            };
            let mut points = Vec::new();
            for x in edges(w) {
                points.extend(edges(h).map(|y| (x, y)));
            }
            for k in 0..=5 * w {
                for l in 0..=5 * h {
                    points.push((k as f32 * 0.2 - 0.1, l as f32 * 0.2 + 0.05));
                }
            }
            for image in &images {
                for &(x, y) in &points {
                    let joint = image.sample_with_cubic_value(x, y);
                    let bits = |s: Sample| [s.value, s.gx, s.gy].map(f32::to_bits);
                    let expected = Sample {
                        value: image.value_cubic(x, y),
                        ..image.sample(x, y)
                    };
                    assert_eq!(bits(joint), bits(expected), "{w}x{h} at ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn look_ups_on_tiny_images_do_not_panic() {
        for (w, h) in [(0, 0), (1, 1), (1, 5), (5, 1), (3, 3), (4, 4)] {
            let image = GradientImage::without_gradients(w, h, vec![7.0; w * h]);
            for &(x, y) in &[(0.0f32, 0.0f32), (0.5, 0.5), (-3.0, 9.0), (f32::NAN, 1.0)] {
                let v = image.value_cubic(x, y);
                assert!(
                    v.is_nan() || w * h == 0 || (v - 7.0).abs() < 1e-3,
                    "{w}x{h} at ({x}, {y}): {v}"
                );
            }
        }
    }
}
