//! Fitting the model to 2D landmarks: regularised Gauss-Newton (Levenberg-Marquardt)
//! on the reprojection error of chosen vertices, over pose, scale, shape units and
//! optionally animation units. Calibration and the synthetic generator both use it.

use crate::camera::Camera;
use crate::error::{CandideError, Result};
use crate::face::{unit_displacement, FaceState, ShapedFace};
use crate::linalg::solve_spd;
use crate::model::Model;
use crate::pose::{rotation_derivatives, Pose};
use glam::{DVec2, DVec3};

/// One correspondence: model vertex `vertex` should project to `position` (column, row).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Landmark {
    pub vertex: usize,
    pub position: DVec2,
    pub weight: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    /// Estimate the 14 shape units too (else they stay as in the initial state).
    pub fit_shape: bool,
    /// Prior weight on the shape units (pixels of residual per unit of SU).
    pub shape_prior: f64,
    /// Animation units (list positions) to estimate beside pose and shape.
    pub units: Vec<usize>,
    /// Prior weight on those animation units.
    pub unit_prior: f64,
    /// Prior weight on pitch and yaw (pixels per radian), which few 2D points pin down.
    pub rotation_prior: f64,
    pub iterations: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            fit_shape: true,
            shape_prior: 20.0,
            units: Vec::new(),
            unit_prior: 5.0,
            rotation_prior: 2.0,
            iterations: 30,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct FitResult {
    pub state: FaceState,
    /// Root-mean-square reprojection error over the landmarks, in pixels.
    pub rms_px: f64,
}

/// A pose that puts the landmarks' vertices roughly where the landmarks are:
/// no rotation, depth translation 0, scale and (th, tv) from centroid and spread.
pub fn initial_pose(model: &Model, camera: &Camera, landmarks: &[Landmark]) -> Result<Pose> {
    if landmarks.len() < 2 {
        return Err(CandideError::Dimension {
            what: "landmarks for an initial pose",
            expected: 2,
            got: landmarks.len(),
        });
    }
    let n = landmarks.len() as f64;
    let mut model_centre = DVec2::ZERO;
    let mut image_centre = DVec2::ZERO;
    for l in landmarks {
        let v = model
            .vertices
            .get(l.vertex)
            .ok_or(CandideError::Dimension {
                what: "landmark vertex",
                expected: model.vertex_count(),
                got: l.vertex,
            })?;
        model_centre += DVec2::new(v.x, v.y) / n;
        // Normalised image coordinates: (x/z, y/z).
        image_centre += normalised(camera, l.position) / n;
    }
    let mut model_spread = 0.0;
    let mut image_spread = 0.0;
    for l in landmarks {
        let v = model.vertices[l.vertex];
        model_spread += (DVec2::new(v.x, v.y) - model_centre).length();
        image_spread += (normalised(camera, l.position) - image_centre).length();
    }
    if model_spread <= 0.0 || image_spread <= 0.0 {
        return Err(CandideError::Dimension {
            what: "distinct landmarks",
            expected: 2,
            got: 1,
        });
    }
    // At depth d: x/z = (m·x̄ + th)/d.
    let scale = image_spread / model_spread * camera.d;
    Ok(Pose {
        rotation: DVec3::ZERO,
        translation: DVec3::new(
            image_centre.x * camera.d - scale * model_centre.x,
            image_centre.y * camera.d - scale * model_centre.y,
            0.0,
        ),
        scale,
    })
}

fn normalised(camera: &Camera, p: DVec2) -> DVec2 {
    DVec2::new(
        (p.x - camera.j0) / camera.fx,
        -(p.y - camera.i0) / camera.fy,
    )
}

/// Regularised least-squares fit of the state to the landmarks, starting at `initial`.
/// Parameters: θh, θv, θr, th, tv, m (tr stays: it and m are nearly interchangeable),
/// then the shape units if `fit_shape`, then `options.units`.
pub fn fit_landmarks(
    model: &Model,
    camera: &Camera,
    landmarks: &[Landmark],
    initial: &FaceState,
    options: &FitOptions,
) -> Result<FitResult> {
    for l in landmarks {
        if l.vertex >= model.vertex_count() {
            return Err(CandideError::Dimension {
                what: "landmark vertex",
                expected: model.vertex_count(),
                got: l.vertex,
            });
        }
    }
    let shape_count = if options.fit_shape {
        model.shape_units.len()
    } else {
        0
    };
    let n = 6 + shape_count + options.units.len();
    let mut state = initial.clone();
    let mut lambda = 1e-3;
    let mut cost = fit_cost(model, camera, landmarks, &state, options)?;
    for _ in 0..options.iterations {
        let (jtj, jtr) =
            normal_equations(model, camera, landmarks, &state, options, n, shape_count)?;
        let mut improved = false;
        for _ in 0..8 {
            let mut a = jtj.clone();
            for k in 0..n {
                a[k * n + k] += lambda * (1.0 + jtj[k * n + k]);
            }
            let Some(delta) = solve_spd(&a, &jtr, n) else {
                lambda *= 10.0;
                continue;
            };
            let candidate = apply_step(&state, &delta, options, shape_count, model)?;
            let candidate_cost = fit_cost(model, camera, landmarks, &candidate, options)?;
            if candidate_cost < cost {
                state = candidate;
                let gain = cost - candidate_cost;
                cost = candidate_cost;
                lambda = (lambda * 0.3).max(1e-7);
                improved = gain > 1e-10 * cost.max(1e-12);
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let face = ShapedFace::new(model, &state.shape)?;
    let points = face.project_state(camera, &state)?;
    let total_weight: f64 = landmarks.iter().map(|l| l.weight).sum();
    let sse: f64 = landmarks
        .iter()
        .map(|l| l.weight * (points[l.vertex].position - l.position).length_squared())
        .sum();
    let rms_px = if total_weight > 0.0 {
        (sse / total_weight).sqrt()
    } else {
        0.0
    };
    Ok(FitResult { state, rms_px })
}

fn apply_step(
    state: &FaceState,
    delta: &[f64],
    options: &FitOptions,
    shape_count: usize,
    model: &Model,
) -> Result<FaceState> {
    let mut s = state.clone();
    // δ solves (JᵀJ)δ = Jᵀr for r = target − projection, so the step adds δ.
    s.pose.rotation += DVec3::new(delta[0], delta[1], delta[2]);
    s.pose.translation.x += delta[3];
    s.pose.translation.y += delta[4];
    s.pose.scale += delta[5];
    if s.pose.scale <= 0.0 {
        s.pose.scale = state.pose.scale * 0.5;
    }
    for k in 0..shape_count {
        s.shape[k] += delta[6 + k];
    }
    for (k, &u) in options.units.iter().enumerate() {
        let slot = s.animation.get_mut(u).ok_or(CandideError::Dimension {
            what: "animation unit position",
            expected: model.animation_units.len(),
            got: u,
        })?;
        *slot += delta[6 + shape_count + k];
    }
    Ok(s)
}

fn fit_cost(
    model: &Model,
    camera: &Camera,
    landmarks: &[Landmark],
    state: &FaceState,
    options: &FitOptions,
) -> Result<f64> {
    let face = ShapedFace::new(model, &state.shape)?;
    let points = face.project_state(camera, state)?;
    let mut cost: f64 = landmarks
        .iter()
        .map(|l| l.weight * (points[l.vertex].position - l.position).length_squared())
        .sum();
    if options.fit_shape {
        cost += options.shape_prior.powi(2) * state.shape.iter().map(|u| u * u).sum::<f64>();
    }
    for &u in &options.units {
        let w = state.animation.get(u).copied().unwrap_or(0.0);
        cost += options.unit_prior.powi(2) * w * w;
    }
    let r = state.pose.rotation;
    cost += options.rotation_prior.powi(2) * (r.x * r.x + r.y * r.y);
    Ok(cost)
}

fn normal_equations(
    model: &Model,
    camera: &Camera,
    landmarks: &[Landmark],
    state: &FaceState,
    options: &FitOptions,
    n: usize,
    shape_count: usize,
) -> Result<(Vec<f64>, Vec<f64>)> {
    let face = ShapedFace::new(model, &state.shape)?;
    let mut animated = Vec::new();
    face.animated(&state.animation, &mut animated)?;
    let pose = state.pose;
    let rotation = pose.rotation_matrix();
    let dr = rotation_derivatives(pose.rotation);
    let mut jtj = vec![0.0; n * n];
    let mut jtr = vec![0.0; n];
    let mut row = vec![DVec2::ZERO; n];
    for l in landmarks {
        let p = animated[l.vertex];
        let x = pose.scale * (rotation * p) + pose.translation;
        let projected = camera.project(x);
        let [dj, di] = camera.projection_derivative(x);
        let image = |d: DVec3| DVec2::new(dj.dot(d), di.dot(d));
        row[0] = image(pose.scale * (dr[0] * p));
        row[1] = image(pose.scale * (dr[1] * p));
        row[2] = image(pose.scale * (dr[2] * p));
        row[3] = image(DVec3::X);
        row[4] = image(DVec3::Y);
        row[5] = image(rotation * p);
        for k in 0..shape_count {
            let d = unit_displacement(&model.shape_units[k], l.vertex);
            row[6 + k] = image(pose.scale * (rotation * d));
        }
        for (k, &u) in options.units.iter().enumerate() {
            let d = model
                .animation_units
                .get(u)
                .map_or(DVec3::ZERO, |unit| unit_displacement(unit, l.vertex));
            row[6 + shape_count + k] = image(pose.scale * (rotation * d));
        }
        let residual = l.position - projected.position;
        for a in 0..n {
            jtr[a] += l.weight * row[a].dot(residual);
            for b in a..n {
                jtj[a * n + b] += l.weight * row[a].dot(row[b]);
            }
        }
    }
    // Priors: Tikhonov rows pulling towards zero.
    let mut prior = |k: usize, weight: f64, value: f64| {
        jtj[k * n + k] += weight * weight;
        jtr[k] -= weight * weight * value;
    };
    prior(0, options.rotation_prior, pose.rotation.x);
    prior(1, options.rotation_prior, pose.rotation.y);
    for k in 0..shape_count {
        prior(6 + k, options.shape_prior, state.shape[k]);
    }
    for (k, &u) in options.units.iter().enumerate() {
        let w = state.animation.get(u).copied().unwrap_or(0.0);
        prior(6 + shape_count + k, options.unit_prior, w);
    }
    for a in 0..n {
        for b in 0..a {
            jtj[a * n + b] = jtj[b * n + a];
        }
    }
    Ok((jtj, jtr))
}
