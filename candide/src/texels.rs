//! The reference prepared for the renderer's bilinear look-ups, and the span loop that
//! reads it four pixels at a time.
//!
//! A look-up reads a texel's 2×2 neighbourhood: four loads and four conversions a plane
//! per pixel, most of the decoder's time. Packing each neighbourhood into one word once
//! per reference makes it one load, and SSE2 (in every x86-64) then steps the depth,
//! the texture coordinates and the interpolation of four pixels together. Every lane
//! does the scalar path's arithmetic in the scalar path's order (no fused multiply-add,
//! the same truncations and saturations), so the pictures are the same bit for bit:
//! the tests compare the two on every pixel.

use crate::frame::{Frame, Plane};
use std::sync::{Arc, Mutex};

/// Each texel's bilinear neighbourhood in one word: its bytes (little-endian) are the
/// texel, the next one, the one a row below and the next after that, 0 past the end
/// of the data: what [`Plane::sample_inside`] reads, in the same order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct QuadPlane {
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) quads: Vec<u32>,
}

impl QuadPlane {
    fn new(plane: &Plane) -> QuadPlane {
        let (w, data) = (plane.width, &plane.data[..]);
        let n = data.len();
        let pack = |a: u8, b: u8, c: u8, d: u8| u32::from_le_bytes([a, b, c, d]);
        let mut quads = vec![0; n];
        // Where all four taps are in the data (a row's last texel reads the next row's
        // first, as the look-up's index arithmetic does): one pass over four slices,
        // which the compiler vectorises.
        let body = n.saturating_sub(w + 1);
        let rows = data.iter().zip(&data[1.min(n)..]);
        let below = data[w.min(n)..].iter().zip(&data[(w + 1).min(n)..]);
        for (q, ((&a, &b), (&c, &d))) in quads[..body].iter_mut().zip(rows.zip(below)) {
            *q = pack(a, b, c, d);
        }
        // The rest: taps past the end read 0.
        let at = |i: usize| data.get(i).copied().unwrap_or(0);
        for (i, q) in quads.iter_mut().enumerate().skip(body) {
            *q = pack(at(i), at(i + 1), at(i + w), at(i + w + 1));
        }
        QuadPlane {
            width: w,
            height: plane.height,
            quads,
        }
    }
}

/// A reference frame made ready to be drawn from many times (what the decoder's
/// frames are textured with): the frame and each plane's look-up quads. Drawing from
/// it gives the same pictures as drawing from the frame, faster (on x86-64; elsewhere
/// the quads are not read).
#[derive(Debug)]
pub struct Texture {
    frame: Frame,
    /// The frame with its face and hair filled in from around them, made the first
    /// time a picture needs it (see `Renderer::render_from`), for the face outline's
    /// positions in the frame it was made for.
    background: Mutex<Option<(Vec<f32>, Arc<Frame>)>>,
    pub(crate) y: QuadPlane,
    pub(crate) u: QuadPlane,
    pub(crate) v: QuadPlane,
}

impl Texture {
    /// Prepares `frame` (one pass over its samples: 0.4 million instructions at QCIF).
    pub fn new(frame: Frame) -> Texture {
        Texture {
            y: QuadPlane::new(&frame.y),
            u: QuadPlane::new(&frame.u),
            v: QuadPlane::new(&frame.v),
            frame,
            background: Mutex::new(None),
        }
    }

    pub fn frame(&self) -> &Frame {
        &self.frame
    }

    /// The frame with the face at `outline` cleared (the key: its positions, x and y,
    /// and whatever else the clearing depends on), `clear` making it when the last one
    /// was for another key.
    pub(crate) fn cleared_background(
        &self,
        outline: &[f32],
        clear: impl FnOnce() -> Frame,
    ) -> Arc<Frame> {
        // A poisoned lock holds a whole entry still (it is replaced only once made).
        let mut cached = self
            .background
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        match &*cached {
            Some((key, frame)) if key.as_slice() == outline => frame.clone(),
            _ => {
                let frame = Arc::new(clear());
                *cached = Some((outline.to_vec(), frame.clone()));
                frame
            }
        }
    }
}

/// A copy prepares nothing again, and makes its own cleared background when needed.
impl Clone for Texture {
    fn clone(&self) -> Texture {
        Texture {
            frame: self.frame.clone(),
            background: Mutex::new(None),
            y: self.y.clone(),
            u: self.u.clone(),
            v: self.v.clone(),
        }
    }
}

/// Two textures are equal when they draw the same pictures: the same frame.
impl PartialEq for Texture {
    fn eq(&self, other: &Texture) -> bool {
        self.frame == other.frame
    }
}

/// A span's depth and texture coordinates as affine functions of the pixel's offset t
/// from the span's first pixel: (value at t = 0, step per pixel). The pixels visited
/// may start later (a row clipped at its start): the k-th of them is at t = start + k.
pub(crate) struct DepthSpan {
    /// The offset k of the first pixel visited (a row clipped at its start).
    pub(crate) start: usize,
    pub(crate) z: (f32, f32),
    pub(crate) u: (f32, f32),
    pub(crate) v: (f32, f32),
}

impl DepthSpan {
    /// Calls `put(k, u, v)` for each pixel nearer than the depth buffer (k indexes
    /// `depth_row`, the visited pixels), updating it and marking the pixel in `mask_row`.
    #[inline(always)]
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN depth must fail the depth test
    pub(crate) fn visit(
        &self,
        depth_row: &mut [f32],
        mut mask_row: Option<&mut [u8]>,
        mut put: impl FnMut(usize, f32, f32),
    ) {
        // The column offset counted in f32 (exact below 2²⁴), from the row's first pixel.
        let mut t = self.start as f32 - 1.0;
        for (k, d) in depth_row.iter_mut().enumerate() {
            t += 1.0;
            let z = self.z.0 + t * self.z.1;
            if !(z < *d) {
                continue;
            }
            *d = z;
            put(k, self.u.0 + t * self.u.1, self.v.0 + t * self.v.1);
            if let Some(m) = mask_row.as_deref_mut().and_then(|m| m.get_mut(k)) {
                *m = 255;
            }
        }
    }

    /// [`Self::visit`] with the bilinear look-up of [`Plane::sample_inside`] (with
    /// `clamped`, of [`Plane::sample`]) from `quads` into `out`, and from the second
    /// plane's quads (of the first's size) into its row, rounded as the renderer rounds:
    /// the same bytes, depths and mask, four pixels at a time (x86-64; elsewhere the
    /// renderer looks up the planes themselves).
    ///
    /// One set of quads serves both look-ups: clamped into the plane, a coordinate whose
    /// texel is in the last column (row) is the last column itself, its fraction 0, so
    /// the quad's wrapped right (lower) neighbour is weighted by exactly 0, and the
    /// border's replicated neighbour would be too.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    pub(crate) fn draw(
        &self,
        depth_row: &mut [f32],
        mask_row: Option<&mut [u8]>,
        quads: &QuadPlane,
        clamped: bool,
        out: &mut [u8],
        second: Option<(&QuadPlane, &mut [u8])>,
    ) {
        // SAFETY: SSE2 is part of the x86-64 baseline: every x86-64 processor has it.
        unsafe { lanes::draw(self, depth_row, mask_row, quads, clamped, out, second) }
    }
}

#[cfg(target_arch = "x86_64")]
mod lanes {
    use super::{DepthSpan, QuadPlane};
    use core::arch::x86_64::*;

    /// The lanes of a vector, first lane first.
    #[target_feature(enable = "sse2")]
    #[inline]
    fn lanes(v: __m128) -> [f32; 4] {
        [
            _mm_cvtss_f32(v),
            _mm_cvtss_f32(_mm_shuffle_ps::<0b01_01_01_01>(v, v)),
            _mm_cvtss_f32(_mm_shuffle_ps::<0b10_10_10_10>(v, v)),
            _mm_cvtss_f32(_mm_shuffle_ps::<0b11_11_11_11>(v, v)),
        ]
    }

    /// `(v as i32).max(0)` of each lane ([`crate::frame::truncate_coordinate`]) as far
    /// as a look-up can tell: NaN gives 0, and a value of 2³¹ or more one past the
    /// plane (2³¹ − 128 where the scalar cast saturates at 2³¹ − 1; a plane has at most
    /// 16 384² texels), which reads 0 in both.
    #[target_feature(enable = "sse2")]
    #[inline]
    fn coordinate(v: __m128) -> __m128i {
        // The largest f32 below 2³¹, first so that a NaN lane stays NaN (minps returns
        // its second operand when either is NaN); cvttps2dq makes NaN i32::MIN.
        let capped = _mm_min_ps(_mm_set1_ps(2_147_483_520.0), v);
        let t = _mm_cvttps_epi32(capped);
        // max(0): clear the negative lanes.
        _mm_andnot_si128(_mm_srai_epi32::<31>(t), t)
    }

    /// Each lane's quad index y·width + x (truncated coordinates, `xf` and `yf` the
    /// same as floats). Computed in f32 where every index of the plane is below 2²⁴
    /// (exact there, and a larger one rounds to one past the plane too); else in usize.
    #[target_feature(enable = "sse2")]
    #[inline]
    fn indices(
        quads: &QuadPlane,
        (xi, yi): (__m128i, __m128i),
        (xf, yf): (__m128, __m128),
    ) -> [usize; 4] {
        match quads.quads.len() <= FLOAT_INDEX_LIMIT {
            true => float_indices(quads.width, xf, yf),
            false => integer_indices(quads.width, xi, yi),
        }
    }

    /// Below it every quad index is exact in f32.
    pub(super) const FLOAT_INDEX_LIMIT: usize = 1 << 24;

    #[target_feature(enable = "sse2")]
    #[inline]
    pub(super) fn float_indices(width: usize, xf: __m128, yf: __m128) -> [usize; 4] {
        let i = _mm_cvttps_epi32(_mm_add_ps(_mm_mul_ps(yf, _mm_set1_ps(width as f32)), xf));
        // Past 2³¹ cvttps2dq gives i32::MIN: as u32, 2³¹, also past the plane.
        [
            _mm_cvtsi128_si32(i),
            _mm_cvtsi128_si32(_mm_shuffle_epi32::<0b01_01_01_01>(i)),
            _mm_cvtsi128_si32(_mm_shuffle_epi32::<0b10_10_10_10>(i)),
            _mm_cvtsi128_si32(_mm_shuffle_epi32::<0b11_11_11_11>(i)),
        ]
        .map(|i| i as u32 as usize)
    }

    #[target_feature(enable = "sse2")]
    #[inline]
    pub(super) fn integer_indices(width: usize, xi: __m128i, yi: __m128i) -> [usize; 4] {
        let (lo, hi) = (_mm_unpacklo_epi32(xi, yi), _mm_unpackhi_epi32(xi, yi));
        [
            _mm_cvtsi128_si64(lo),
            _mm_cvtsi128_si64(_mm_srli_si128::<8>(lo)),
            _mm_cvtsi128_si64(hi),
            _mm_cvtsi128_si64(_mm_srli_si128::<8>(hi)),
        ]
        .map(|p| (p >> 32) as u32 as usize * width + p as u32 as usize)
    }

    /// Each lane's quad (0 past the plane).
    #[target_feature(enable = "sse2")]
    #[inline]
    fn gather(quads: &QuadPlane, at: [usize; 4]) -> __m128i {
        let all = &quads.quads;
        let q = if at.iter().all(|&i| i < all.len()) {
            // SAFETY: every index was just checked against the length. One test for the
            // four lanes, not one each (a twentieth of a decode).
            at.map(|i| unsafe { *all.get_unchecked(i) } as i32)
        } else {
            at.map(|i| all.get(i).copied().unwrap_or(0) as i32)
        };
        _mm_set_epi32(q[3], q[2], q[1], q[0])
    }

    /// The bilinear mix of four quads (a + (b − a)·fx, the same below, then down by fy:
    /// [`crate::Plane::sample_inside`]'s order) rounded as the renderer rounds,
    /// `(p + 0.5) as u8`, one byte a lane.
    #[target_feature(enable = "sse2")]
    #[inline]
    fn mix(q: __m128i, fx: __m128, fy: __m128) -> u32 {
        let byte = _mm_set1_epi32(0xff);
        let a = _mm_cvtepi32_ps(_mm_and_si128(q, byte));
        let b = _mm_cvtepi32_ps(_mm_and_si128(_mm_srli_epi32::<8>(q), byte));
        let c = _mm_cvtepi32_ps(_mm_and_si128(_mm_srli_epi32::<16>(q), byte));
        let d = _mm_cvtepi32_ps(_mm_srli_epi32::<24>(q));
        let top = _mm_add_ps(a, _mm_mul_ps(_mm_sub_ps(b, a), fx));
        let bottom = _mm_add_ps(c, _mm_mul_ps(_mm_sub_ps(d, c), fx));
        let p = _mm_add_ps(top, _mm_mul_ps(_mm_sub_ps(bottom, top), fy));
        // `as u8` saturates, NaN to 0: 256 and over to 256 first (NaN stays NaN, see
        // `coordinate`), cvttps2dq truncates as the cast does (NaN and the far
        // negatives to i32::MIN), and the two saturating packs clamp to 0..=255.
        let x = _mm_min_ps(_mm_set1_ps(256.0), _mm_add_ps(p, _mm_set1_ps(0.5)));
        let i = _mm_cvttps_epi32(x);
        let words = _mm_packs_epi32(i, i);
        _mm_cvtsi128_si32(_mm_packus_epi16(words, words)) as u32
    }

    /// [`DepthSpan::draw`], four pixels a step.
    #[target_feature(enable = "sse2")]
    #[inline]
    pub(super) fn draw(
        span: &DepthSpan,
        depth_row: &mut [f32],
        mut mask_row: Option<&mut [u8]>,
        quads: &QuadPlane,
        clamped: bool,
        out: &mut [u8],
        mut second: Option<(&QuadPlane, &mut [u8])>,
    ) {
        let n = depth_row.len();
        // f32::clamp's bounds; max before min keeps a NaN lane NaN, as clamp does.
        let (zero, max_x, max_y) = (
            _mm_setzero_ps(),
            _mm_set1_ps(quads.width.saturating_sub(1) as f32),
            _mm_set1_ps(quads.height.saturating_sub(1) as f32),
        );
        let step = _mm_set_ps(3.0, 2.0, 1.0, 0.0);
        let (z0, z1) = (_mm_set1_ps(span.z.0), _mm_set1_ps(span.z.1));
        let (u0, u1) = (_mm_set1_ps(span.u.0), _mm_set1_ps(span.u.1));
        let (v0, v1) = (_mm_set1_ps(span.v.0), _mm_set1_ps(span.v.1));
        // The column offsets of the four pixels, stepped by 4: exact below 2²⁴, as the
        // scalar count.
        let mut t = _mm_add_ps(_mm_set1_ps(span.start as f32), step);
        let four = _mm_set1_ps(4.0);
        let mut k = 0;
        while k < n {
            let count = (n - k).min(4);
            let z = _mm_add_ps(z0, _mm_mul_ps(t, z1));
            let old = match depth_row.get(k..k + 4) {
                Some(d) => _mm_set_ps(d[3], d[2], d[1], d[0]),
                // Past the span's end a lane's depth is −∞: no z is nearer.
                None => {
                    let d = |j: usize| depth_row.get(k + j).copied().unwrap_or(f32::NEG_INFINITY);
                    _mm_set_ps(d(3), d(2), d(1), d(0))
                }
            };
            let nearer = _mm_movemask_ps(_mm_cmplt_ps(z, old));
            if nearer != 0 {
                let mut u = _mm_add_ps(u0, _mm_mul_ps(t, u1));
                let mut v = _mm_add_ps(v0, _mm_mul_ps(t, v1));
                if clamped {
                    u = _mm_min_ps(max_x, _mm_max_ps(zero, u));
                    v = _mm_min_ps(max_y, _mm_max_ps(zero, v));
                }
                let (xi, yi) = (coordinate(u), coordinate(v));
                let (xf, yf) = (_mm_cvtepi32_ps(xi), _mm_cvtepi32_ps(yi));
                let (fx, fy) = (_mm_sub_ps(u, xf), _mm_sub_ps(v, yf));
                let at = indices(quads, (xi, yi), (xf, yf));
                let values = mix(gather(quads, at), fx, fy).to_le_bytes();
                // The second plane has the first's size (the renderer pairs only such).
                let values2 = second
                    .as_ref()
                    .map(|(q2, _)| mix(gather(q2, at), fx, fy).to_le_bytes());
                let depths = lanes(z);
                let whole = nearer == 0b1111
                    && depth_row.get(k..k + 4).is_some()
                    && out.get(k..k + 4).is_some()
                    && second
                        .as_ref()
                        .is_none_or(|(_, o2)| o2.get(k..k + 4).is_some())
                    && mask_row.as_ref().is_none_or(|m| m.get(k..k + 4).is_some());
                if whole {
                    depth_row[k..k + 4].copy_from_slice(&depths);
                    out[k..k + 4].copy_from_slice(&values);
                    if let (Some((_, o2)), Some(v2)) = (second.as_mut(), values2) {
                        o2[k..k + 4].copy_from_slice(&v2);
                    }
                    if let Some(m) = mask_row.as_deref_mut().and_then(|m| m.get_mut(k..k + 4)) {
                        m.fill(255);
                    }
                } else {
                    for j in (0..count).filter(|j| nearer & (1 << j) != 0) {
                        let at = k + j;
                        if let Some(d) = depth_row.get_mut(at) {
                            *d = depths[j];
                        }
                        if let Some(o) = out.get_mut(at) {
                            *o = values[j];
                        }
                        if let (Some((_, o2)), Some(v2)) = (second.as_mut(), values2) {
                            if let Some(o) = o2.get_mut(at) {
                                *o = v2[j];
                            }
                        }
                        if let Some(m) = mask_row.as_deref_mut().and_then(|m| m.get_mut(at)) {
                            *m = 255;
                        }
                    }
                }
            }
            t = _mm_add_ps(t, four);
            k += 4;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane(width: usize, height: usize, seed: u32) -> Plane {
        let mut s = seed;
        let data = (0..width * height)
            .map(|_| {
                s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (s >> 24) as u8
            })
            .collect();
        Plane::from_data(width, height, data).unwrap()
    }

    #[test]
    fn every_quad_holds_its_four_taps() {
        for (w, h) in [(1, 1), (1, 5), (5, 1), (2, 2), (7, 5), (176, 3)] {
            let p = plane(w, h, 9);
            let at = |i: usize| p.data.get(i).copied().unwrap_or(0);
            let q = QuadPlane::new(&p);
            assert_eq!(q.quads.len(), w * h);
            for (i, &quad) in q.quads.iter().enumerate() {
                assert_eq!(
                    quad.to_le_bytes(),
                    [at(i), at(i + 1), at(i + w), at(i + w + 1)]
                );
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn four_lanes_draw_what_one_pixel_at_a_time_draws() {
        for (w, h) in [(40, 30), (1, 9), (9, 1)] {
            four_lanes_match_on(w, h);
        }
    }

    #[cfg(target_arch = "x86_64")]
    fn four_lanes_match_on(w: usize, h: usize) {
        let (wf, hf) = (w as f32, h as f32);
        let src = plane(w, h, 11);
        let src2 = plane(w, h, 12);
        let (quads, quads2) = (QuadPlane::new(&src), QuadPlane::new(&src2));
        let mut seed = 7u32;
        let mut next = || {
            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12_345);
            (seed >> 8) as f32 / (1 << 24) as f32
        };
        let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let mut drawn = [0usize; 2];
        for case in 0..8000 {
            let clamped = case % 2 == 1;
            let n = 1 + (case % 13);
            let start = case % 5;
            // Mostly inside the texture, some cases far beyond it, on its last row and
            // column, or not finite.
            let reach = if case % 7 == 0 { 90.0 } else { 3.0 };
            let mut span = DepthSpan {
                start,
                z: (next() * 2.0, (next() - 0.5) * 0.2),
                u: (next() * (wf + 4.0) - 2.0, (next() - 0.5) * reach),
                v: (next() * (hf + 4.0) - 2.0, (next() - 0.5) * reach),
            };
            match case % 97 {
                1 | 2 => span.u.1 = f32::NAN,
                3 | 4 => span.v.0 = f32::INFINITY,
                5 | 6 => span.u.0 = -3.0e9,
                7 | 8 => span.v.0 = 3.0e9,
                9 | 10 => span.z.1 = f32::NAN,
                11 | 12 => (span.u, span.v) = ((wf - 1.0, 0.0), (next() * (hf - 1.0), 0.25)),
                13 | 14 => (span.u, span.v) = ((next() * (wf - 1.0), 0.3), (hf - 1.0, 0.0)),
                15 | 16 => span.v.1 = f32::NAN,
                _ => {}
            }
            let old_depth: Vec<f32> = (0..n).map(|_| 0.5 + next() * 2.0).collect();
            let old_out: Vec<u8> = (0..n).map(|i| (i * 37) as u8).collect();
            let look = |p: &Plane, u: f32, v: f32| match clamped {
                true => p.sample(u, v),
                false => p.sample_inside(u, v),
            };
            // Both chroma planes, then one plane alone (as luma is drawn).
            for pair in [true, false] {
                let (mut d1, mut d2) = (old_depth.clone(), old_depth.clone());
                let (mut o1, mut o2) = (old_out.clone(), old_out.clone());
                let (mut c1, mut c2) = (old_out.clone(), old_out.clone());
                let (mut m1, mut m2) = (vec![0u8; n], vec![0u8; n]);
                span.visit(&mut d1, Some(&mut m1), |k, u, v| {
                    o1[k] = (look(&src, u, v) + 0.5) as u8;
                    if pair {
                        c1[k] = (look(&src2, u, v) + 0.5) as u8;
                    }
                });
                let second = pair.then_some((&quads2, &mut c2[..]));
                span.draw(&mut d2, Some(&mut m2), &quads, clamped, &mut o2, second);
                assert_eq!(bits(&d1), bits(&d2), "depths, case {case}");
                assert_eq!(o1, o2, "first plane, case {case}: {:?}", (span.u, span.v));
                assert_eq!(c1, c2, "second plane, case {case}");
                assert_eq!(m1, m2, "mask, case {case}");
                drawn[usize::from(clamped)] += m1.iter().filter(|&&m| m != 0).count();
            }
        }
        assert!(
            drawn.iter().all(|&d| d > 10_000),
            "{w}x{h}: too few pixels drawn: {drawn:?}"
        );
    }

    /// The f32 indices are the integer ones wherever a plane of up to 2²⁴ quads has
    /// them, and past such a plane wherever the integer ones are.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn both_ways_of_indexing_a_quad_agree() {
        use core::arch::x86_64::*;
        let both = |width: usize, x: [i32; 4], y: [i32; 4]| {
            // SAFETY: SSE2 is part of the x86-64 baseline.
            unsafe {
                let xi = _mm_set_epi32(x[3], x[2], x[1], x[0]);
                let yi = _mm_set_epi32(y[3], y[2], y[1], y[0]);
                let (xf, yf) = (_mm_cvtepi32_ps(xi), _mm_cvtepi32_ps(yi));
                (
                    lanes::float_indices(width, xf, yf),
                    lanes::integer_indices(width, xi, yi),
                )
            }
        };
        let limit = lanes::FLOAT_INDEX_LIMIT;
        let mut seed = 5u64;
        let mut next = |n: u64| {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            ((seed >> 33) % n) as i32
        };
        for width in [1usize, 176, 352, 4095, 4096, 16_384] {
            let height = (limit / width) as i32;
            for _ in 0..2000 {
                // In the plane, just past it, and the far values the coordinates take
                // (2³¹ − 128 where a lane's coordinate is capped).
                let pick = |r: i32, n: i32| match r {
                    0 => n,
                    1 => 2_147_483_520,
                    _ => r % n.max(1),
                };
                let x: [i32; 4] = core::array::from_fn(|_| pick(next(40), width as i32));
                let y: [i32; 4] = core::array::from_fn(|_| pick(next(40), height));
                let (float, integer) = both(width, x, y);
                for j in 0..4 {
                    match integer[j] < width * height as usize {
                        true => assert_eq!(float[j], integer[j], "{width}: {x:?} {y:?}"),
                        false => {
                            assert!(float[j] >= width * height as usize, "{width}: {x:?} {y:?}")
                        }
                    }
                }
            }
        }
    }
}
