//! The paper's estimator (Mihalík & Michalčin 2007), frame to frame:
//!
//! 1. Sobel gradients of frame t+1 at the projected feature vertices.
//! 2. Global motion from the 35 rigid feature vertices: one optical-flow equation per
//!    vertex, I_i·u_i + I_j·u_j = −ΔI_t, with (u_j, u_i) linear in the 6 parameters
//!    (eq. 28-29), solved by least squares (6x6 normal equations); repeated with the
//!    predicted flow (the multiple-iteration scheme for large motion, eq. 18-22), so
//!    that ΔÎ_t = I(p + û, t+1) − I(p, t) and the solved parameters are the total.
//! 3. Each AU alone by eq. (30)-(34): w = −Σ e_k ΔI_k / Σ e_k² over that AU's
//!    vertices, with the animation vectors rotated by the head (eq. 24), iterated.
//!
//! Parameters accumulate into an absolute state, so errors accumulate too: that is the
//! paper's method, kept as the floor the dense estimator is measured against.

use super::image::GradientImage;
use super::jacobian::{ProjectedJacobians, VertexBasis};
use super::{
    check_frame_size, conclude_frame, AnalysisSetup, FrameAnalysis, MotionEstimator,
    DEFAULT_MIN_VISIBLE,
};
use crate::EncoderError;
use candide::linalg::solve_spd;
use candide::{Auv, FaceState, Frame};
use glam::DVec3;

/// The 35 rigid feature vertices (`shared/docs/candide3-format.md` §10: no AUV but the
/// nose wrinkler moves them, which this estimator does not animate).
pub const FEATURE_VERTICES: [usize; 35] = [
    1, 2, 3, 5, 6, 13, 19, 20, 23, 24, 25, 26, 27, 34, 46, 52, 53, 56, 57, 58, 59, 60, 75, 76, 77,
    78, 92, 93, 94, 95, 96, 103, 104, 111, 112,
];

#[derive(Debug, Clone, PartialEq)]
pub struct PaperOptions {
    /// Iterations of the global-motion estimate (the paper: 3).
    pub global_iterations: usize,
    /// Iterations of the AU estimates (the paper: 3; more does not help).
    pub local_iterations: usize,
    /// Residual (grey levels, RMS over feature vertices) above which tracking is lost.
    pub loss_residual: f64,
    /// Below this fraction of vertices inside the frame, the face has left it.
    pub min_visible: f64,
}

impl Default for PaperOptions {
    fn default() -> Self {
        PaperOptions {
            global_iterations: 3,
            local_iterations: 3,
            loss_residual: 40.0,
            min_visible: DEFAULT_MIN_VISIBLE,
        }
    }
}

pub struct PaperEstimator {
    setup: AnalysisSetup,
    options: PaperOptions,
    basis: VertexBasis,
    /// For each estimated unit, the vertices it moves (its feature vertices).
    unit_vertices: Vec<Vec<usize>>,
    state: FaceState,
    previous: Option<GradientImage>,
    frame_index: u64,
    projection: ProjectedJacobians,
}

impl PaperEstimator {
    pub fn new(setup: AnalysisSetup) -> Result<PaperEstimator, EncoderError> {
        PaperEstimator::with_options(setup, PaperOptions::default())
    }

    pub fn with_options(
        setup: AnalysisSetup,
        options: PaperOptions,
    ) -> Result<PaperEstimator, EncoderError> {
        let model = &setup.model;
        let basis = VertexBasis::new(model, &setup.calibration.shape, &setup.units)?;
        let unit_vertices = basis
            .channels
            .iter()
            .map(|c| {
                (0..c.positive_vectors.len())
                    .filter(|&v| {
                        let moved = c.positive_vectors[v] != DVec3::ZERO
                            || c.negative_vectors.get(v).is_some_and(|d| *d != DVec3::ZERO);
                        moved && model.used_vertices[v]
                    })
                    .collect()
            })
            .collect();
        let state = setup.calibration.clone();
        Ok(PaperEstimator {
            setup,
            options,
            basis,
            unit_vertices,
            state,
            previous: None,
            frame_index: 0,
            projection: ProjectedJacobians::default(),
        })
    }

    /// The paper's three AUs (jaw drop, upper lip raiser, brow lowerer).
    pub fn paper_units() -> Vec<Auv> {
        Auv::PAPER.to_vec()
    }

    /// Intensities of frame t at the vertices' positions in frame t.
    fn previous_intensities(&mut self, previous: &GradientImage) -> Vec<f32> {
        self.projection.compute(
            &self.setup.model,
            &self.basis,
            &self.setup.camera,
            &self.state,
            false,
        );
        self.projection
            .positions
            .iter()
            .map(|p| previous.value_at(p.x as f32, p.y as f32))
            .collect()
    }

    /// Eq. (28)-(29) least squares for the 6 global parameters, iterated.
    fn global_motion(&mut self, image: &GradientImage, before: &[f32]) -> f64 {
        let n = self.basis.parameter_count();
        let mut rms = 0.0;
        for _ in 0..self.options.global_iterations {
            self.projection.compute(
                &self.setup.model,
                &self.basis,
                &self.setup.camera,
                &self.state,
                true,
            );
            let mut h = [0.0f64; 36];
            let mut g = [0.0f64; 6];
            let mut sse = 0.0;
            let mut count = 0;
            for &v in &FEATURE_VERTICES {
                let p = self.projection.positions[v];
                let (x, y) = (p.x as f32, p.y as f32);
                if !image.contains(x, y, 1.0) {
                    continue;
                }
                let s = image.sample(x, y);
                // ΔÎ_t of eq. (18) at the predicted position.
                let dt = (s.value - before[v]) as f64;
                let row = &self.projection.rows[v * 2 * n..(v + 1) * 2 * n];
                let mut e = [0.0f64; 6];
                for k in 0..6 {
                    e[k] = (s.gx * row[k] + s.gy * row[n + k]) as f64;
                }
                for a in 0..6 {
                    g[a] += e[a] * dt;
                    for b in 0..6 {
                        h[a * 6 + b] += e[a] * e[b];
                    }
                }
                sse += dt * dt;
                count += 1;
            }
            if count < 6 {
                break;
            }
            rms = (sse / count as f64).sqrt();
            for k in 0..6 {
                h[k * 6 + k] += 1e-6;
            }
            let minus_g: Vec<f64> = g.iter().map(|v| -v).collect();
            let Some(delta) = solve_spd(&h, &minus_g, 6) else {
                break;
            };
            self.state.pose.rotation += DVec3::new(delta[0], delta[1], delta[2]);
            self.state.pose.translation += DVec3::new(delta[3], delta[4], delta[5]);
        }
        rms
    }

    /// Eq. (30)-(34) for each AU in turn, with the global motion known.
    fn local_motion(&mut self, image: &GradientImage, before: &[f32]) {
        let n = self.basis.parameter_count();
        for _ in 0..self.options.local_iterations {
            for (k, vertices) in self.unit_vertices.iter().enumerate() {
                self.projection.compute(
                    &self.setup.model,
                    &self.basis,
                    &self.setup.camera,
                    &self.state,
                    true,
                );
                let mut num = 0.0f64;
                let mut den = 0.0f64;
                for &v in vertices {
                    let p = self.projection.positions[v];
                    let (x, y) = (p.x as f32, p.y as f32);
                    if !image.contains(x, y, 1.0) {
                        continue;
                    }
                    let s = image.sample(x, y);
                    let row = &self.projection.rows[v * 2 * n..(v + 1) * 2 * n];
                    let e = (s.gx * row[6 + k] + s.gy * row[n + 6 + k]) as f64;
                    let dt = (s.value - before[v]) as f64;
                    num += e * dt;
                    den += e * e;
                }
                if den <= 1e-9 {
                    continue;
                }
                // Eq. (34), as a correction of the current (predicted) value.
                let channel = &self.basis.channels[k];
                let value = channel.value(&self.state);
                channel.set(&mut self.state, value - num / den);
            }
        }
    }
}

impl MotionEstimator for PaperEstimator {
    fn analyse(&mut self, frame: &Frame) -> Result<FrameAnalysis, EncoderError> {
        check_frame_size(self.frame_index, &self.setup.reference, frame)?;
        let image = GradientImage::from_plane(&frame.y);
        let index = self.frame_index;
        self.frame_index += 1;
        let mut residual = 0.0;
        if let Some(previous) = self.previous.take() {
            let before = self.previous_intensities(&previous);
            residual = self.global_motion(&image, &before);
            self.local_motion(&image, &before);
        }
        self.previous = Some(image);
        Ok(conclude_frame(
            &self.setup,
            &self.basis,
            &mut self.projection,
            &self.state,
            index,
            residual,
            self.options.loss_residual,
            self.options.min_visible,
        ))
    }

    fn reset(&mut self, state: FaceState) {
        self.state = state;
        self.previous = None;
    }
}
