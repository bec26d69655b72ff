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

use super::image::{GradientImage, Pyramid};
use super::jacobian::{apply_step, ProjectedJacobians, VertexBasis};
use super::{check_frame_size, loss_event, AnalysisSetup, FrameAnalysis, MotionEstimator};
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
    /// Prior weight pulling AUs towards 0 (per unit² and sample).
    pub unit_prior: f64,
    /// Robust residual (grey levels) above which tracking counts as lost.
    pub loss_residual: f64,
    /// Below this fraction of vertices inside the frame, the face has left it.
    pub min_visible: f64,
    /// Estimate a lighting gain and offset beside the geometry.
    pub photometric: bool,
}

impl Default for DenseOptions {
    fn default() -> Self {
        DenseOptions {
            levels: 0,
            iterations_coarse: 6,
            iterations_fine: 4,
            max_samples: 3000,
            huber_k: 1.345,
            unit_prior: 0.5,
            loss_residual: 30.0,
            min_visible: 0.6,
            photometric: true,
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
            let points: Vec<candide::ImagePoint> = projection
                .positions
                .iter()
                .zip(&projection.depths)
                .map(|(&position, &depth)| candide::ImagePoint { position, depth })
                .collect();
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
        })
    }

    /// Number of reference samples per pyramid level, finest first.
    pub fn sample_counts(&self) -> Vec<usize> {
        self.levels.iter().map(|l| l.template.len()).collect()
    }

    /// One Gauss-Newton step at one level; returns the robust residual σ used.
    fn step(&mut self, level: usize, image: &GradientImage, sigma: f32) -> Option<(f32, f64)> {
        let n = self.basis.parameter_count();
        let np = n + 2;
        let lv = &self.levels[level];
        self.projection.compute(
            &self.setup.model,
            &self.basis,
            &lv.camera,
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
        let rows = &self.projection.rows;
        let faces = &self.setup.model.faces;
        let mut hessian = vec![0f32; np * np];
        let mut gradient = vec![0f32; np];
        let mut jrow = vec![0f32; np];
        let (gain, offset) = (self.gain as f32, self.offset as f32);
        let threshold = self.options.huber_k * sigma.max(1.0);
        self.residuals.clear();
        let mut used = 0usize;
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
            let weight = if r.abs() <= threshold {
                1.0
            } else {
                threshold / r.abs()
            };
            let (ra, rb, rc) = (
                &rows[ia * 2 * n..],
                &rows[ib * 2 * n..],
                &rows[ic * 2 * n..],
            );
            for k in 0..n {
                let dj = a * ra[k] + b * rb[k] + c * rc[k];
                let di = a * ra[n + k] + b * rb[n + k] + c * rc[n + k];
                jrow[k] = sample.gx * dj + sample.gy * di;
            }
            if self.options.photometric {
                jrow[n] = -t;
                jrow[n + 1] = -1.0;
            } else {
                jrow[n] = 0.0;
                jrow[n + 1] = 0.0;
            }
            for p in 0..np {
                let wp = weight * jrow[p];
                gradient[p] += wp * r;
                let row = &mut hessian[p * np..(p + 1) * np];
                for q in p..np {
                    row[q] += wp * jrow[q];
                }
            }
            used += 1;
        }
        if used < np * 4 {
            return None;
        }
        let mut h: Vec<f64> = vec![0.0; np * np];
        for p in 0..np {
            for q in p..np {
                h[p * np + q] = hessian[p * np + q] as f64;
                h[q * np + p] = hessian[p * np + q] as f64;
            }
        }
        let mut g: Vec<f64> = gradient.iter().map(|&v| v as f64).collect();
        // Priors, scaled by the data term so they mean the same at every level.
        let data_scale = used as f64;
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
        self.projection.compute(
            &self.setup.model,
            &self.basis,
            &self.setup.camera,
            &self.state,
            false,
        );
        let residual = sigma as f64;
        let event = loss_event(
            &self.projection,
            &self.setup.model,
            (frame.width(), frame.height()),
            residual,
            self.options.loss_residual,
            self.options.min_visible,
        );
        Ok(FrameAnalysis {
            frame: index,
            state: self.state.clone(),
            residual,
            event,
        })
    }

    fn reset(&mut self, state: FaceState) {
        self.state = state;
        self.gain = 1.0;
        self.offset = 0.0;
    }
}
