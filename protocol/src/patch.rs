//! Texture patches (SPEC.md §4.2, codec 3, version 1.2): over a rectangle of a frame,
//! the difference between the encoder's frame and the picture the decoder draws for it,
//! coded by an 8×8 DCT and the adaptive binary arithmetic coder of §5.3.1.
//!
//! A residual, because where the warp already shows the face the blocks quantise to
//! nothing and cost a few hundredths of a bit each; the bits go where the warp cannot
//! show the face (the mouth, the eyes, a turned head). Not JPEG: its tables alone are
//! ≈ 300 bytes and a flat block costs 6 bits in baseline Huffman, more than a whole
//! patch may have at 1000 bit/s.
//!
//! ```text
//! data = x, y, width, height (varints, luma pels, all even) | step index (u8) | arithmetic-coded blocks
//! ```

use crate::arith::{BitModel, Decoder, Encoder};
use crate::bytes::{ByteReader, ByteWriter};
use crate::error::{ProtocolError, Result};
use candide::{Frame, Plane};

/// Largest step index: step = 2^(index / 6), 1 to 1024 grey levels.
pub const MAX_STEP_INDEX: u8 = 60;
/// Chroma is quantised this much more coarsely than luma (face PSNR is luma).
const CHROMA_STEP_FACTOR: f32 = 2.0;
/// Longest Exp-Golomb prefix a magnitude may have (|level| ≤ 2^17).
const MAX_GOLOMB_PREFIX: u32 = 16;

/// Zigzag scan order of an 8×8 block (JPEG's), as raster indices.
const ZIGZAG: [usize; 64] = [
    0, 1, 8, 16, 9, 2, 3, 10, 17, 24, 32, 25, 18, 11, 4, 5, 12, 19, 26, 33, 40, 48, 41, 34, 27, 20,
    13, 6, 7, 14, 21, 28, 35, 42, 49, 56, 57, 50, 43, 36, 29, 22, 15, 23, 30, 37, 44, 51, 58, 59,
    52, 45, 38, 31, 39, 46, 53, 60, 61, 54, 47, 55, 62, 63,
];

/// Context class of a zigzag position: coefficients of similar frequency share models.
fn position_class(k: usize) -> usize {
    match k {
        0 => 0,
        1..=2 => 1,
        3..=5 => 2,
        6..=9 => 3,
        10..=14 => 4,
        15..=20 => 5,
        21..=27 => 6,
        _ => 7,
    }
}

/// 2^(k/6) for k = 0..6, the binary32 values SPEC §4.2.1 lists (a table, not `powf`,
/// which is not correctly rounded everywhere).
const SIXTH_ROOTS_OF_TWO: [f32; 6] = [
    1.0,
    1.122_462_1,
    1.259_921,
    std::f32::consts::SQRT_2,
    1.587_401,
    1.781_797_4,
];

/// The quantiser step of a step index (SPEC §4.2.1: 2^(index / 6), exactly the table's
/// value times a power of two).
pub fn patch_step(index: u8) -> f32 {
    let index = index.min(MAX_STEP_INDEX);
    SIXTH_ROOTS_OF_TWO[(index % 6) as usize] * (1u32 << (index / 6)) as f32
}

/// The orthonormal DCT-II basis, `basis[k][n]` = c_k cos((2n + 1) k π / 16), computed
/// in f64 and rounded to f32 (SPEC §4.2 fixes this table and the order of the sums).
fn dct_basis() -> [[f32; 8]; 8] {
    let mut b = [[0.0f32; 8]; 8];
    for (k, row) in b.iter_mut().enumerate() {
        let c = if k == 0 {
            (1.0f64 / 8.0).sqrt()
        } else {
            (2.0f64 / 8.0).sqrt()
        };
        for (n, v) in row.iter_mut().enumerate() {
            *v = (c * ((2 * n + 1) as f64 * k as f64 * std::f64::consts::PI / 16.0).cos()) as f32;
        }
    }
    b
}

/// Forward 8×8 DCT of a block in raster order (encoder side: any accurate DCT will do).
fn forward_dct(block: &[f32; 64], basis: &[[f32; 8]; 8]) -> [f32; 64] {
    let mut rows = [0.0f32; 64];
    for y in 0..8 {
        for k in 0..8 {
            rows[y * 8 + k] = (0..8).map(|n| basis[k][n] * block[y * 8 + n]).sum();
        }
    }
    let mut out = [0.0f32; 64];
    for x in 0..8 {
        for k in 0..8 {
            out[k * 8 + x] = (0..8).map(|n| basis[k][n] * rows[n * 8 + x]).sum();
        }
    }
    out
}

/// Inverse 8×8 DCT, rounded to integers (halves up): columns first, then rows, each
/// sum over k in increasing order in f32 (the order SPEC §4.2 fixes, so that every
/// decoder that follows it draws the same picture the encoder drew).
fn inverse_dct(coefficients: &[f32; 64], basis: &[[f32; 8]; 8]) -> [i16; 64] {
    let mut columns = [0.0f32; 64];
    for x in 0..8 {
        for n in 0..8 {
            let mut s = 0.0f32;
            for k in 0..8 {
                s += basis[k][n] * coefficients[k * 8 + x];
            }
            columns[n * 8 + x] = s;
        }
    }
    let mut out = [0i16; 64];
    for y in 0..8 {
        for n in 0..8 {
            let mut s = 0.0f32;
            for k in 0..8 {
                s += basis[k][n] * columns[y * 8 + k];
            }
            out[y * 8 + n] = (s + 0.5).floor().clamp(-512.0, 512.0) as i16;
        }
    }
    out
}

/// One plane's residual over the rectangle: signed grey levels, rows packed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ResidualPlane {
    pub width: usize,
    pub height: usize,
    pub data: Vec<i16>,
}

impl ResidualPlane {
    fn zeros(width: usize, height: usize) -> ResidualPlane {
        ResidualPlane {
            width,
            height,
            data: vec![0; width * height],
        }
    }

    fn blocks(&self) -> (usize, usize) {
        (self.width.div_ceil(8), self.height.div_ceil(8))
    }

    /// The samples of 8×8 block (bx, by) in raster order, 0 past the plane's edge.
    fn block(&self, bx: usize, by: usize) -> [f32; 64] {
        let mut block = [0.0f32; 64];
        for (k, v) in block.iter_mut().enumerate() {
            let (px, py) = (bx * 8 + k % 8, by * 8 + k / 8);
            if px < self.width && py < self.height {
                *v = self.data[py * self.width + px] as f32;
            }
        }
        block
    }

    /// Writes block (bx, by); samples past the plane's edge are dropped.
    fn set_block(&mut self, bx: usize, by: usize, samples: &[i16; 64]) {
        for (k, &v) in samples.iter().enumerate() {
            let (px, py) = (bx * 8 + k % 8, by * 8 + k / 8);
            if px < self.width && py < self.height {
                self.data[py * self.width + px] = v;
            }
        }
    }
}

/// A texture update of codec 3: over a rectangle of the frame (luma pels, even
/// coordinates and size; chroma the half-size rectangle), a residual added to the
/// decoder's picture of the packet's frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TexturePatch {
    pub x: usize,
    pub y: usize,
    pub planes: [ResidualPlane; 3],
}

impl TexturePatch {
    /// The residual of `original` against `predicted` over the rectangle at (`x`, `y`)
    /// of `width` × `height` luma pels; the rectangle is moved to even coordinates,
    /// given an even size and clipped to the frame.
    pub fn between(
        original: &Frame,
        predicted: &Frame,
        x: usize,
        y: usize,
        width: usize,
        height: usize,
    ) -> Result<TexturePatch> {
        let (fw, fh) = (original.width(), original.height());
        if (predicted.width(), predicted.height()) != (fw, fh) {
            return Err(ProtocolError::Texture(format!(
                "a {fw}x{fh} frame against a {}x{} picture",
                predicted.width(),
                predicted.height()
            )));
        }
        let x0 = (x & !1).min(fw & !1);
        let y0 = (y & !1).min(fh & !1);
        let w = (width + (x - x0)).min(fw - x0) & !1;
        let h = (height + (y - y0)).min(fh - y0) & !1;
        if w == 0 || h == 0 {
            return Err(ProtocolError::Texture(format!(
                "an empty patch at ({x}, {y}) in a {fw}x{fh} frame"
            )));
        }
        let difference = |o: &Plane, p: &Plane, ox: usize, oy: usize, pw: usize, ph: usize| {
            let mut data = Vec::with_capacity(pw * ph);
            for row in oy..oy + ph {
                let a = &o.data[row * o.width + ox..row * o.width + ox + pw];
                let b = &p.data[row * p.width + ox..row * p.width + ox + pw];
                data.extend(a.iter().zip(b).map(|(&a, &b)| a as i16 - b as i16));
            }
            ResidualPlane {
                width: pw,
                height: ph,
                data,
            }
        };
        Ok(TexturePatch {
            x: x0,
            y: y0,
            planes: [
                difference(&original.y, &predicted.y, x0, y0, w, h),
                difference(&original.u, &predicted.u, x0 / 2, y0 / 2, w / 2, h / 2),
                difference(&original.v, &predicted.v, x0 / 2, y0 / 2, w / 2, h / 2),
            ],
        })
    }

    /// The rectangle's luma size.
    pub fn size(&self) -> (usize, usize) {
        (self.planes[0].width, self.planes[0].height)
    }

    /// Adds the residual onto `picture` (clamped to 0..=255).
    pub fn apply(&self, picture: &mut Frame) -> Result<()> {
        check_rectangle(
            self.x,
            self.y,
            self.size(),
            picture.width(),
            picture.height(),
        )?;
        let (w, h) = self.size();
        let shapes = [(w, h), (w / 2, h / 2), (w / 2, h / 2)];
        for (plane, (pw, ph)) in self.planes.iter().zip(shapes) {
            if plane.width != pw || plane.height != ph || plane.data.len() != pw * ph {
                return Err(ProtocolError::Texture(format!(
                    "a {w}x{h} patch with a {}x{} plane",
                    plane.width, plane.height
                )));
            }
        }
        let targets = [&mut picture.y, &mut picture.u, &mut picture.v];
        for (i, (target, residual)) in targets.into_iter().zip(&self.planes).enumerate() {
            let (ox, oy) = if i == 0 {
                (self.x, self.y)
            } else {
                (self.x / 2, self.y / 2)
            };
            for row in 0..residual.height {
                let start = (oy + row) * target.width + ox;
                let pels = &mut target.data[start..start + residual.width];
                let add = &residual.data[row * residual.width..(row + 1) * residual.width];
                for (p, &d) in pels.iter_mut().zip(add) {
                    *p = (*p as i16 + d).clamp(0, 255) as u8;
                }
            }
        }
        Ok(())
    }
}

fn check_rectangle(
    x: usize,
    y: usize,
    (w, h): (usize, usize),
    width: usize,
    height: usize,
) -> Result<()> {
    let even = (x | y | w | h).is_multiple_of(2);
    if !even || w == 0 || h == 0 || x + w > width || y + h > height {
        return Err(ProtocolError::Texture(format!(
            "a {w}x{h} patch at ({x}, {y}) does not fit a {width}x{height} frame on even pels"
        )));
    }
    Ok(())
}

/// The adaptive models of one plane kind (luma, chroma).
#[derive(Clone)]
struct PlaneModels {
    /// Block coded, by the number of coded neighbours (left, above): 0, 1, 2.
    coded: [BitModel; 3],
    significant: [BitModel; 8],
    last: [BitModel; 8],
    greater_than_one: [BitModel; 8],
}

impl PlaneModels {
    fn new() -> PlaneModels {
        PlaneModels {
            coded: [BitModel::default(); 3],
            significant: [BitModel::default(); 8],
            last: [BitModel::default(); 8],
            greater_than_one: [BitModel::default(); 8],
        }
    }
}

/// Quantises and codes a patch with step index `step_index` (0..=60, larger: coarser):
/// codec-3 texture data.
pub fn encode_patch(patch: &TexturePatch, step_index: u8) -> Result<Vec<u8>> {
    let step_index = step_index.min(MAX_STEP_INDEX);
    let (w, h) = patch.size();
    let mut header = ByteWriter::new();
    header.varint(patch.x as u64);
    header.varint(patch.y as u64);
    header.varint(w as u64);
    header.varint(h as u64);
    header.u8(step_index);
    let basis = dct_basis();
    let mut coder = Encoder::new();
    let mut models = [PlaneModels::new(), PlaneModels::new()];
    for (i, plane) in patch.planes.iter().enumerate() {
        let step = plane_step(step_index, i);
        let m = &mut models[i.min(1)];
        let (bw, bh) = plane.blocks();
        let mut coded = vec![false; bw * bh];
        for by in 0..bh {
            for bx in 0..bw {
                let c = forward_dct(&plane.block(bx, by), &basis);
                // A dead zone (rounding toward zero past 1/3): small coefficients cost
                // more bits than the error they remove.
                let levels: Vec<i32> = ZIGZAG
                    .iter()
                    .map(|&r| {
                        let v = c[r] / step;
                        (v.signum() * (v.abs() + 1.0 / 3.0).floor()) as i32
                    })
                    .collect();
                let last = levels.iter().rposition(|&l| l != 0);
                let ctx = neighbours(&coded, bw, bx, by);
                coder.encode(last.is_some(), &mut m.coded[ctx]);
                let Some(last) = last else {
                    continue;
                };
                coded[by * bw + bx] = true;
                for (k, &level) in levels.iter().enumerate().take(last + 1) {
                    let class = position_class(k);
                    coder.encode(level != 0, &mut m.significant[class]);
                    if level == 0 {
                        continue;
                    }
                    if k < 63 {
                        coder.encode(k == last, &mut m.last[class]);
                    }
                    let magnitude = level.unsigned_abs();
                    coder.encode(magnitude > 1, &mut m.greater_than_one[class]);
                    if magnitude > 1 {
                        exp_golomb(&mut coder, magnitude - 2);
                    }
                    coder.encode_raw(level < 0);
                }
            }
        }
    }
    let mut data = header.buf;
    data.extend(coder.finish());
    Ok(data)
}

/// Decodes codec-3 texture data for a `width` × `height` stream: the rectangle must lie
/// inside the frame on even pels.
pub fn decode_patch(
    bytes: &[u8],
    width: usize,
    height: usize,
    deblocked: bool,
) -> Result<TexturePatch> {
    let mut r = ByteReader::new(bytes);
    let x = r.varint_max("patch x", width as u64)? as usize;
    let y = r.varint_max("patch y", height as u64)? as usize;
    let w = r.varint_max("patch width", width as u64)? as usize;
    let h = r.varint_max("patch height", height as u64)? as usize;
    check_rectangle(x, y, (w, h), width, height)?;
    let step_index = r.u8("patch step")?;
    if step_index > MAX_STEP_INDEX {
        return Err(ProtocolError::Texture(format!(
            "patch step index {step_index} is over {MAX_STEP_INDEX}"
        )));
    }
    let data = r.rest();
    let basis = dct_basis();
    let mut coder = Decoder::new(data);
    let mut models = [PlaneModels::new(), PlaneModels::new()];
    let mut planes = [
        ResidualPlane::zeros(w, h),
        ResidualPlane::zeros(w / 2, h / 2),
        ResidualPlane::zeros(w / 2, h / 2),
    ];
    for (i, plane) in planes.iter_mut().enumerate() {
        let step = plane_step(step_index, i);
        let m = &mut models[i.min(1)];
        let (bw, bh) = plane.blocks();
        let mut coded = vec![false; bw * bh];
        for by in 0..bh {
            for bx in 0..bw {
                let ctx = neighbours(&coded, bw, bx, by);
                if !coder.decode(&mut m.coded[ctx]) {
                    continue;
                }
                coded[by * bw + bx] = true;
                let mut c = [0.0f32; 64];
                for (k, &raster) in ZIGZAG.iter().enumerate() {
                    let class = position_class(k);
                    if !coder.decode(&mut m.significant[class]) {
                        continue;
                    }
                    let last = k == 63 || coder.decode(&mut m.last[class]);
                    let mut magnitude = 1u32;
                    if coder.decode(&mut m.greater_than_one[class]) {
                        magnitude = 2 + read_exp_golomb(&mut coder)?;
                    }
                    let sign = if coder.decode_raw() { -1.0 } else { 1.0 };
                    c[raster] = sign * magnitude as f32 * step;
                    if last {
                        break;
                    }
                }
                plane.set_block(bx, by, &inverse_dct(&c, &basis));
            }
        }
        // No check for reading past the end: the coder drops trailing zero bytes, so a
        // patch of flat blocks ends long before its last block; the loops are bounded
        // by the rectangle (which fits the frame) whatever the bytes.
        if deblocked {
            deblock_residual(plane, deblocking_limit(step));
        }
    }
    Ok(TexturePatch { x, y, planes })
}

fn plane_step(step_index: u8, plane: usize) -> f32 {
    let step = patch_step(step_index);
    if plane == 0 {
        step
    } else {
        step * CHROMA_STEP_FACTOR
    }
}

/// The largest jump across a block edge that [`deblock_residual`] smooths, for a plane's
/// quantiser step: under a quarter of the step, about two levels of a block's mean
/// (its DC level moves the mean by step / 8). Measured on the six shared sequences
/// against an eighth, three eighths, a half and the whole step: the quarter was the one
/// that raised every sequence at 1000 and 2000 bit/s (+0.03 to +0.42 dB); larger ones
/// smooth edges of the picture itself and lose up to 0.7 dB on some.
fn deblocking_limit(step: f32) -> i32 {
    (0.25 * step) as i32
}

/// Smooths the residual across its 8×8 blocks' edges (SPEC §4.2.1, version 1.6): at a
/// coarse step a block's residual is little more than its mean, and the steps between
/// neighbouring means (and between a coded block and an uncoded one) are the blocks a
/// viewer sees. Across each edge the two samples on either side, p1 p0 | q0 q1, become
/// a ramp when the jump δ = q0 − p0 is under `limit` in magnitude (a larger one is an
/// edge of the picture, kept): p1 + δ/8, p0 + 3δ/8, q0 − 3δ/8, q1 − δ/8, in integers
/// rounded towards zero. The vertical edges first, then the horizontal ones on the
/// result.
fn deblock_residual(plane: &mut ResidualPlane, limit: i32) {
    let (w, h) = (plane.width, plane.height);
    // p1 p0 | q0 q1 at these indices of the plane.
    let mut ramp = |[p1, p0, q0, q1]: [usize; 4]| {
        let data = &mut plane.data;
        let delta = i32::from(data[q0]) - i32::from(data[p0]);
        if delta == 0 || delta.abs() >= limit {
            return;
        }
        let eighth = |k: i32| (delta * k / 8) as i16;
        data[p1] += eighth(1);
        data[p0] += eighth(3);
        data[q0] -= eighth(3);
        data[q1] -= eighth(1);
    };
    for y in 0..h {
        for x in (8..w.saturating_sub(1)).step_by(8) {
            let i = y * w + x;
            ramp([i - 2, i - 1, i, i + 1]);
        }
    }
    for y in (8..h.saturating_sub(1)).step_by(8) {
        for x in 0..w {
            let i = |r: usize| r * w + x;
            ramp([i(y - 2), i(y - 1), i(y), i(y + 1)]);
        }
    }
}

/// How many of the block's left and upper neighbours were coded.
fn neighbours(coded: &[bool], bw: usize, bx: usize, by: usize) -> usize {
    let left = bx > 0 && coded[by * bw + bx - 1];
    let up = by > 0 && coded[(by - 1) * bw + bx];
    left as usize + up as usize
}

/// Order-0 Exp-Golomb in raw (equiprobable) bits: `n` zeros, a one, then n bits.
fn exp_golomb(coder: &mut Encoder, value: u32) {
    let v = value as u64 + 1;
    let n = 63 - v.leading_zeros();
    for _ in 0..n {
        coder.encode_raw(false);
    }
    coder.encode_raw(true);
    for bit in (0..n).rev() {
        coder.encode_raw((v >> bit) & 1 == 1);
    }
}

fn read_exp_golomb(coder: &mut Decoder<'_>) -> Result<u32> {
    let mut n = 0u32;
    while !coder.decode_raw() {
        n += 1;
        if n > MAX_GOLOMB_PREFIX {
            return Err(ProtocolError::Texture(
                "a patch coefficient past the limit".into(),
            ));
        }
    }
    let mut v = 1u64;
    for _ in 0..n {
        v = (v << 1) | coder.decode_raw() as u64;
    }
    Ok((v - 1) as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient_frame(w: usize, h: usize, phase: usize) -> Frame {
        let mut f = Frame::filled(w, h, 0, 128, 128);
        for y in 0..h {
            for x in 0..w {
                f.y.data[y * w + x] = ((x * 3 + y * 2 + phase * 7) % 200 + 20) as u8;
            }
        }
        f
    }

    #[test]
    fn the_step_table_is_two_to_the_sixths() {
        for index in 0..=MAX_STEP_INDEX {
            let exact = 2f64.powf(index as f64 / 6.0);
            assert!(
                (patch_step(index) as f64 / exact - 1.0).abs() < 1e-7,
                "{index}"
            );
        }
    }

    #[test]
    fn a_fine_patch_restores_the_original() {
        let original = gradient_frame(64, 48, 0);
        let predicted = gradient_frame(64, 48, 3);
        let patch = TexturePatch::between(&original, &predicted, 9, 5, 31, 29).unwrap();
        assert_eq!((patch.x, patch.y, patch.size()), (8, 4, (32, 30)));
        let data = encode_patch(&patch, 0).unwrap();
        let decoded = decode_patch(&data, 64, 48, true).unwrap();
        let mut picture = predicted.clone();
        decoded.apply(&mut picture).unwrap();
        let mut worst = 0i16;
        for y in 4..34 {
            for x in 8..40 {
                let d = picture.y.data[y * 64 + x] as i16 - original.y.data[y * 64 + x] as i16;
                worst = worst.max(d.abs());
            }
        }
        assert!(worst <= 1, "step 1 leaves an error of {worst} grey levels");
        // Outside the rectangle nothing changes.
        assert_eq!(picture.y.data[0], predicted.y.data[0]);
        assert_eq!(picture.y.data[47 * 64 + 63], predicted.y.data[47 * 64 + 63]);
    }

    #[test]
    fn a_flat_residual_costs_almost_nothing_and_coarser_steps_cost_less() {
        let a = gradient_frame(176, 144, 0);
        let flat = TexturePatch::between(&a, &a, 40, 30, 80, 96).unwrap();
        let data = encode_patch(&flat, 20).unwrap();
        assert!(
            data.len() < 16,
            "a flat 80x96 patch took {} bytes",
            data.len()
        );
        let b = gradient_frame(176, 144, 5);
        let busy = TexturePatch::between(&a, &b, 40, 30, 80, 96).unwrap();
        let fine = encode_patch(&busy, 6).unwrap().len();
        let coarse = encode_patch(&busy, 30).unwrap().len();
        assert!(coarse < fine, "{coarse} bytes at step 32, {fine} at step 2");
    }

    /// The data of a whole-frame patch between two 64 × 48 gradients, at `step_index`.
    fn gradient_patch_data(step_index: u8) -> Vec<u8> {
        let a = gradient_frame(64, 48, 0);
        let b = gradient_frame(64, 48, 9);
        let patch = TexturePatch::between(&a, &b, 0, 0, 64, 48).unwrap();
        encode_patch(&patch, step_index).unwrap()
    }

    #[test]
    fn hostile_patch_data_is_an_error_not_a_panic() {
        let data = gradient_patch_data(3);
        // Rectangles outside the frame or on odd pels.
        for (x, y, w, h) in [(60, 0, 8, 8), (0, 0, 66, 8), (1, 0, 8, 8), (0, 0, 0, 8)] {
            let mut bad = ByteWriter::new();
            for v in [x, y, w, h] {
                bad.varint(v);
            }
            bad.u8(3);
            assert!(decode_patch(&bad.buf, 64, 48, false).is_err());
        }
        // Cut anywhere, flipped anywhere: an error or some residual, never a panic.
        for deblocked in [false, true] {
            for cut in 0..data.len() {
                let _ = decode_patch(&data[..cut], 64, 48, deblocked);
            }
            for i in 0..data.len() {
                let mut d = data.clone();
                d[i] ^= 0xA5;
                let _ = decode_patch(&d, 64, 48, deblocked);
            }
            let mut ones = data[..5].to_vec();
            ones.extend(std::iter::repeat_n(0xFF, 4000));
            let _ = decode_patch(&ones, 64, 48, deblocked);
        }
    }

    #[test]
    fn hostile_coarse_patches_deblock_without_a_panic() {
        // Large residuals at coarse steps (limits up to 256 for luma, 512 for chroma),
        // on rectangles whose chroma planes are odd or a single sample.
        let a = gradient_frame(64, 48, 0);
        let mut b = a.clone();
        b.y.data.iter_mut().for_each(|v| *v = 255 - *v);
        b.u.data.iter_mut().for_each(|v| *v = 255 - *v);
        for (w, h) in [(64, 48), (18, 18), (2, 2), (10, 26), (34, 2)] {
            let patch = TexturePatch::between(&a, &b, 0, 0, w, h).unwrap();
            for index in [30, 45, 60] {
                let data = encode_patch(&patch, index).unwrap();
                let decoded = decode_patch(&data, 64, 48, true).unwrap();
                let mut picture = a.clone();
                decoded.apply(&mut picture).unwrap();
                for i in 0..data.len() {
                    let mut d = data.clone();
                    d[i] ^= 0x5A;
                    if let Ok(p) = decode_patch(&d, 64, 48, true) {
                        let mut picture = a.clone();
                        let _ = p.apply(&mut picture);
                    }
                }
            }
        }
    }

    /// A plane of `w` × `h` whose samples are `f(x, y)`.
    fn plane(w: usize, h: usize, f: impl Fn(usize, usize) -> i16) -> ResidualPlane {
        ResidualPlane {
            width: w,
            height: h,
            data: (0..w * h).map(|i| f(i % w, i / w)).collect(),
        }
    }

    #[test]
    fn deblocking_turns_a_small_jump_between_blocks_into_a_ramp() {
        // Across a vertical edge: 0 | 8 becomes 1 3 | 5 7.
        let mut across = plane(16, 8, |x, _| if x < 8 { 0 } else { 8 });
        deblock_residual(&mut across, 16);
        for y in 0..8 {
            assert_eq!(
                &across.data[y * 16..y * 16 + 16],
                &[0, 0, 0, 0, 0, 0, 1, 3, 5, 7, 8, 8, 8, 8, 8, 8]
            );
        }
        // Across a horizontal edge, downwards: 0 over −8 becomes −1 −3 over −5 −7
        // (rounded towards zero).
        let mut down = plane(8, 16, |_, y| if y < 8 { 0 } else { -8 });
        deblock_residual(&mut down, 16);
        let column: Vec<i16> = (0..16).map(|y| down.data[y * 8 + 3]).collect();
        assert_eq!(
            column,
            [0, 0, 0, 0, 0, 0, -1, -3, -5, -7, -8, -8, -8, -8, -8, -8]
        );
        // A jump of the limit or more is an edge of the picture: kept.
        let sharp = plane(16, 8, |x, _| if x < 8 { 0 } else { 16 });
        let mut kept = sharp.clone();
        deblock_residual(&mut kept, 16);
        assert_eq!(kept, sharp);
        // Inside a block nothing moves.
        let ramp = plane(8, 8, |x, y| (x * 5 + y * 3) as i16);
        let mut same = ramp.clone();
        deblock_residual(&mut same, 1000);
        assert_eq!(same, ramp);
    }

    #[test]
    fn a_deblocked_patch_differs_only_beside_block_edges() {
        let data = gradient_patch_data(40);
        let plain = decode_patch(&data, 64, 48, false).unwrap();
        let smooth = decode_patch(&data, 64, 48, true).unwrap();
        let beside_edge = |v: usize| matches!(v % 8, 0 | 1 | 6 | 7);
        let mut moved = 0;
        for (plane, (p, s)) in plain.planes.iter().zip(&smooth.planes).enumerate() {
            for (i, (&u, &v)) in p.data.iter().zip(&s.data).enumerate() {
                let (x, y) = (i % p.width, i / p.width);
                if u != v {
                    moved += 1;
                    assert!(
                        beside_edge(x) || beside_edge(y),
                        "plane {plane}: ({x}, {y}) moved, away from any edge"
                    );
                }
            }
        }
        assert!(
            moved > 0,
            "a coarse patch of a gradient has blocks to smooth"
        );
    }
}
