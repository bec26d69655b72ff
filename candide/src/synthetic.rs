//! Synthetic sequences with known ground truth: a still portrait with Candide placed
//! on it, animated along a smooth random trajectory of pose and AUs, rendered
//! supersampled and box-filtered down, optionally with sensor noise and a slow change
//! of lighting. The truth is exact: the same model made every pixel.

use crate::camera::Camera;
use crate::error::{CandideError, Result};
use crate::face::{FaceState, ShapedFace};
use crate::frame::{ChromaSiting, Frame};
use crate::model::Model;
use crate::render::Renderer;
use crate::units::{Auv, ANTAGONISTIC_PAIRS};
use glam::DVec2;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SyntheticConfig {
    pub frames: usize,
    pub seed: u64,
    /// Render at this many times the output size, then box-filter down.
    pub supersample: usize,
    /// Largest |rotation| about each axis, degrees.
    pub max_rotation_deg: f64,
    /// Largest |th|, |tv| as a fraction of the frame width (pels at the model's depth).
    pub max_shift: f64,
    /// Largest |tr| as a fraction of the camera distance d.
    pub max_depth_shift: f64,
    /// AUs animated, each swinging over 0..=`max_au`.
    pub units: Vec<Auv>,
    pub max_au: f64,
    /// Frames between trajectory key frames (smaller = faster motion).
    pub keyframe_interval: usize,
    /// Standard deviation of Gaussian sensor noise on Y (U, V get half), in code values.
    pub noise_sigma: f64,
    /// Total change of brightness gain over the clip (0.1 = +10 % at the end, with a
    /// left-to-right gradient of the same size, as if the light moved).
    pub lighting_drift: f64,
}

impl Default for SyntheticConfig {
    fn default() -> Self {
        SyntheticConfig {
            frames: 90,
            seed: 1,
            supersample: 4,
            max_rotation_deg: 20.0,
            max_shift: 0.06,
            max_depth_shift: 0.05,
            units: Auv::TRACKED.to_vec(),
            max_au: 0.8,
            keyframe_interval: 15,
            noise_sigma: 0.0,
            lighting_drift: 0.0,
        }
    }
}

/// SplitMix64: tiny and stable, so a seed gives the same sequence on every platform
/// and with every crate version (fixtures depend on it).
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// Key values for one parameter: key 0 is `start`; the others are uniform in [lo, hi],
/// except that two random keys are forced to the extremes so the whole range is swept.
fn key_values(rng: &mut SplitMix64, count: usize, start: f64, lo: f64, hi: f64) -> Vec<f64> {
    let mut keys = vec![start];
    for _ in 1..count {
        keys.push(lo + (hi - lo) * rng.uniform());
    }
    if count >= 3 {
        let a = 1 + (rng.next_u64() as usize) % (count - 1);
        let mut b = 1 + (rng.next_u64() as usize) % (count - 1);
        if b == a {
            b = 1 + (a % (count - 1));
        }
        keys[a] = hi;
        keys[b] = lo;
    }
    keys
}

/// Catmull-Rom through the keys (uniform spacing `interval`), sampled at `frames`.
fn spline(keys: &[f64], interval: usize, frames: usize) -> Vec<f64> {
    let at = |k: isize| keys[k.clamp(0, keys.len() as isize - 1) as usize];
    (0..frames)
        .map(|f| {
            let t = f as f64 / interval as f64;
            let k = t.floor() as isize;
            let s = t - k as f64;
            let (p0, p1, p2, p3) = (at(k - 1), at(k), at(k + 1), at(k + 2));
            0.5 * (2.0 * p1
                + (-p0 + p2) * s
                + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * s * s
                + (-p0 + 3.0 * p1 - 3.0 * p2 + p3) * s * s * s)
        })
        .collect()
}

/// The per-frame states: frame 0 is `base`; pose and AUs then follow smooth random
/// curves around it (rotations relative to the base pose, AUs absolute, clamped to
/// 0..=max_au).
pub fn trajectory(
    model: &Model,
    camera: &Camera,
    base: &FaceState,
    config: &SyntheticConfig,
) -> Result<Vec<FaceState>> {
    if config.frames == 0 || config.keyframe_interval == 0 {
        return Err(CandideError::Dimension {
            what: "frames and key-frame interval",
            expected: 1,
            got: 0,
        });
    }
    let mut rng = SplitMix64::new(config.seed);
    let key_count = config.frames.div_ceil(config.keyframe_interval) + 2;
    let rot = config.max_rotation_deg.to_radians();
    let width = 2.0 * (camera.j0 + 0.5);
    let shift = config.max_shift * width;
    let depth_shift = config.max_depth_shift * camera.d;
    // (curve, lo, hi) for θh, θv, θr, th, tv, tr; clamped so splines never overshoot.
    let mut curves = Vec::new();
    let starts = [
        base.pose.rotation.to_array(),
        base.pose.translation.to_array(),
    ]
    .concat();
    for (axis, amount) in [rot, rot, rot, shift, shift, depth_shift]
        .into_iter()
        .enumerate()
    {
        let (lo, hi) = (starts[axis] - amount, starts[axis] + amount);
        let keys = key_values(&mut rng, key_count, starts[axis], lo, hi);
        curves.push((
            spline(&keys, config.keyframe_interval, config.frames),
            lo,
            hi,
        ));
    }
    let position = |auv: Auv| {
        model.auv_position(auv).ok_or(CandideError::Dimension {
            what: "animation unit missing from the model",
            expected: auv.number() as usize,
            got: 0,
        })
    };
    let mut unit_curves = Vec::new();
    for &auv in &config.units {
        let is_negative_partner = ANTAGONISTIC_PAIRS
            .iter()
            .any(|&(p, q)| q == auv && config.units.contains(&p));
        if is_negative_partner {
            continue;
        }
        let partner = ANTAGONISTIC_PAIRS
            .iter()
            .find(|&&(p, q)| p == auv && config.units.contains(&q))
            .map(|&(_, q)| q);
        let positive = position(auv)?;
        let start = base.animation[positive];
        // An antagonistic pair is one signed curve: > 0 drives the first unit, < 0 the
        // second, so both sweep 0..max_au but are never active together.
        let lo = if partner.is_some() {
            -config.max_au
        } else {
            0.0
        };
        let curve = spline(
            &key_values(&mut rng, key_count, start, lo, config.max_au),
            config.keyframe_interval,
            config.frames,
        );
        let negative = partner.map(position).transpose()?;
        unit_curves.push((positive, negative, curve));
    }
    let mut states = Vec::with_capacity(config.frames);
    for f in 0..config.frames {
        let mut s = base.clone();
        let value = |k: usize| curves[k].0[f].clamp(curves[k].1, curves[k].2);
        for axis in 0..3 {
            s.pose.rotation[axis] = value(axis);
            s.pose.translation[axis] = value(3 + axis);
        }
        for (positive, negative, curve) in &unit_curves {
            let v = curve[f].clamp(-config.max_au, config.max_au);
            match negative {
                Some(n) => {
                    s.animation[*positive] = v.max(0.0);
                    s.animation[*n] = (-v).max(0.0);
                }
                None => s.animation[*positive] = v.max(0.0),
            }
        }
        states.push(s);
    }
    Ok(states)
}

/// Renders a synthetic sequence. `canvas` is the portrait at `supersample` times the
/// output size; `camera` is the output frame's camera; `base` places Candide on the
/// portrait (its projection is the texture map). Calls `emit` with each frame.
pub fn render_sequence(
    model: &Model,
    camera: &Camera,
    canvas: &Frame,
    base: &FaceState,
    states: &[FaceState],
    config: &SyntheticConfig,
    mut emit: impl FnMut(usize, Frame) -> Result<()>,
) -> Result<()> {
    let ss = config.supersample.max(1);
    let big_camera = camera.scaled(ss as f64);
    let face = ShapedFace::new(model, &base.shape)?;
    let source: Vec<DVec2> = face.project_positions(&big_camera, base)?;
    let mut renderer = Renderer::new(model, canvas.width(), canvas.height(), ChromaSiting::Center);
    // The truth is the mesh alone: the skirt's warp of the surroundings is no model
    // parameter, so the generator leaves it out.
    renderer.set_skirt(false);
    // The analysis models the face as plainly textured (the decoder's closing lids, SPEC
    // §4.10, are not in its model): its accuracy is measured on what it models.
    renderer.set_closing_lids(false);
    let mut big = canvas.clone();
    let mut noise = SplitMix64::new(config.seed ^ 0x005e_ed0f_5e5e);
    let frames = states.len().max(1);
    for (index, state) in states.iter().enumerate() {
        let target = face.project_state(&big_camera, state)?;
        renderer.render(canvas, &source, &target, &mut big, None)?;
        let mut frame = big.downscale(ss);
        let progress = index as f64 / (frames - 1).max(1) as f64;
        apply_lighting_and_noise(&mut frame, progress, config, &mut noise);
        emit(index, frame)?;
    }
    Ok(())
}

fn apply_lighting_and_noise(
    frame: &mut Frame,
    progress: f64,
    config: &SyntheticConfig,
    rng: &mut SplitMix64,
) {
    if config.lighting_drift == 0.0 && config.noise_sigma == 0.0 {
        return;
    }
    let drift = config.lighting_drift * progress;
    let width = frame.y.width.max(2) as f64;
    let sigma = config.noise_sigma;
    let plane = &mut frame.y;
    for y in 0..plane.height {
        for x in 0..plane.width {
            let gain = 1.0 + drift * (0.5 + 0.5 * (x as f64 / (width - 1.0) * 2.0 - 1.0));
            let i = y * plane.width + x;
            let mut v = plane.data[i] as f64 * gain;
            if sigma > 0.0 {
                v += sigma * rng.normal();
            }
            plane.data[i] = v.round().clamp(0.0, 255.0) as u8;
        }
    }
    if sigma > 0.0 {
        for plane in [&mut frame.u, &mut frame.v] {
            for v in plane.data.iter_mut() {
                *v = (*v as f64 + 0.5 * sigma * rng.normal())
                    .round()
                    .clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// One frame of ground truth, in the output frame's camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthFrame {
    pub frame: usize,
    /// (θh, θv, θr) in degrees.
    pub rotation_deg: [f64; 3],
    /// (th, tv, tr) in pels.
    pub translation: [f64; 3],
    /// AU name → activation.
    pub units: std::collections::BTreeMap<String, f64>,
}

/// The ground-truth file of a synthetic sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    pub model_version: String,
    pub model_fingerprint: String,
    pub width: usize,
    pub height: usize,
    pub fps: [u32; 2],
    pub camera: Camera,
    pub config: SyntheticConfig,
    /// The placement on the portrait at frame 0 (full state: pose, shape, animation).
    pub base: FaceState,
    pub frames: Vec<TruthFrame>,
    /// The full per-frame states (pose, shape, all animation units).
    pub states: Vec<FaceState>,
}

impl GroundTruth {
    pub fn new(
        model: &Model,
        camera: &Camera,
        size: (usize, usize),
        fps: [u32; 2],
        config: &SyntheticConfig,
        base: &FaceState,
        states: &[FaceState],
    ) -> GroundTruth {
        let frames = states
            .iter()
            .enumerate()
            .map(|(frame, s)| TruthFrame {
                frame,
                rotation_deg: s.pose.rotation.to_array().map(f64::to_degrees),
                translation: s.pose.translation.to_array(),
                units: config
                    .units
                    .iter()
                    .map(|&a| (a.name().to_string(), s.auv(model, a)))
                    .collect(),
            })
            .collect();
        GroundTruth {
            model_version: model.version.clone(),
            model_fingerprint: format!("{:016x}", model.fingerprint()),
            width: size.0,
            height: size.1,
            fps,
            camera: *camera,
            config: config.clone(),
            base: base.clone(),
            frames,
            states: states.to_vec(),
        }
    }
}
