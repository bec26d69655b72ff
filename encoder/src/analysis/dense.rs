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
//!
//! The eyelids, when they move less than `fine_unit_motion` pixels per unit there (at
//! QCIF, ~3 px), are compared in small boxes around their vertices, every pixel the mean
//! of 2×2 sub-samples of the reference with its camera blur undone ([`sharpen`]): a
//! camera pixel integrates its area, and frame 0 is already so blurred. With only one
//! of the two (sub-samples or sharpening) the eyelids kept 0.04-0.08 mean error at
//! QCIF, with both 0.014-0.016.

use super::image::{GradientImage, Pyramid};
use super::jacobian::{apply_step, ProjectedJacobians, VertexBasis};
use super::normal::{MeshNormalEquations, NormalEquations};
use super::{
    check_frame_size, conclude_frame, used_bounds, AnalysisSetup, FrameAnalysis, MotionEstimator,
    TrackingEvent, DEFAULT_MIN_VISIBLE,
};
use crate::EncoderError;
use candide::linalg::solve_spd;
use candide::{Camera, FaceState, Frame};

/// The lighting gain's bounds. A frame whose face needs a gain at the lower one and
/// whose face box has under [`MIN_CONTRAST_SHARE`] of the reference face's contrast has
/// lost the face (a flat frame was fitted with the gain there and a residual of half the
/// texture's contrast, under the residual's limit, and was patched into the reference).
const MIN_GAIN: f64 = 0.5;
const MAX_GAIN: f64 = 2.0;

/// The share of the reference face's contrast (luma standard deviation) under which a
/// frame at the gain's lower bound shows no face: a covered camera or a blank frame has
/// a few percent (sensor noise), a face in a room whose light halved keeps about half.
const MIN_CONTRAST_SHARE: f64 = 0.15;

/// How much sparser the sparse first finest steps sample
/// ([`DenseOptions::sparse_iterations_fine`]).
const SPARSE_STRIDE_FACTOR: usize = 2;

#[derive(Debug, Clone, PartialEq)]
pub struct DenseOptions {
    /// Pyramid levels (0 = choose from the frame size).
    pub levels: usize,
    /// Gauss-Newton iterations per level, finest last.
    pub iterations_coarse: usize,
    pub iterations_fine: usize,
    /// Of the finest level's iterations, the first this many look at every other sample
    /// in each direction where that level samples every pixel (a small face, QCIF),
    /// without the anti-aliased eye boxes, and hold the units that move less than
    /// `min_unit_motion` per sample there (as a coarse level does): the state is still
    /// far from the answer then, and a quarter of the samples moves it as far. The
    /// last iteration always sees every pixel, and so do the others once a sparse step
    /// has too few rows. See [`DenseOptions::default`] for the figures.
    pub sparse_iterations_fine: usize,
    /// At most this many samples per level (the finest level is strided to fit).
    pub max_samples: usize,
    /// At most this many samples on each coarser level (a regular subset).
    pub max_coarse_samples: usize,
    /// A coarse level stops once a step moves the face by less than this RMS (pixels of
    /// the finest level).
    pub coarse_stop_motion: f64,
    /// A sparse finest step that moves the face by less than this RMS (pixels) hands
    /// over to the last, full step at once.
    pub sparse_stop_motion: f64,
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
    /// Below this image motion per unit (pixels; per sample on a sparse finest step) an
    /// AU is held at a coarse level and on the sparse finest steps.
    pub min_unit_motion: f32,
    /// Units of `fine_units` that move their vertices by less than this many pixels per
    /// unit on the finest level (the eyelids at QCIF) are compared in an anti-aliased
    /// synthesis.
    pub fine_unit_motion: f32,
    /// The units that may get that synthesis. Only the eyelids need it: with the lips
    /// too (3 px per unit on deadline_qcif) it was a third of the encoder's time, for
    /// the same face PSNR (measured: ±0.1 dB on the shared sequences).
    pub fine_units: Vec<candide::Auv>,
    /// Sub-samples per axis of that anti-aliased synthesis.
    pub fine_supersample: usize,
    /// The source's pixels integrate their area (every real camera): the finest level
    /// looks the reference up by Catmull-Rom and compares the fine units in anti-aliased
    /// boxes of a sharpened reference. Off, for point-sampled sources (the synthetic
    /// generator with `--supersample 1`): bilinear look-ups and no boxes, which fit
    /// those better (measured: eyelids 0.008 / 0.025 mean error against 0.024 / 0.057).
    pub area_sampling: bool,
}

impl Default for DenseOptions {
    fn default() -> Self {
        DenseOptions {
            levels: 0,
            // 3 fine iterations kept the face PSNR but left the point-sampled synthetic
            // eyelid at 0.035 mean error. 3 coarse ones, with `step`'s motion the applied
            // one: together 0.89 of deadline_qcif's encode instructions, the
            // shared sequences' face PSNR over five texture shares −0.14 to +0.31 dB
            // (before that fix they had cost up to 0.3 dB at 300 bit/s).
            iterations_coarse: 3,
            iterations_fine: 4,
            // Measured: 0.81 of the encode time of deadline_qcif; without texture patches
            // (whose schedule makes every cell swing by ±0.3 dB for any change) the face
            // PSNR of the shared QCIF sequences at 1000 and 2000 bit/s within 0.02 dB,
            // at 300 bit/s (the rate control's own swings) −0.19 to +0.15;
            // the synthetic sequences' faces are sampled at stride 2 and 3, so their errors
            // are unchanged (sparse steps at every stride kept them within their targets:
            // the point-sampled roll error 0.008° → 0.022°, its lid 0.026 → 0.028, against
            // 0.03). One sparse iteration saved half as much; sparse steps at CIF (stride
            // 3 → 6) cost akiyo 0.44 dB at 1000 bit/s. Three of four (only the last step
            // full, with the eye boxes): 0.87 of the encode time again; without patches
            // the QCIF sequences at 1000-2000 bit/s within 0.02 dB, at 300 bit/s −0.05 to
            // +0.13; with patches (five texture shares, mean) −0.03 to +0.07.
            sparse_iterations_fine: 3,
            max_samples: 3000,
            max_coarse_samples: 600,
            coarse_stop_motion: 0.2,
            // As a coarse level's stop: 0.91 of deadline_qcif's encode instructions
            // (the third sparse step skipped on 71 % of its frames); the QCIF sequences'
            // face PSNR without patches within 0.03 dB at 600-2000 bit/s, at 300 −0.26
            // to +0.03; over five texture shares −0.17 to +0.29. 0.1 saved 2 %.
            sparse_stop_motion: 0.2,
            huber_k: 1.345,
            unit_prior: 0.05,
            loss_residual: 30.0,
            min_visible: DEFAULT_MIN_VISIBLE,
            photometric: true,
            synthesis_levels: 1,
            min_unit_motion: 2.0,
            fine_unit_motion: 4.0,
            fine_units: vec![candide::Auv::EyesClosed, candide::Auv::UpperLidRaiser],
            fine_supersample: 2,
            area_sampling: true,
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
    /// The reference with the camera's pixel blur undone (see [`sharpen`]).
    sharpened: GradientImage,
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
    frame_index: u64,
    projection: ProjectedJacobians,
    corners: Vec<[f32; 2]>,
    residuals: Vec<f32>,
    points: Vec<candide::ImagePoint>,
    /// `points` on the finest level's sample grid.
    grid_points: Vec<candide::ImagePoint>,
    target: candide::Coverage,
    /// Per triangle, the linear part of the current-frame → reference map.
    inverse_maps: Vec<[f32; 4]>,
    /// Per channel, the vertices it moves (for the anti-aliased region; none for a
    /// channel outside `fine_units`).
    channel_vertices: Vec<Vec<usize>>,
    fine_points: Vec<candide::ImagePoint>,
    fine_target: candide::Coverage,
    /// The anti-aliased regions of this step (x0, y0, x1, y1, inclusive), disjoint.
    pixel_boxes: Vec<[usize; 4]>,
    /// Per channel, its largest image motion this step (pixels per unit).
    channel_motions: Vec<f32>,
    /// The rows of the anti-aliased eye boxes (several triangles per pixel).
    normal: NormalEquations,
    /// Every other row (one triangle each).
    mesh: MeshNormalEquations,
    /// This step is one of the sparse first finest ones (`sparse_iterations_fine`).
    sparse_step: bool,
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
                // Only the finest level's boxes read it.
                sharpened: if l == 0 {
                    sharpen(image)
                } else {
                    GradientImage::default()
                },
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
            // The coarse levels only bring the state into the finest level's reach: a
            // regular subset of their samples does (measured: 600 against ~1000 at QCIF/2,
            // the same face PSNR and synthetic errors, 7 % less analysis).
            if l > 0 {
                let cap = options.max_coarse_samples.max(1);
                let count = level.template.len();
                if count > cap {
                    let keep: Vec<usize> = (0..cap).map(|k| k * count / cap).collect();
                    level.triangle = keep.iter().map(|&i| level.triangle[i]).collect();
                    level.beta = keep.iter().map(|&i| level.beta[i]).collect();
                    level.gamma = keep.iter().map(|&i| level.gamma[i]).collect();
                    level.template = keep.iter().map(|&i| level.template[i]).collect();
                }
            }
            levels.push(level);
        }
        let state = setup.calibration.clone();
        let mut mesh = MeshNormalEquations::new(&setup.model.faces, basis.shaped.len());
        mesh.set_columns(
            (0..basis.shaped.len())
                .map(|v| basis.columns_moving(v))
                .collect(),
        );
        let boxed_positions: Vec<usize> = options
            .fine_units
            .iter()
            .filter_map(|&u| model.auv_position(u))
            .collect();
        let channel_vertices = basis
            .channels
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let boxed = boxed_positions.contains(&c.positive)
                    || c.negative.is_some_and(|n| boxed_positions.contains(&n));
                if !boxed {
                    return Vec::new();
                }
                (0..basis.shaped.len())
                    .filter(|&v| basis.channels_moving(v).contains(&(k as u16)))
                    .collect()
            })
            .collect();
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
            grid_points: Vec::new(),
            target: candide::Coverage::default(),
            inverse_maps: Vec::new(),
            channel_vertices,
            fine_points: Vec::new(),
            fine_target: candide::Coverage::default(),
            pixel_boxes: Vec::new(),
            channel_motions: Vec::new(),
            normal: NormalEquations::default(),
            mesh,
            sparse_step: false,
        })
    }

    /// Number of reference samples per pyramid level, finest first.
    pub fn sample_counts(&self) -> Vec<usize> {
        self.levels.iter().map(|l| l.template.len()).collect()
    }

    /// One Gauss-Newton step at one level; returns the robust residual σ seen and the
    /// step's RMS image motion of the vertices (pixels of the finest level).
    /// It and its parts (`accumulate_*`, the look-ups, the rasteriser, the normal
    /// equations) are always inlined into `analyse`: compiled as one loop nest they cost
    /// 11 % less of an encode, with the same arithmetic (the streams byte for byte).
    #[inline(always)]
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
        self.update_channel_motions();
        self.corners.clear();
        self.corners.extend(
            self.projection
                .positions
                .iter()
                .map(|p| [p.x as f32, p.y as f32]),
        );
        self.normal.reset(np);
        self.mesh.reset(n);
        self.residuals.clear();
        let threshold = self.options.huber_k * sigma.max(1.0);
        if level < self.options.synthesis_levels {
            self.accumulate_synthesis(level, image, threshold);
        } else {
            self.accumulate_reference(level, image, threshold);
        }
        self.normal.flush();
        self.normal.absorb(&self.mesh, &self.projection.rows);
        let data_scale = self.normal.used as f64;
        if self.normal.used < np * 4 {
            return None;
        }
        let mut h: Vec<f64> = vec![0.0; np * np];
        for p in 0..np {
            for q in p..np {
                let v = self.normal.hessian_at(p, q) as f64;
                h[p * np + q] = v;
                h[q * np + p] = v;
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
        // until a finer level. On a sparse step, per sample of its doubled stride.
        if level > 0 || self.sparse_step {
            let per_sample = 1.0 / self.stride_factor() as f32;
            for k in 0..self.basis.channels.len() {
                if self.channel_motions[k] * per_sample < self.options.min_unit_motion {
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
        let mut delta = solve_spd(&h, &minus_g, np)?;
        // The step's motion is the one applied: a unit held at its bound moves less than
        // the solve asked (measured: with the asked one, a coarse level of deadline_qcif
        // iterated to the cap of 6 on 535 of its 1374 frames, with the applied one 283:
        // its jaw pushed against 1 counted as motion).
        apply_step(&mut self.state, &self.basis, &mut delta[..n]);
        if self.options.photometric {
            self.gain = (self.gain + delta[n]).clamp(MIN_GAIN, MAX_GAIN);
            self.offset = (self.offset + delta[n + 1]).clamp(-80.0, 80.0);
        }
        let new_sigma = robust_sigma(&mut self.residuals);
        let motion = self.step_motion(&delta[..n]) * (1u32 << level) as f64;
        Some((new_sigma, motion))
    }

    /// How many of the level's sample strides this step's samples are apart: more on a
    /// sparse step.
    fn stride_factor(&self) -> usize {
        if self.sparse_step {
            SPARSE_STRIDE_FACTOR
        } else {
            1
        }
    }

    /// RMS image motion of the vertices under a parameter step, in this level's pixels
    /// (the Jacobians of the state before it).
    #[inline(always)]
    fn step_motion(&self, delta: &[f64]) -> f64 {
        let n = self.projection.parameter_count;
        let mut sum = 0.0f64;
        let mut count = 0usize;
        for row in self.projection.rows.chunks_exact(2 * n) {
            let (dj, di) = row.split_at(n);
            let dx: f64 = dj.iter().zip(delta).map(|(&j, d)| j as f64 * d).sum();
            let dy: f64 = di.iter().zip(delta).map(|(&j, d)| j as f64 * d).sum();
            sum += dx * dx + dy * dy;
            count += 1;
        }
        (sum / count.max(1) as f64).sqrt()
    }

    /// Per channel, its largest image motion (pixels per unit) over the vertices, into
    /// `channel_motions` (once per step: it is read per channel twice).
    #[inline(always)]
    fn update_channel_motions(&mut self) {
        let n = self.projection.parameter_count;
        let channels = self.basis.channels.len();
        self.channel_motions.clear();
        self.channel_motions.resize(channels, 0.0);
        for row in self.projection.rows.chunks_exact(2 * n) {
            for (k, largest) in self.channel_motions.iter_mut().enumerate() {
                let (dj, di) = (row[6 + k], row[n + 6 + k]);
                *largest = largest.max(dj * dj + di * di);
            }
        }
        self.channel_motions.iter_mut().for_each(|m| *m = m.sqrt());
    }

    /// Rows over the reference's face pixels: r = I_t(x(p)) − (g·T + b), each sample
    /// carried to the current frame by its triangle's projection.
    #[inline(always)]
    fn accumulate_reference(&mut self, level: usize, image: &GradientImage, threshold: f32) {
        let lv = &self.levels[level];
        let faces = &self.setup.model.faces;
        let (gain, offset) = (self.gain as f32, self.offset as f32);
        let photometric = self.options.photometric;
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
            self.mesh.add(
                lv.triangle[s] as usize,
                [ia, ib, ic],
                [a, b, c],
                [sample.gx, sample.gy],
                photometric_columns(t, photometric),
                r,
                huber_weight(r, threshold),
            );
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
    #[inline(always)]
    fn accumulate_synthesis(&mut self, level: usize, image: &GradientImage, threshold: f32) {
        let lv = &self.levels[level];
        let faces = &self.setup.model.faces;
        self.projection.image_points_into(&mut self.points);
        // Rasterise only the sample grid (pixels 1 + k·stride): barycentric weights and
        // depth are affine, so they are the same as at full size, for 1/stride² the work.
        let stride = self.stride_factor() * lv.stride;
        // Only the cells of the face's bounding box: the rasteriser clears and the loop
        // below visits the face's area, not the frame's (17 % of a QCIF encode).
        let [cells_x, cells_y] =
            [image.width, image.height].map(|extent| extent.saturating_sub(2).div_ceil(stride));
        let (mut low, mut high) = (
            glam::DVec2::splat(f64::INFINITY),
            glam::DVec2::splat(f64::NEG_INFINITY),
        );
        for p in &self.points {
            if p.position.is_finite() {
                low = low.min(p.position);
                high = high.max(p.position);
            }
        }
        let cell_range = |lo: f64, hi: f64, cells: usize| {
            let first = ((lo - 1.0) / stride as f64)
                .floor()
                .clamp(0.0, cells as f64) as usize;
            let end = ((hi - 1.0) / stride as f64 + 1.0)
                .ceil()
                .clamp(0.0, cells as f64) as usize;
            (first, end.max(first))
        };
        let (first_x, end_x) = cell_range(low.x, high.x, cells_x);
        let (first_y, end_y) = cell_range(low.y, high.y, cells_y);
        let (grid_width, grid_height) = (end_x - first_x, end_y - first_y);
        let origin = glam::DVec2::new((1 + first_x * stride) as f64, (1 + first_y * stride) as f64);
        points_on_grid(
            &self.points,
            origin,
            1.0 / stride as f64,
            &mut self.grid_points,
        );
        candide::coverage_into(
            &self.grid_points,
            faces,
            grid_width,
            grid_height,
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
        self.pixel_boxes.clear();
        let area_sampling = self.options.area_sampling;
        if level == 0 && area_sampling && !self.sparse_step {
            self.find_fine_boxes(image);
            for b in 0..self.pixel_boxes.len() {
                let region = self.pixel_boxes[b];
                self.accumulate_supersampled(image, region, threshold);
            }
        }
        let boxes = &self.pixel_boxes;
        let faces = &self.setup.model.faces;
        let lv = &self.levels[level];
        let (gain, offset) = (self.gain as f32, self.offset as f32);
        let photometric = self.options.photometric;
        let reference = &lv.reference;
        let width = image.width;
        let inside = |x: usize, y: usize| {
            boxes
                .iter()
                .any(|&[x0, y0, x1, y1]| x >= x0 && x <= x1 && y >= y0 && y <= y1)
        };
        for gy in 0..grid_height {
            let y = 1 + (first_y + gy) * stride;
            for gx in 0..grid_width {
                let x = 1 + (first_x + gx) * stride;
                let i = y * width + x;
                let g = gy * grid_width + gx;
                let t = self.target.triangle[g];
                if t == u32::MAX || inside(x, y) {
                    continue;
                }
                let m = self.inverse_maps[t as usize];
                let [ia, ib, ic] = faces[t as usize].map(|v| v as usize);
                let (b, c) = (self.target.beta[g], self.target.gamma[g]);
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
                // Catmull-Rom: a bilinear look-up blurs by up to half a pixel, as much as
                // an eyelid moves per 0.3 unit at QCIF, and the blur varies with the
                // sub-pixel phase (it biased the lids by 0.03-0.1).
                let texel = if area_sampling {
                    reference.sample_with_cubic_value(u, v)
                } else {
                    reference.sample(u, v)
                };
                let value = texel.value;
                // ∇R = Mᵀ ∇T (M maps the frame's pixel offsets to the reference's).
                let rx = m[0] * texel.gx + m[2] * texel.gy;
                let ry = m[1] * texel.gx + m[3] * texel.gy;
                let r = image.value[i] - (gain * value + offset);
                self.residuals.push(r.abs());
                // ∂(g·R)/∂p = g·(∇R·motion).
                self.mesh.add(
                    t as usize,
                    [ia, ib, ic],
                    [a, b, c],
                    [gain * rx, gain * ry],
                    photometric_columns(value, photometric),
                    r,
                    huber_weight(r, threshold),
                );
            }
        }
    }
}

impl DenseEstimator {
    /// The luma standard deviation of `frame` over the face's box (its projected
    /// vertices, as the last [`conclude_frame`] left them), clipped to the frame.
    fn face_contrast(&self, frame: &Frame) -> f64 {
        let (low, high) = used_bounds(
            self.projection.positions.iter(),
            &self.setup.model.used_vertices,
        );
        let plane = &frame.y;
        let clip = |v: f64, n: usize| v.clamp(0.0, n as f64) as usize;
        let (x0, x1) = (
            clip(low.x.floor(), plane.width),
            clip(high.x.ceil() + 1.0, plane.width),
        );
        let (y0, y1) = (
            clip(low.y.floor(), plane.height),
            clip(high.y.ceil() + 1.0, plane.height),
        );
        let pixels = plane
            .data
            .chunks_exact(plane.width.max(1))
            .take(y1)
            .skip(y0)
            .flat_map(|row| row.get(x0..x1.max(x0)).unwrap_or(&[]))
            .map(|&v| v as f64);
        standard_deviation(pixels)
    }

    /// The luma standard deviation of the reference face's samples on the finest level.
    fn reference_contrast(&self) -> f64 {
        let samples = self.levels.first().map_or(&[][..], |lv| &lv.template[..]);
        standard_deviation(samples.iter().map(|&v| v as f64))
    }

    /// The pixel boxes (x0, y0, x1, y1, inclusive) around the vertices of the units too
    /// fine to be seen at one sample per pixel, into `pixel_boxes`: one box per vertex
    /// with a pixel of margin, overlapping boxes merged, so each eye gets its own box
    /// and the nose between them keeps the cheap rows.
    #[inline(always)]
    fn find_fine_boxes(&mut self, image: &GradientImage) {
        self.pixel_boxes.clear();
        let margin = 1.0;
        // Whole pixels, inside the frame's interior like the other samples.
        let clip = |v: f32, hi: usize| (v.max(1.0) as usize).min(hi.saturating_sub(2));
        for (k, vertices) in self.channel_vertices.iter().enumerate() {
            let motion = self.channel_motions[k];
            if motion >= self.options.fine_unit_motion || motion == 0.0 {
                continue;
            }
            for &v in vertices {
                let [x, y] = self.corners[v];
                if !image.contains(x, y, 1.0) {
                    continue;
                }
                let b = [
                    clip((x - margin).floor(), image.width),
                    clip((y - margin).floor(), image.height),
                    clip((x + margin).ceil(), image.width),
                    clip((y + margin).ceil(), image.height),
                ];
                if b[2] > b[0] && b[3] > b[1] && !self.pixel_boxes.contains(&b) {
                    self.pixel_boxes.push(b);
                }
            }
        }
        merge_touching_boxes(&mut self.pixel_boxes);
    }

    /// Render-and-compare rows over `region` of the finest level, each pixel the mean
    /// of S×S sub-samples (S = `fine_supersample`). A camera pixel integrates its area,
    /// so where an eyelid edge crosses it the pixel is a mix; one sample at its centre
    /// can only say which side the centre is on, which quantises a lid that moves
    /// 2 pixels per unit to half a unit. Every pixel of the region is used (no stride).
    #[inline(always)]
    fn accumulate_supersampled(
        &mut self,
        image: &GradientImage,
        region: [usize; 4],
        threshold: f32,
    ) {
        let n = self.basis.parameter_count();
        let np = n + 2;
        let s = self.options.fine_supersample.max(1);
        let [x0, y0, x1, y1] = region;
        let (bw, bh) = (x1 - x0 + 1, y1 - y0 + 1);
        // Sub-sample (X, Y) of the box sits at image (x0 + (X + ½)/S − ½, ...).
        let scale = s as f64;
        let origin = glam::DVec2::new(x0 as f64, y0 as f64) - 0.5 + 0.5 / scale;
        points_on_grid(&self.points, origin, scale, &mut self.fine_points);
        let faces = &self.setup.model.faces;
        candide::coverage_into(
            &self.fine_points,
            faces,
            bw * s,
            bh * s,
            &mut self.fine_target,
        );
        let lv = &self.levels[0];
        let rows = &self.projection.rows;
        let reference = &lv.reference;
        let (gain, offset) = (self.gain as f32, self.offset as f32);
        let mut jrow = vec![0f32; np];
        let sub_width = bw * s;
        let inverse = 1.0 / (s * s) as f32;
        // Per pixel, the sub-samples' gradients summed per mesh vertex (weighted by the
        // barycentric weights): one product with the vertex Jacobians per vertex instead
        // of one per sub-sample and corner. At most 3 distinct vertices per sub-sample.
        let mut vertex_gradients: Vec<(usize, f32, f32)> = Vec::with_capacity(3 * s * s);
        for y in y0..=y1 {
            for x in x0..=x1 {
                vertex_gradients.clear();
                let mut value = 0.0f32;
                let mut covered = 0;
                for sy in 0..s {
                    for sx in 0..s {
                        let i = ((y - y0) * s + sy) * sub_width + (x - x0) * s + sx;
                        let t = self.fine_target.triangle[i];
                        if t == u32::MAX {
                            continue;
                        }
                        let m = self.inverse_maps[t as usize];
                        let corners = faces[t as usize].map(|v| v as usize);
                        let (b, c) = (self.fine_target.beta[i], self.fine_target.gamma[i]);
                        let weights = [1.0 - b - c, b, c];
                        let [sa, sb, sc] = corners.map(|v| lv.reference_positions[v]);
                        let u = weights[0] * sa[0] + weights[1] * sb[0] + weights[2] * sc[0];
                        let v = weights[0] * sa[1] + weights[1] * sb[1] + weights[2] * sc[1];
                        // Off the reference's interior, as the other rows: not counted.
                        if !reference.contains(u, v, 1.0) {
                            continue;
                        }
                        let texel = reference.sample(u, v);
                        let rx = m[0] * texel.gx + m[2] * texel.gy;
                        let ry = m[1] * texel.gx + m[3] * texel.gy;
                        for (&vertex, &w) in corners.iter().zip(&weights) {
                            match vertex_gradients.iter_mut().find(|e| e.0 == vertex) {
                                Some(e) => {
                                    e.1 += w * rx;
                                    e.2 += w * ry;
                                }
                                None => vertex_gradients.push((vertex, w * rx, w * ry)),
                            }
                        }
                        value += lv.sharpened.value_cubic(u, v);
                        covered += 1;
                    }
                }
                // Only pixels wholly inside the face: the outline is the other rows' job.
                if covered < s * s {
                    continue;
                }
                value *= inverse;
                let r = image.value[y * image.width + x] - (gain * value + offset);
                self.residuals.push(r.abs());
                jrow[..n].iter_mut().for_each(|j| *j = 0.0);
                for &(vertex, gx, gy) in &vertex_gradients {
                    let row = &rows[vertex * 2 * n..(vertex + 1) * 2 * n];
                    let (gx, gy) = (gain * inverse * gx, gain * inverse * gy);
                    for k in 0..n {
                        jrow[k] += gx * row[k] + gy * row[n + k];
                    }
                }
                set_photometric_columns(&mut jrow, n, value, self.options.photometric);
                self.normal.add(&jrow, r, huber_weight(r, threshold));
            }
        }
    }
}

/// Merges pixel boxes (x0, y0, x1, y1, inclusive) until no two overlap or touch, so that
/// no pixel is counted twice. A handful of boxes: quadratic is fine.
fn merge_touching_boxes(boxes: &mut Vec<[usize; 4]>) {
    let touching = |a: &[usize; 4], b: &[usize; 4]| {
        a[0] <= b[2] + 1 && b[0] <= a[2] + 1 && a[1] <= b[3] + 1 && b[1] <= a[3] + 1
    };
    let mut merged = true;
    while merged {
        merged = false;
        'outer: for a in 0..boxes.len() {
            for b in a + 1..boxes.len() {
                if touching(&boxes[a], &boxes[b]) {
                    let other = boxes.swap_remove(b);
                    let keep = &mut boxes[a];
                    *keep = [
                        keep[0].min(other[0]),
                        keep[1].min(other[1]),
                        keep[2].max(other[2]),
                        keep[3].max(other[3]),
                    ];
                    merged = true;
                    break 'outer;
                }
            }
        }
    }
}

/// The reference with a camera pixel's box blur undone to second order:
/// S = R − (σ²/2)∇²R, σ² = 1/12 per axis.
fn sharpen(image: &GradientImage) -> GradientImage {
    let (w, h) = (image.width, image.height);
    let amount = 1.0 / 24.0;
    let v = &image.value;
    let mut out = v.clone();
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let i = y * w + x;
            let lap = v[i - 1] + v[i + 1] + v[i - w] + v[i + w] - 4.0 * v[i];
            out[i] = v[i] - amount * lap;
        }
    }
    GradientImage::without_gradients(w, h, out)
}

/// The photometric columns of a row: ∂r/∂g = −T and ∂r/∂b = −1, or 0 when the gain and
/// offset are not estimated.
#[inline]
fn photometric_columns(template: f32, photometric: bool) -> [f32; 2] {
    if photometric {
        [-template, -1.0]
    } else {
        [0.0, 0.0]
    }
}

#[inline]
fn set_photometric_columns(jrow: &mut [f32], n: usize, template: f32, photometric: bool) {
    let [dg, db] = photometric_columns(template, photometric);
    jrow[n] = dg;
    jrow[n + 1] = db;
}

/// `points` mapped to another pixel grid: position' = (position − origin)·scale.
fn points_on_grid(
    points: &[candide::ImagePoint],
    origin: glam::DVec2,
    scale: f64,
    out: &mut Vec<candide::ImagePoint>,
) {
    out.clear();
    out.extend(points.iter().map(|p| candide::ImagePoint {
        position: (p.position - origin) * scale,
        depth: p.depth,
    }));
}

/// The standard deviation of some values (0 for none).
fn standard_deviation(values: impl Iterator<Item = f64>) -> f64 {
    let (mut n, mut sum, mut squares) = (0usize, 0.0, 0.0);
    for v in values {
        n += 1;
        sum += v;
        squares += v * v;
    }
    if n == 0 {
        return 0.0;
    }
    let mean = sum / n as f64;
    (squares / n as f64 - mean * mean).max(0.0).sqrt()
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
        check_frame_size(self.frame_index, &self.setup.reference, frame)?;
        // The render-and-compare levels read the frame's values only.
        let pyramid = Pyramid::with_gradients_from(
            &frame.y,
            self.levels.len(),
            self.options.synthesis_levels,
        );
        let mut sigma = 10.0f32;
        let coarsest = pyramid.levels.len().min(self.levels.len());
        for level in (0..coarsest).rev() {
            let iterations = if level == 0 {
                self.options.iterations_fine
            } else {
                self.options.iterations_coarse
            };
            // A coarse level only brings the face within the finest level's reach: once
            // its step moves the face by less than `coarse_stop_motion` pixels the finest
            // level does the rest (measured with a cap of 6 and the asked motion: the
            // cost of 3 iterations, the same face PSNR at 300-2000 bit/s).
            // The finest level runs all its iterations: stopping it once a step moved
            // the face by less than half the quantiser's finest step saved 1 % and lost
            // the track at a hard frame of deadline_qcif.
            let stop = if level == 0 {
                0.0
            } else {
                self.options.coarse_stop_motion
            };
            // The sparse steps (render and compare at stride 1 only) never include the
            // last iteration, and one with too few rows hands over to the full ones.
            let mut sparse_allowed =
                level == 0 && level < self.options.synthesis_levels && self.levels[0].stride == 1;
            let mut iteration = 0;
            while iteration < iterations {
                self.sparse_step = sparse_allowed
                    && iteration < self.options.sparse_iterations_fine
                    && iteration + 1 < iterations;
                match self.step(level, &pyramid.levels[level], sigma) {
                    Some((s, motion)) => {
                        sigma = s;
                        if motion < stop {
                            break;
                        }
                        // A sparse step that barely moved the face: its successors
                        // would move it as little, and the last, full step does the rest.
                        if self.sparse_step && motion < self.options.sparse_stop_motion {
                            sparse_allowed = false;
                            iteration = iterations - 1;
                            continue;
                        }
                    }
                    None if self.sparse_step => sparse_allowed = false,
                    None => break,
                }
                iteration += 1;
            }
            self.sparse_step = false;
        }
        let index = self.frame_index;
        self.frame_index += 1;
        let mut analysis = conclude_frame(
            &self.setup,
            &self.basis,
            &mut self.projection,
            &self.state,
            index,
            sigma as f64,
            self.options.loss_residual,
            self.options.min_visible,
        );
        // Measured only where the gain is at its bound (no frame of the shared sequences).
        let at_bound =
            analysis.event.is_none() && self.options.photometric && self.gain <= MIN_GAIN;
        let contrast = if at_bound {
            self.face_contrast(frame) / self.reference_contrast().max(1e-9)
        } else {
            f64::INFINITY
        };
        if contrast < MIN_CONTRAST_SHARE {
            analysis.event = Some(TrackingEvent::NoContrast { contrast });
            // The frame says nothing of the lighting: the next one starts afresh.
            self.gain = 1.0;
            self.offset = 0.0;
        }
        Ok(analysis)
    }

    fn reset(&mut self, state: FaceState) {
        self.state = state;
        self.gain = 1.0;
        self.offset = 0.0;
    }

    fn set_state(&mut self, state: FaceState) {
        self.state = state;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merged_boxes_are_disjoint_and_cover_their_inputs() {
        let inputs = vec![
            [1, 1, 3, 3],
            [4, 1, 6, 3],  // touches the first: merged
            [5, 8, 7, 10], // apart
            [20, 20, 22, 22],
            [21, 21, 25, 23], // overlaps the one before
        ];
        let mut boxes = inputs.clone();
        merge_touching_boxes(&mut boxes);
        assert_eq!(boxes.len(), 3, "{boxes:?}");
        for (a, ba) in boxes.iter().enumerate() {
            for bb in &boxes[a + 1..] {
                let apart = ba[2] + 1 < bb[0]
                    || bb[2] + 1 < ba[0]
                    || ba[3] + 1 < bb[1]
                    || bb[3] + 1 < ba[1];
                assert!(apart, "{ba:?} and {bb:?} touch");
            }
        }
        for i in &inputs {
            assert!(
                boxes
                    .iter()
                    .any(|b| b[0] <= i[0] && b[1] <= i[1] && b[2] >= i[2] && b[3] >= i[3]),
                "{i:?} not covered"
            );
        }
    }

    #[test]
    fn sharpening_leaves_flat_and_linear_images_alone() {
        let (w, h) = (12, 9);
        let ramp: Vec<f32> = (0..w * h)
            .map(|i| (i % w) as f32 * 3.0 + (i / w) as f32)
            .collect();
        let sharp = sharpen(&GradientImage::without_gradients(w, h, ramp.clone()));
        for (a, b) in sharp.value.iter().zip(&ramp) {
            assert!((a - b).abs() < 1e-4);
        }
        // A bright dot gets brighter and its neighbours darker (the blur undone).
        let mut dot = vec![10.0f32; w * h];
        dot[4 * w + 5] = 50.0;
        let sharp = sharpen(&GradientImage::without_gradients(w, h, dot));
        assert!(sharp.value[4 * w + 5] > 50.0);
        assert!(sharp.value[4 * w + 6] < 10.0);
    }
}
