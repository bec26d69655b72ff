//! Projection of every vertex and its Jacobian with respect to the 6 pose parameters
//! and the estimated AUs, all at once (the per-iteration work of both estimators).
//! Same formulas as `candide::ShapedFace::jacobian` (tested against finite
//! differences there), specialised: dense AU tables, no allocation per call.

use candide::rotation_derivatives;
use candide::{Camera, FaceState, Model};
use glam::{DVec2, DVec3};

/// One estimated parameter: an AU, or a pair of antagonistic AUs that cannot both be
/// active (eyes closed / upper lid raiser move the same lid in opposite directions,
/// so their vectors are nearly collinear and only their difference is observable).
/// A pair is one signed value s: positive unit = max(s, 0), negative unit = max(−s, 0).
#[derive(Debug, Clone)]
pub struct Channel {
    pub positive: usize,
    pub negative: Option<usize>,
    pub positive_vectors: Vec<DVec3>,
    pub negative_vectors: Vec<DVec3>,
    pub bounds: (f64, f64),
}

impl Channel {
    pub fn value(&self, state: &FaceState) -> f64 {
        let p = state.animation.get(self.positive).copied().unwrap_or(0.0);
        let n = self
            .negative
            .and_then(|u| state.animation.get(u).copied())
            .unwrap_or(0.0);
        p - n
    }

    /// Sets the channel (clamped to its bounds).
    pub fn set(&self, state: &mut FaceState, value: f64) {
        let v = value.clamp(self.bounds.0, self.bounds.1);
        match self.negative {
            Some(neg) => {
                if let Some(slot) = state.animation.get_mut(self.positive) {
                    *slot = v.max(0.0);
                }
                if let Some(slot) = state.animation.get_mut(neg) {
                    *slot = (-v).max(0.0);
                }
            }
            None => {
                if let Some(slot) = state.animation.get_mut(self.positive) {
                    *slot = v;
                }
            }
        }
    }

    /// ∂(vertex displacement)/∂(channel value) at the current value.
    fn vectors(&self, value: f64) -> (&[DVec3], f64) {
        if self.negative.is_some() && value < 0.0 {
            (&self.negative_vectors, -1.0)
        } else {
            (&self.positive_vectors, 1.0)
        }
    }
}

/// Antagonistic AU pairs estimated as one signed channel: (positive, negative).
pub use candide::ANTAGONISTIC_PAIRS as ANTAGONISTS;

/// Dense per-vertex displacements of the estimated channels.
#[derive(Debug, Clone)]
pub struct VertexBasis {
    pub shaped: Vec<DVec3>,
    pub channels: Vec<Channel>,
    /// Per vertex, the channels that can move it (either sign), as
    /// `moving[moving_start[v]..moving_start[v + 1]]`: most vertices move with 1-3 of
    /// the channels, and the others' Jacobian columns are zero.
    moving: Vec<u16>,
    moving_start: Vec<u32>,
}

impl VertexBasis {
    pub fn new(
        model: &Model,
        shape: &[f64],
        units: &[candide::Auv],
    ) -> Result<VertexBasis, crate::EncoderError> {
        let shaped = model.shaped(shape)?;
        let n = shaped.len();
        let dense = |position: usize| {
            let mut vectors = vec![DVec3::ZERO; n];
            if let Some(unit) = model.animation_units.get(position) {
                for &(v, d) in &unit.displacements {
                    vectors[v as usize] += d;
                }
            }
            vectors
        };
        let position = |a: candide::Auv| {
            model
                .auv_position(a)
                .ok_or(crate::EncoderError::MissingUnit(a.name()))
        };
        let mut channels = Vec::new();
        for &auv in units {
            if ANTAGONISTS
                .iter()
                .any(|&(p, q)| q == auv && units.contains(&p))
            {
                continue; // folded into its positive partner's channel
            }
            let partner = ANTAGONISTS
                .iter()
                .find(|&&(p, q)| p == auv && units.contains(&q))
                .map(|&(_, q)| q);
            let positive = position(auv)?;
            let (lo, hi) = super::au_bounds(auv);
            let (negative, negative_vectors, bounds) = match partner {
                Some(q) => {
                    let neg = position(q)?;
                    (Some(neg), dense(neg), (-super::au_bounds(q).1, hi))
                }
                None => (None, Vec::new(), (lo, hi)),
            };
            channels.push(Channel {
                positive,
                negative,
                positive_vectors: dense(positive),
                negative_vectors,
                bounds,
            });
        }
        // The column patterns index parameters as u16.
        if channels.len() + 6 > u16::MAX as usize {
            return Err(crate::EncoderError::Settings(format!(
                "{} animation units: at most {} can be estimated",
                channels.len(),
                u16::MAX as usize - 6
            )));
        }
        let mut moving = Vec::new();
        let mut moving_start = vec![0u32];
        for v in 0..n {
            for (k, channel) in channels.iter().enumerate() {
                let moves = |vectors: &[DVec3]| vectors.get(v).is_some_and(|d| *d != DVec3::ZERO);
                if moves(&channel.positive_vectors) || moves(&channel.negative_vectors) {
                    moving.push(k as u16);
                }
            }
            moving_start.push(moving.len() as u32);
        }
        Ok(VertexBasis {
            shaped,
            channels,
            moving,
            moving_start,
        })
    }

    /// The channels that can move vertex `v` (none for a vertex out of range).
    #[inline(always)]
    pub fn channels_moving(&self, v: usize) -> &[u16] {
        match (self.moving_start.get(v), self.moving_start.get(v + 1)) {
            (Some(&a), Some(&b)) => self.moving.get(a as usize..b as usize).unwrap_or(&[]),
            _ => &[],
        }
    }

    /// The parameter columns (pose, then 6 + channel) that can be non-zero in vertex
    /// `v`'s Jacobian rows (ascending).
    pub fn columns_moving(&self, v: usize) -> Vec<u16> {
        (0..6)
            .chain(self.channels_moving(v).iter().map(|&k| 6 + k))
            .collect()
    }

    /// Number of parameters: 6 pose + the estimated channels.
    pub fn parameter_count(&self) -> usize {
        6 + self.channels.len()
    }

    /// Model-space vertices with all animation of `state` applied.
    fn animated(&self, model: &Model, state: &FaceState, out: &mut Vec<DVec3>) {
        out.clear();
        out.extend_from_slice(&self.shaped);
        for (unit, &w) in model.animation_units.iter().zip(&state.animation) {
            if w == 0.0 {
                continue;
            }
            for &(v, d) in &unit.displacements {
                out[v as usize] += d * w;
            }
        }
    }
}

/// Projected vertices and their Jacobians for one state.
#[derive(Debug, Clone, Default)]
pub struct ProjectedJacobians {
    pub positions: Vec<DVec2>,
    pub depths: Vec<f64>,
    /// Per vertex, `2 * n` values: the ∂j row then the ∂i row, over the n parameters.
    pub rows: Vec<f32>,
    pub parameter_count: usize,
    scratch: Vec<DVec3>,
}

impl ProjectedJacobians {
    /// Fills positions and Jacobians for every vertex (`with_jacobian` false: positions only).
    #[inline(always)]
    pub fn compute(
        &mut self,
        model: &Model,
        basis: &VertexBasis,
        camera: &Camera,
        state: &FaceState,
        with_jacobian: bool,
    ) {
        let n = basis.parameter_count();
        self.parameter_count = n;
        let mut animated = std::mem::take(&mut self.scratch);
        basis.animated(model, state, &mut animated);
        let pose = state.pose;
        let rotation = pose.rotation_matrix();
        let dr = rotation_derivatives(pose.rotation);
        let count = animated.len();
        // Each channel's vectors at its current value's sign (once, not per vertex).
        let channel_vectors: Vec<(&[DVec3], f64)> = basis
            .channels
            .iter()
            .map(|channel| channel.vectors(channel.value(state)))
            .collect();
        self.positions.clear();
        self.depths.clear();
        self.rows.clear();
        if with_jacobian {
            self.rows.resize(count * 2 * n, 0.0);
        }
        for (v, &p) in animated.iter().enumerate() {
            let rp = rotation * p;
            let x = pose.scale * rp + pose.translation;
            let projected = camera.project(x);
            self.positions.push(projected.position);
            self.depths.push(projected.depth);
            if !with_jacobian {
                continue;
            }
            let [dj, di] = camera.projection_derivative(x);
            let row = &mut self.rows[v * 2 * n..(v + 1) * 2 * n];
            let mut put = |k: usize, d: DVec3| {
                row[k] = dj.dot(d) as f32;
                row[n + k] = di.dot(d) as f32;
            };
            put(0, pose.scale * (dr[0] * p));
            put(1, pose.scale * (dr[1] * p));
            put(2, pose.scale * (dr[2] * p));
            put(3, DVec3::X);
            put(4, DVec3::Y);
            put(5, DVec3::Z);
            // A unit that does not move this vertex keeps its zero columns.
            for &k in basis.channels_moving(v) {
                let k = k as usize;
                let Some(&(vectors, sign)) = channel_vectors.get(k) else {
                    continue;
                };
                // (The other sign's unit may be the one that moves it.)
                let Some(&d) = vectors.get(v).filter(|d| **d != DVec3::ZERO) else {
                    continue;
                };
                // Eq. (24): the animation vector turns with the head.
                put(6 + k, sign * pose.scale * (rotation * d));
            }
        }
        self.scratch = animated;
    }
}

impl ProjectedJacobians {
    /// The projected vertices as image points (position and depth), for rasterising.
    pub fn image_points_into(&self, out: &mut Vec<candide::ImagePoint>) {
        out.clear();
        out.extend(
            self.positions
                .iter()
                .zip(&self.depths)
                .map(|(&position, &depth)| candide::ImagePoint { position, depth }),
        );
    }
}

/// Adds a parameter step to a state: pose (6) then the channels (clamped).
/// Each channel's entry of `step` becomes the change it got: a channel clamped at its
/// bound moves less than asked.
pub fn apply_step(state: &mut FaceState, basis: &VertexBasis, step: &mut [f64]) {
    state.pose.rotation += DVec3::new(step[0], step[1], step[2]);
    state.pose.translation += DVec3::new(step[3], step[4], step[5]);
    for (k, channel) in basis.channels.iter().enumerate() {
        if let Some(d) = step.get_mut(6 + k) {
            let v = channel.value(state);
            channel.set(state, v + *d);
            *d = channel.value(state) - v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candide::{Auv, Pose};

    /// A step reports what each channel got: nothing past a bound, the rest as asked.
    #[test]
    fn a_step_reports_the_change_each_channel_got() {
        let model = Model::candide3();
        let pose = Pose {
            rotation: DVec3::ZERO,
            translation: DVec3::ZERO,
            scale: 45.0,
        };
        let mut state = FaceState::neutral(&model, pose);
        let basis = VertexBasis::new(&model, &state.shape, &Auv::TRACKED).unwrap();
        let channels = basis.channels.len();
        let (low, high) = basis.channels[0].bounds;
        basis.channels[0].set(&mut state, high);
        basis.channels[1].set(&mut state, 0.0);
        let mut step = vec![0.0; 6 + channels];
        step[0] = 0.01;
        step[6] = 0.5;
        step[7] = 0.25;
        apply_step(&mut state, &basis, &mut step);
        assert_eq!(step[0], 0.01);
        assert_eq!(step[6], 0.0, "pushed past its bound");
        assert_eq!(step[7], 0.25);
        let mut back = vec![0.0; 6 + channels];
        back[6] = -2.0 * (high - low);
        apply_step(&mut state, &basis, &mut back);
        assert_eq!(back[6], low - high, "only as far as the other bound");
        assert_eq!(basis.channels[0].value(&state), low);
    }

    /// Every unit that moves a vertex (by finite differences of the projection) is in
    /// its pattern, and the Jacobian's column agrees, with the paired eyelid channel on
    /// either side of zero (its two units move different vertices).
    #[test]
    fn the_column_patterns_hold_every_unit_that_moves_a_vertex() {
        let model = Model::candide3();
        let units = Auv::TRACKED.to_vec();
        let pose = Pose {
            rotation: DVec3::new(0.1, -0.2, 0.05),
            translation: DVec3::new(0.0, 5.0, 0.0),
            scale: 45.0,
        };
        let camera = Camera::for_frame(176, 144, 1.0);
        let mut moved = 0;
        for lid in [0.4, -0.4] {
            let mut state = FaceState::neutral(&model, pose);
            let basis = VertexBasis::new(&model, &state.shape, &units).unwrap();
            for (k, channel) in basis.channels.iter().enumerate() {
                channel.set(&mut state, if k % 2 == 0 { 0.3 } else { 0.1 });
            }
            let lids = basis
                .channels
                .iter()
                .find(|c| c.negative.is_some())
                .expect("the eyelid pair is one channel");
            lids.set(&mut state, lid);
            let mut projection = ProjectedJacobians::default();
            projection.compute(&model, &basis, &camera, &state, true);
            let n = basis.parameter_count();
            let eps = 1e-4;
            for (k, channel) in basis.channels.iter().enumerate() {
                let mut moved_state = state.clone();
                channel.set(&mut moved_state, channel.value(&state) + eps);
                let mut after = ProjectedJacobians::default();
                after.compute(&model, &basis, &camera, &moved_state, false);
                for (v, (a, b)) in projection
                    .positions
                    .iter()
                    .zip(&after.positions)
                    .enumerate()
                {
                    let numeric = (*b - *a) / eps;
                    let row = &projection.rows[v * 2 * n..(v + 1) * 2 * n];
                    let analytic = DVec2::new(row[6 + k] as f64, row[n + 6 + k] as f64);
                    assert!(
                        (numeric - analytic).length() < 1e-2 * (1.0 + numeric.length()),
                        "vertex {v} unit {k}: {numeric} against {analytic}"
                    );
                    if numeric.length() > 1e-6 {
                        moved += 1;
                        assert!(
                            basis.columns_moving(v).contains(&(6 + k as u16)),
                            "vertex {v} moves with unit {k} outside its pattern"
                        );
                    }
                }
            }
        }
        assert!(moved > 100, "{moved} vertex motions checked");
    }
}
