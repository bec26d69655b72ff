//! The default estimator: dense analysis by synthesis.
//!
//! Every visible pixel of the face in the reference frame is a sample with a fixed
//! triangle and barycentric weights. For a state p the sample lands in the current
//! frame at the same barycentric point of its triangle's projection (the renderer's
//! planar texturing), and the residual is
//!
//! ```text
//! r = I_t(x(p)) − (g·T + b)          T = reference texture, g, b = lighting gain/offset
//! ```
//!
//! Gauss-Newton on Σ ρ(r) over pose (6), the AUs and (g, b) jointly, with Huber
//! weights, coarse to fine on a pyramid. This is eq. (18)-(22)/(30)-(34) of the paper
//! with every face pixel as a row and the reference as the target, so errors do not
//! accumulate over a sequence.
//!
//! On the finest level the rows are the current frame's face pixels instead, against
//! the model rendered from the reference (render and compare): the cost the decoder's
//! picture is judged by, with the z-buffer of the current pose. The reference-pixel
//! cost is cheaper and converges from further away, but it is biased where triangles
//! fold or collapse (a closing eyelid passes over the fixed eyeball vertices):
//! measured on the synthetic sequence, it held the eyelid pair near zero (mean error
//! 0.12-0.19) and it left 0.14° rotation error at CIF, the render cost 0.02-0.03 and
//! 0.02°.

use super::image::{GradientImage, Pyramid};
use super::jacobian::{apply_step, ProjectedJacobians, VertexBasis};
use super::{
    check_frame_size, conclude_frame, AnalysisSetup, FrameAnalysis, MotionEstimator,
    DEFAULT_MIN_VISIBLE,
};
use crate::EncoderError;
use candide::linalg::solve_spd;
use candide::{Camera, FaceState, Frame};

#[derive(Debug, Clone, PartialEq)]
pub struct DenseOptions {
    /// Pyramid levels (0 = choose from the frame size).
    pub levels: usize,
    /// Gauss-Newton iterations per level, finest last.
    pub iterations_coarse: usize,
    pub iterations_fine: usize,
    /// At most this many samples per level (the finest level is strided to fit).
    pub max_samples: usize,
    /// Huber threshold in robust standard deviations.
    pub huber_k: f32,
    /// Prior weight pulling AUs towards 0 (per unit² and sample). Weak: the eyelids
    /// move few pixels, and a strong prior held them shut against the data.
    pub unit_prior: f64,
    /// Robust residual (grey levels) above which tracking counts as lost.
    pub loss_residual: f64,
    /// Below this fraction of vertices inside the frame, the face has left it.
    pub min_visible: f64,
    /// Estimate a lighting gain and offset beside the geometry.
    pub photometric: bool,
    /// On this many of the finest levels, compare in the current frame's pixels
    /// (render and compare) instead of the reference's; see [`DenseEstimator`].
    pub synthesis_levels: usize,
    /// Below this image motion per unit (pixels) an AU is held at a coarse level.
    pub min_unit_motion: f32,
}

impl Default for DenseOptions {
    fn default() -> Self {
        DenseOptions {
            levels: 0,
            iterations_coarse: 6,
            iterations_fine: 4,
            max_samples: 3000,
            huber_k: 1.345,
            unit_prior: 0.05,
            loss_residual: 30.0,
            min_visible: DEFAULT_MIN_VISIBLE,
            photometric: true,
            synthesis_levels: 1,
            min_unit_motion: 2.0,
        }
    }
}

/// The reference samples of one pyramid level.
#[derive(Debug, Clone)]
struct Level {
    camera: Camera,
    triangle: Vec<u32>,
    beta: Vec<f32>,
    gamma: Vec<f32>,
    template: Vec<f32>,
    /// Sample stride of this level (the current-frame samples use the same).
    stride: usize,
    /// The reference image of this level and the model's projection on it.
    reference: GradientImage,
    reference_positions: Vec<[f32; 2]>,
}

pub struct DenseEstimator {
    setup: AnalysisSetup,
    options: DenseOptions,
    basis: VertexBasis,
    levels: Vec<Level>,
    state: FaceState,
    gain: f64,
    offset: f64,
    frame_index: usize,
    projection: ProjectedJacobians,
    corners: Vec<[f32; 2]>,
    residuals: Vec<f32>,
    points: Vec<candide::ImagePoint>,
    target: candide::Coverage,
    /// Per triangle, the linear part of the current-frame → reference map.
    inverse_maps: Vec<[f32; 4]>,
    normal: NormalEquations,
}

/// Accumulated Gauss-Newton normal equations (upper triangle of JᵀWJ, and JᵀWr).
#[derive(Debug, Clone, Default)]
struct NormalEquations {
    size: usize,
    hessian: Vec<f32>,
    gradient: Vec<f32>,
    used: usize,
}

impl NormalEquations {
    fn reset(&mut self, size: usize) {
        self.size = size;
        self.hessian.clear();
        self.hessian.resize(size * size, 0.0);
        self.gradient.clear();
        self.gradient.resize(size, 0.0);
        self.used = 0;
    }

    #[inline]
    fn add(&mut self, row: &[f32], residual: f32, weight: f32) {
        let n = self.size;
        for p in 0..n {
            let wp = weight * row[p];
            self.gradient[p] += wp * residual;
            let h = &mut self.hessian[p * n..(p + 1) * n];
            for q in p..n {
                h[q] += wp * row[q];
            }
        }
        self.used += 1;
    }
}

impl DenseEstimator {
    pub fn new(
        setup: AnalysisSetup,
        options: DenseOptions,
    ) -> Result<DenseEstimator, EncoderError> {
        let model = &setup.model;
        let basis = VertexBasis::new(model, &setup.calibration.shape, &setup.units)?;
        let (w, _) = (setup.reference.width(), setup.reference.height());
        let level_count = if options.levels > 0 {
            options.levels
        } else {
            // Coarsest level about 40-90 px wide.
            let mut n = 1;
            while (w >> n) >= 80 {
                n += 1;
            }
            n
        };
        let pyramid = Pyramid::new(&setup.reference.y, level_count);
        let mut projection = ProjectedJacobians::default();
        let mut levels = Vec::new();
        for (l, image) in pyramid.levels.iter().enumerate() {
            let camera = setup.camera.scaled(1.0 / (1u32 << l) as f64);
            projection.compute(model, &basis, &camera, &setup.calibration, false);
            let mut points = Vec::new();
            projection.image_points_into(&mut points);
            let coverage = candide::coverage(&points, &model.faces, image.width, image.height);
            let covered = coverage.triangle.iter().filter(|&&t| t != u32::MAX).count();
            let stride = ((covered as f64 / options.max_samples.max(1) as f64)
                .sqrt()
                .ceil() as usize)
                .max(1);
            let mut level = Level {
                camera,
                triangle: Vec::new(),
                beta: Vec::new(),
                gamma: Vec::new(),
                template: Vec::new(),
                stride,
                reference: image.clone(),
                reference_positions: projection
                    .positions
                    .iter()
                    .map(|p| [p.x as f32, p.y as f32])
                    .collect(),
            };
            for y in (0..image.height).step_by(stride) {
                for x in (0..image.width).step_by(stride) {
                    let i = y * image.width + x;
                    let t = coverage.triangle[i];
                    if t == u32::MAX {
                        continue;
                    }
                    level.triangle.push(t);
                    level.beta.push(coverage.beta[i]);
                    level.gamma.push(coverage.gamma[i]);
                    level.template.push(image.value[i]);
                }
            }
            levels.push(level);
        }
        let state = setup.calibration.clone();
        Ok(DenseEstimator {
            setup,
            options,
            basis,
            levels,
            state,
            gain: 1.0,
            offset: 0.0,
            frame_index: 0,
            projection,
            corners: Vec::new(),
            residuals: Vec::new(),
            points: Vec::new(),
            target: candide::Coverage::default(),
            inverse_maps: Vec::new(),
            normal: NormalEquations::default(),
        })
    }

    /// Number of reference samples per pyramid level, finest first.
    pub fn sample_counts(&self) -> Vec<usize> {
        self.levels.iter().map(|l| l.template.len()).collect()
    }

    /// One Gauss-Newton step at one level; returns the robust residual σ seen and the
    /// step length.
    fn step(&mut self, level: usize, image: &GradientImage, sigma: f32) -> Option<(f32, f64)> {
        let n = self.basis.parameter_count();
        let np = n + 2;
        self.projection.compute(
            &self.setup.model,
            &self.basis,
            &self.levels[level].camera,
            &self.state,
            true,
        );
        self.corners.clear();
        self.corners.extend(
            self.projection
                .positions
                .iter()
                .map(|p| [p.x as f32, p.y as f32]),
        );
        self.normal.reset(np);
        self.residuals.clear();
        let threshold = self.options.huber_k * sigma.max(1.0);
        if level < self.options.synthesis_levels {
            self.accumulate_synthesis(level, image, threshold);
        } else {
            self.accumulate_reference(level, image, threshold);
        }
        let data_scale = self.normal.used as f64;
        if self.normal.used < np * 4 {
            return None;
        }
        let hessian = &self.normal.hessian;
        let mut h: Vec<f64> = vec![0.0; np * np];
        for p in 0..np {
            for q in p..np {
                h[p * np + q] = hessian[p * np + q] as f64;
                h[q * np + p] = hessian[p * np + q] as f64;
            }
        }
        let mut g: Vec<f64> = self.normal.gradient.iter().map(|&v| v as f64).collect();
        // Priors, scaled by the data term so they mean the same at every level.
        for (k, channel) in self.basis.channels.iter().enumerate() {
            let lambda = self.options.unit_prior * data_scale;
            h[(6 + k) * np + 6 + k] += lambda;
            g[6 + k] += lambda * channel.value(&self.state);
        }
        if !self.options.photometric {
            h[n * np + n] += 1.0;
            h[(n + 1) * np + n + 1] += 1.0;
        } else {
            h[n * np + n] += 1e-3 * data_scale * 255.0 * 255.0;
            g[n] += 1e-3 * data_scale * 255.0 * 255.0 * (self.gain - 1.0);
        }
        // Levenberg damping keeps the first steps sane on poorly conditioned frames.
        for p in 0..np {
            h[p * np + p] *= 1.0 + 1e-4;
            h[p * np + p] += 1e-9;
        }
        // A unit that moves its vertices by less than `min_unit_motion` pixels per unit at
        // a coarse level is not seen there (the eyelids at QCIF/2): it keeps its value
        // until a finer level.
        if level > 0 {
            for k in 0..self.basis.channels.len() {
                if self.channel_motion(6 + k) < self.options.min_unit_motion {
                    let p = 6 + k;
                    for q in 0..np {
                        h[p * np + q] = 0.0;
                        h[q * np + p] = 0.0;
                    }
                    h[p * np + p] = 1.0;
                    g[p] = 0.0;
                }
            }
        }
        let minus_g: Vec<f64> = g.iter().map(|v| -v).collect();
        let delta = solve_spd(&h, &minus_g, np)?;
        apply_step(&mut self.state, &self.basis, &delta[..n]);
        if self.options.photometric {
            self.gain = (self.gain + delta[n]).clamp(0.5, 2.0);
            self.offset = (self.offset + delta[n + 1]).clamp(-80.0, 80.0);
        }
        let new_sigma = robust_sigma(&mut self.residuals);
        let step_size = delta[..n].iter().map(|d| d * d).sum::<f64>().sqrt();
        Some((new_sigma, step_size))
    }

    /// Largest image motion (pixels per unit) of parameter `k` over the vertices.
    fn channel_motion(&self, k: usize) -> f32 {
        let n = self.projection.parameter_count;
        self.projection
            .rows
            .chunks_exact(2 * n)
            .map(|row| row[k].hypot(row[n + k]))
            .fold(0.0, f32::max)
    }

    /// Rows over the reference's face pixels: r = I_t(x(p)) − (g·T + b), each sample
    /// carried to the current frame by its triangle's projection.
    fn accumulate_reference(&mut self, level: usize, image: &GradientImage, threshold: f32) {
        let n = self.basis.parameter_count();
        let np = n + 2;
        let lv = &self.levels[level];
        let rows = &self.projection.rows;
        let faces = &self.setup.model.faces;
        let mut jrow = vec![0f32; np];
        let jrow = &mut jrow[..];
        let (gain, offset) = (self.gain as f32, self.offset as f32);
        for s in 0..lv.template.len() {
            let face = faces[lv.triangle[s] as usize];
            let (b, c) = (lv.beta[s], lv.gamma[s]);
            let a = 1.0 - b - c;
            let [ia, ib, ic] = face.map(|v| v as usize);
            let (pa, pb, pc) = (self.corners[ia], self.corners[ib], self.corners[ic]);
            let x = a * pa[0] + b * pb[0] + c * pc[0];
            let y = a * pa[1] + b * pb[1] + c * pc[1];
            if !image.contains(x, y, 1.0) {
                continue;
            }
            let sample = image.sample(x, y);
            let t = lv.template[s];
            let r = sample.value - (gain * t + offset);
            self.residuals.push(r.abs());
            motion_row(
                rows,
                n,
                [ia, ib, ic],
                [a, b, c],
                [sample.gx, sample.gy],
                jrow,
            );
            jrow[n] = -t;
            jrow[n + 1] = -1.0;
            if !self.options.photometric {
                jrow[n] = 0.0;
                jrow[n + 1] = 0.0;
            }
            self.normal.add(jrow, r, huber_weight(r, threshold));
        }
    }

    /// Rows over the current frame's face pixels: r = I_t(q) − (g·R(q) + b), with R the
    /// reference rendered by the model (what the decoder shows). Unlike the reference's
    /// pixels, these see the z-buffer of the current pose: where the eyelid closes over
    /// the eyeball or a triangle shrinks to a line, the reference's samples would be
    /// compared with a surface that hides them, and bias the lids open or shut.
    /// With q ↦ x_ref affine per triangle (linear part M), ∇R = Mᵀ∇T, and a vertex
    /// motion δ moves the rendered content by the barycentric mix of δ, so
    /// ∂R(q)/∂p = −∇R · Σ βₖ ∂vₖ/∂p.
    fn accumulate_synthesis(&mut self, level: usize, image: &GradientImage, threshold: f32) {
        let n = self.basis.parameter_count();
        let np = n + 2;
        let lv = &self.levels[level];
        let faces = &self.setup.model.faces;
        self.projection.image_points_into(&mut self.points);
        candide::coverage_into(
            &self.points,
            faces,
            image.width,
            image.height,
            &mut self.target,
        );
        // Per triangle: M = S·P⁻¹, P and S the edge matrices in the frame and reference.
        self.inverse_maps.clear();
        self.inverse_maps.extend(faces.iter().map(|face| {
            let [ia, ib, ic] = face.map(|v| v as usize);
            let (pa, pb, pc) = (self.corners[ia], self.corners[ib], self.corners[ic]);
            let (sa, sb, sc) = (
                lv.reference_positions[ia],
                lv.reference_positions[ib],
                lv.reference_positions[ic],
            );
            let (p00, p10, p01, p11) = (pb[0] - pa[0], pb[1] - pa[1], pc[0] - pa[0], pc[1] - pa[1]);
            let det = p00 * p11 - p01 * p10;
            if det.abs() < 1e-6 {
                return [0.0; 4];
            }
            let inv = [p11 / det, -p01 / det, -p10 / det, p00 / det];
            let (s00, s10, s01, s11) = (sb[0] - sa[0], sb[1] - sa[1], sc[0] - sa[0], sc[1] - sa[1]);
            [
                s00 * inv[0] + s01 * inv[2],
                s00 * inv[1] + s01 * inv[3],
                s10 * inv[0] + s11 * inv[2],
                s10 * inv[1] + s11 * inv[3],
            ]
        }));
        let rows = &self.projection.rows;
        let mut jrow = vec![0f32; np];
        let jrow = &mut jrow[..];
        let (gain, offset) = (self.gain as f32, self.offset as f32);
        let reference = &lv.reference;
        let width = image.width;
        for y in (1..image.height.saturating_sub(1)).step_by(lv.stride) {
            for x in (1..width.saturating_sub(1)).step_by(lv.stride) {
                let i = y * width + x;
                let t = self.target.triangle[i];
                if t == u32::MAX {
                    continue;
                }
                let m = self.inverse_maps[t as usize];
                let [ia, ib, ic] = faces[t as usize].map(|v| v as usize);
                let (b, c) = (self.target.beta[i], self.target.gamma[i]);
                let a = 1.0 - b - c;
                let (sa, sb, sc) = (
                    lv.reference_positions[ia],
                    lv.reference_positions[ib],
                    lv.reference_positions[ic],
                );
                let u = a * sa[0] + b * sb[0] + c * sc[0];
                let v = a * sa[1] + b * sb[1] + c * sc[1];
                if !reference.contains(u, v, 1.0) {
                    continue;
                }
                let texel = reference.sample(u, v);
                // ∇R = Mᵀ ∇T (M maps the frame's pixel offsets to the reference's).
                let rx = m[0] * texel.gx + m[2] * texel.gy;
                let ry = m[1] * texel.gx + m[3] * texel.gy;
                let r = image.value[i] - (gain * texel.value + offset);
                self.residuals.push(r.abs());
                motion_row(rows, n, [ia, ib, ic], [a, b, c], [rx, ry], jrow);
                // ∂(g·R)/∂p: the same rounding as g·(∇R·motion).
                jrow[..n].iter_mut().for_each(|j| *j *= gain);
                jrow[n] = -texel.value;
                jrow[n + 1] = -1.0;
                if !self.options.photometric {
                    jrow[n] = 0.0;
                    jrow[n + 1] = 0.0;
                }
                self.normal.add(jrow, r, huber_weight(r, threshold));
            }
        }
    }
}

/// The geometric part of one Gauss-Newton row: the gradient `g` dotted with the image
/// motion of a point at barycentric `weights` of the triangle `corners`, per parameter.
#[inline]
fn motion_row(
    rows: &[f32],
    n: usize,
    corners: [usize; 3],
    weights: [f32; 3],
    g: [f32; 2],
    jrow: &mut [f32],
) {
    let [ra, rb, rc] = corners.map(|v| &rows[v * 2 * n..(v + 1) * 2 * n]);
    let [a, b, c] = weights;
    for k in 0..n {
        let dj = a * ra[k] + b * rb[k] + c * rc[k];
        let di = a * ra[n + k] + b * rb[n + k] + c * rc[n + k];
        jrow[k] = g[0] * dj + g[1] * di;
    }
}

/// Huber's weight: 1 inside the threshold, threshold/|r| outside.
#[inline]
fn huber_weight(r: f32, threshold: f32) -> f32 {
    if r.abs() <= threshold {
        1.0
    } else {
        threshold / r.abs()
    }
}

/// 1.4826 · median |r|: the standard deviation of Gaussian residuals, robust to outliers.
fn robust_sigma(abs_residuals: &mut [f32]) -> f32 {
    if abs_residuals.is_empty() {
        return f32::INFINITY;
    }
    let mid = abs_residuals.len() / 2;
    let (_, median, _) = abs_residuals.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    1.4826 * *median
}

impl MotionEstimator for DenseEstimator {
    fn analyse(&mut self, frame: &Frame) -> Result<FrameAnalysis, EncoderError> {
        check_frame_size(&self.setup.reference, frame)?;
        let pyramid = Pyramid::new(&frame.y, self.levels.len());
        let mut sigma = 10.0f32;
        let coarsest = pyramid.levels.len().min(self.levels.len());
        for level in (0..coarsest).rev() {
            let iterations = if level == 0 {
                self.options.iterations_fine
            } else {
                self.options.iterations_coarse
            };
            for _ in 0..iterations {
                match self.step(level, &pyramid.levels[level], sigma) {
                    Some((s, step)) => {
                        sigma = s;
                        if step < 1e-4 {
                            break;
                        }
                    }
                    None => break,
                }
            }
        }
        let index = self.frame_index;
        self.frame_index += 1;
        Ok(conclude_frame(
            &self.setup,
            &self.basis,
            &mut self.projection,
            &self.state,
            index,
            sigma as f64,
            self.options.loss_residual,
            self.options.min_visible,
        ))
    }

    fn reset(&mut self, state: FaceState) {
        self.state = state;
        self.gain = 1.0;
        self.offset = 0.0;
    }
}
