//! Plausible states (SPEC §5.5): the bounds on pose, size, position and AU values within
//! which a rendered Candide is still a face. The decoder clamps every frame into them
//! before drawing, whatever the stream asks for; the encoder treats an analysis result
//! outside them as a lost face. Their one home.

use candide::{Auv, Camera};
use facecodec_protocol::POSE_COUNT;

/// Largest |θh| (nodding, about the horizontal axis), radians: 40°.
pub const MAX_THETA_H: f64 = 40.0 * std::f64::consts::PI / 180.0;
/// Largest |θv| (turning, about the vertical axis), radians: 50°. Past it the frontal
/// texture shows little but its own side.
pub const MAX_THETA_V: f64 = 50.0 * std::f64::consts::PI / 180.0;
/// Largest |θr| (in-plane roll), radians: 45°.
pub const MAX_THETA_R: f64 = 45.0 * std::f64::consts::PI / 180.0;
/// The face's projected size relative to the base state's lies within
/// [1 / MAX_SIZE_CHANGE, MAX_SIZE_CHANGE].
pub const MAX_SIZE_CHANGE: f64 = 2.0;

/// The interval of each parameter (SPEC §4.1 order) that a plausible state keeps, for a
/// stream's camera, frame size, base state and AU set. th and tv keep the model's origin
/// (between the eyes and the mouth) inside the frame at the depth `tr`.
#[derive(Debug, Clone, PartialEq)]
pub struct Plausibility {
    camera: Camera,
    width: f64,
    height: f64,
    /// tr's interval (pels along the optical axis; the camera sits at d).
    depth: (f64, f64),
    units: Vec<(f64, f64)>,
}

impl Plausibility {
    pub fn new(camera: &Camera, width: usize, height: usize, base: &[f32], units: &[Auv]) -> Self {
        let base_depth = base.get(5).map_or(0.0, |&v| v as f64);
        // Distance from the camera at the base state; a base behind the camera
        // (impossible from a fit) is taken as the model distance.
        let distance = (camera.d - base_depth).max(camera.d * 0.1);
        let depth = (
            camera.d - distance * MAX_SIZE_CHANGE,
            camera.d - distance / MAX_SIZE_CHANGE,
        );
        Plausibility {
            camera: *camera,
            width: width as f64,
            height: height as f64,
            depth,
            units: units.iter().map(|&u| u.plausible_range()).collect(),
        }
    }

    /// Whether every value is finite and inside its bound.
    pub fn contains(&self, values: &[f32]) -> bool {
        self.first_outside(values).is_none()
    }

    /// The first value that is not finite or outside its bound.
    pub fn first_outside(&self, values: &[f32]) -> Option<usize> {
        (0..values.len()).find(|&k| self.is_outside(values, k, 0.0))
    }

    /// Whether some value is not finite or further outside its bound than a coded
    /// value lands by coarse quantisation near a bound (angles 9°, AUs 2.0, position and
    /// distance 30 %; an AU step reaches 0.7 at q = 30): what the decoder reports as a
    /// stream asking for an implausible face. It still clamps the small overshoots.
    pub fn clearly_outside(&self, values: &[f32]) -> bool {
        self.outside(values, 0.3) > 0
    }

    /// Clamps `values` into the bounds (a value that is not finite takes `fallback`'s,
    /// clamped in turn). Returns how many values changed. Bit-exact on both ends: the
    /// same f64 operations on the same f32 inputs.
    pub fn clamp(&self, values: &mut [f32], fallback: &[f32]) -> usize {
        let mut changed = 0;
        for (k, v) in values.iter_mut().enumerate() {
            if !v.is_finite() {
                *v = fallback
                    .get(k)
                    .copied()
                    .filter(|f| f.is_finite())
                    .unwrap_or(0.0);
                changed += 1;
            }
        }
        let depth = values.get(5).map_or(0.0, |&v| v as f64);
        for (k, v) in values.iter_mut().enumerate() {
            let Some((lo, hi)) = self.interval(k, depth, 0.0) else {
                continue;
            };
            // Compared in f32, the values' own precision, so a clamped value is inside.
            let (lo, hi) = (lo as f32, hi as f32);
            if *v < lo || *v > hi {
                *v = v.clamp(lo, hi);
                changed += 1;
            }
        }
        changed
    }

    /// Clamps only the AU values (finite ones) into their bounds: what an encoder does
    /// before coding an analysis result (a brow lowered too far is drawn at the bound,
    /// the face is not lost).
    pub fn clamp_units(&self, values: &mut [f32]) {
        for (v, &(lo, hi)) in values.iter_mut().skip(POSE_COUNT).zip(&self.units) {
            if v.is_finite() {
                *v = v.clamp(lo as f32, hi as f32);
            }
        }
    }

    /// How many values are not finite or outside their bounds widened by `slack`.
    fn outside(&self, values: &[f32], slack: f64) -> usize {
        (0..values.len())
            .filter(|&k| self.is_outside(values, k, slack))
            .count()
    }

    /// Whether value `k` is not finite or outside its bound widened by `slack`.
    fn is_outside(&self, values: &[f32], k: usize, slack: f64) -> bool {
        let depth = values.get(5).map_or(0.0, |&v| v as f64);
        let v = values[k];
        match self.interval(k, depth, slack) {
            _ if !v.is_finite() => true,
            Some((lo, hi)) => v < lo as f32 || v > hi as f32,
            None => false,
        }
    }

    /// Parameter `k`'s interval at the distance tr = `depth` (clamped first: th and tv
    /// are bounded at the clamped depth), widened by `slack` (a fraction: 0.3 widens
    /// the angles by 0.15 rad, the AUs by 2.0, the rest by 30 %).
    fn interval(&self, k: usize, depth: f64, slack: f64) -> Option<(f64, f64)> {
        let widen = |(lo, hi): (f64, f64), by: f64| (lo - by, hi + by);
        let depth = if depth.is_finite() { depth } else { 0.0 };
        let depth = depth.clamp(self.depth.0, self.depth.1);
        let z = self.camera.d - depth;
        let half_w = self.width / 2.0 * z / self.camera.fx.max(1e-9) * (1.0 + slack);
        let half_h = self.height / 2.0 * z / self.camera.fy.abs().max(1e-9) * (1.0 + slack);
        let angle = slack * 0.5;
        Some(match k {
            0 => widen((-MAX_THETA_H, MAX_THETA_H), angle),
            1 => widen((-MAX_THETA_V, MAX_THETA_V), angle),
            2 => widen((-MAX_THETA_R, MAX_THETA_R), angle),
            3 => (-half_w, half_w),
            4 => (-half_h, half_h),
            5 => {
                let (near, far) = (self.camera.d - self.depth.1, self.camera.d - self.depth.0);
                (
                    self.camera.d - far * (1.0 + slack),
                    self.camera.d - near / (1.0 + slack),
                )
            }
            // AUs are coded coarsely, and the eyelid pair's predicted values overshoot by
            // 1.6 on deadline at 1000 bit/s: 2.0 per 0.3 of slack.
            _ => widen(*self.units.get(k - POSE_COUNT)?, slack / 0.15),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parameters::state_from_parameters;
    use candide::{Model, ShapedFace};

    fn setup() -> (Model, Camera, Vec<Auv>, Vec<f32>) {
        let model = Model::candide3();
        let camera = Camera::for_frame(176, 144, 1.0);
        let units = Auv::TRACKED.to_vec();
        let base = vec![0.0f32; POSE_COUNT + units.len()];
        (model, camera, units, base)
    }

    #[test]
    fn clamps_absurd_values_and_keeps_plausible_ones() {
        let (_, camera, units, base) = setup();
        let p = Plausibility::new(&camera, 176, 144, &base, &units);
        let mut fine = base.clone();
        fine[1] = 0.3;
        fine[5] = 20.0;
        fine[6] = 0.5;
        assert!(p.contains(&fine));
        let mut absurd = fine.clone();
        absurd[0] = 1e6;
        absurd[3] = -5e5;
        absurd[5] = 1e6;
        absurd[7] = f32::NAN;
        absurd[8] = -3.0;
        assert!(!p.contains(&absurd));
        assert_eq!(p.clamp(&mut absurd, &base), 5);
        assert!(p.contains(&absurd));
        assert!((absurd[0] as f64 - MAX_THETA_H).abs() < 1e-6);
        assert_eq!(absurd[7], 0.0);
        // The nearest size: twice the base's.
        let z = camera.d - absurd[5] as f64;
        assert!((camera.d / z - MAX_SIZE_CHANGE).abs() < 1e-4);
    }

    /// Corners of the bounds: no triangle of the neutral frontal face is folded over (its
    /// winding reversed) while the pose is frontal, whatever the AU values within their
    /// bounds, except the eyelids' (Candide closes an eye by folding its lid down); and
    /// an absurd request clamped keeps the face's centre in the frame.
    #[test]
    fn states_within_the_bounds_draw_an_unfolded_face() {
        let (model, camera, units, base) = setup();
        let p = Plausibility::new(&camera, 176, 144, &base, &units);
        let shape = vec![0.0; model.shape_units.len()];
        let face = ShapedFace::new(&model, &shape).unwrap();
        let winding = |values: &[f32]| -> Vec<f64> {
            let state = state_from_parameters(&model, values, &units, &shape, 60.0);
            let points = face.project_state(&camera, &state).unwrap();
            model
                .faces
                .iter()
                .map(|t| {
                    let [a, b, c] = t.map(|i| points[i as usize].position);
                    (b - a).perp_dot(c - a)
                })
                .collect()
        };
        let lids: Vec<u16> = [Auv::EyesClosed, Auv::UpperLidRaiser]
            .iter()
            .filter_map(|&u| model.auv_position(u))
            .flat_map(|k| model.animation_units[k].displacements.iter().map(|d| d.0))
            .collect();
        let eye: Vec<bool> = model
            .faces
            .iter()
            .map(|t| t.iter().any(|v| lids.contains(v)))
            .collect();
        let neutral: Vec<f64> = winding(&base)
            .iter()
            .zip(&eye)
            .map(|(&w, &e)| if e { 0.0 } else { w })
            .collect();
        let face_area: f64 = neutral.iter().map(|w| w.abs()).sum();
        let mut worst = 0.0f64;
        // Every combination of the AU bounds' ends (2^8), frontal.
        for corner in 0..1u32 << units.len() {
            let mut v = base.clone();
            for (k, &u) in units.iter().enumerate() {
                let (lo, hi) = u.plausible_range();
                v[POSE_COUNT + k] = if corner >> k & 1 == 1 { hi } else { lo } as f32;
            }
            assert!(p.contains(&v));
            let w = winding(&v);
            let folded: f64 = (0..w.len())
                .filter(|&i| neutral[i] != 0.0 && neutral[i].signum() != w[i].signum())
                .map(|i| w[i].abs())
                .sum();
            worst = worst.max(folded / face_area);
        }
        assert!(
            worst < 0.005,
            "{:.2} % of the face's area folds over",
            worst * 100.0
        );
        // An absurd request clamped: the projected origin is inside the frame.
        let mut v = base.clone();
        v[3] = 1e6;
        v[4] = -1e6;
        v[5] = -1e6;
        p.clamp(&mut v, &base);
        let z = camera.d - v[5] as f64;
        let j = camera.j0 + camera.fx * v[3] as f64 / z;
        let i = camera.i0 - camera.fy * v[4] as f64 / z;
        assert!(
            (-1.0..=177.0).contains(&j) && (-1.0..=145.0).contains(&i),
            "{j} {i}"
        );
    }
}
