//! The model state of eq. (3), D = [v, u, w]: global motion and scale, shape
//! parameters and animation parameters; its projection into the image and the
//! analytic Jacobians of every projected vertex.

use crate::camera::{Camera, ImagePoint};
use crate::error::{CandideError, Result};
use crate::model::{Model, Unit};
use crate::pose::{rotation_derivatives, Pose};
use crate::units::Auv;
use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// One face's full parameter vector (eq. 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaceState {
    pub pose: Pose,
    /// u: one value per shape unit (fixed per person).
    pub shape: Vec<f64>,
    /// w: one value per animation unit, by list position in the model file.
    pub animation: Vec<f64>,
}

impl FaceState {
    /// Neutral shape and expression at the given pose.
    pub fn neutral(model: &Model, pose: Pose) -> FaceState {
        FaceState {
            pose,
            shape: vec![0.0; model.shape_units.len()],
            animation: vec![0.0; model.animation_units.len()],
        }
    }

    /// The activation of a named AUV (0 if the model lacks it).
    pub fn auv(&self, model: &Model, auv: Auv) -> f64 {
        model
            .auv_position(auv)
            .and_then(|p| self.animation.get(p).copied())
            .unwrap_or(0.0)
    }

    /// Sets a named AUV; returns false if the model has no such unit.
    pub fn set_auv(&mut self, model: &Model, auv: Auv, value: f64) -> bool {
        match model
            .auv_position(auv)
            .and_then(|p| self.animation.get_mut(p))
        {
            Some(slot) => {
                *slot = value;
                true
            }
            None => false,
        }
    }
}

/// The derivatives of one projected vertex (j, i), each column a `DVec2` (∂j, ∂i).
#[derive(Debug, Clone, PartialEq)]
pub struct VertexJacobian {
    /// ∂/∂(θh, θv, θr, th, tv, tr), of the exact Euler rotation.
    pub pose: [DVec2; 6],
    /// ∂/∂m.
    pub scale: DVec2,
    /// ∂/∂w for each requested animation unit.
    pub units: Vec<DVec2>,
}

/// A model with one person's shape applied: the starting point for animation,
/// projection and Jacobians. Shape units are fixed, so this is computed once.
#[derive(Debug, Clone)]
pub struct ShapedFace<'m> {
    pub model: &'m Model,
    /// x̄ + u·S.
    pub shaped: Vec<DVec3>,
}

impl<'m> ShapedFace<'m> {
    pub fn new(model: &'m Model, shape: &[f64]) -> Result<ShapedFace<'m>> {
        Ok(ShapedFace {
            model,
            shaped: model.shaped(shape)?,
        })
    }

    /// Model-space vertices with the animation applied (eq. 1).
    pub fn animated(&self, animation: &[f64], out: &mut Vec<DVec3>) -> Result<()> {
        self.model.animate(&self.shaped, animation, out)
    }

    /// Camera-space vertices: m·R·(x̄ + uS + wA) + T (eq. 2).
    pub fn camera_space(&self, pose: &Pose, animation: &[f64], out: &mut Vec<DVec3>) -> Result<()> {
        self.animated(animation, out)?;
        let r = pose.rotation_matrix();
        for p in out.iter_mut() {
            *p = pose.scale * (r * *p) + pose.translation;
        }
        Ok(())
    }

    /// Every vertex projected into the image.
    pub fn project(
        &self,
        camera: &Camera,
        pose: &Pose,
        animation: &[f64],
        out: &mut Vec<ImagePoint>,
    ) -> Result<()> {
        let mut points = Vec::with_capacity(self.shaped.len());
        self.camera_space(pose, animation, &mut points)?;
        out.clear();
        out.extend(points.iter().map(|&p| camera.project(p)));
        Ok(())
    }

    /// The state's projection (shape must be the one this face was built with).
    pub fn project_state(&self, camera: &Camera, state: &FaceState) -> Result<Vec<ImagePoint>> {
        let mut out = Vec::new();
        self.project(camera, &state.pose, &state.animation, &mut out)?;
        Ok(out)
    }

    /// The image positions alone of the state's projection: a texture's coordinates
    /// for the renderer.
    pub fn project_positions(&self, camera: &Camera, state: &FaceState) -> Result<Vec<DVec2>> {
        Ok(self
            .project_state(camera, state)?
            .iter()
            .map(|p| p.position)
            .collect())
    }

    /// Analytic Jacobian of projected vertex `vertex` with respect to the pose, the scale
    /// and the animation units at list positions `units`.
    pub fn jacobian(
        &self,
        camera: &Camera,
        pose: &Pose,
        animation: &[f64],
        vertex: usize,
        units: &[usize],
    ) -> Result<VertexJacobian> {
        if vertex >= self.shaped.len() {
            return Err(CandideError::Dimension {
                what: "vertex index",
                expected: self.shaped.len(),
                got: vertex,
            });
        }
        if animation.len() != self.model.animation_units.len() {
            return Err(CandideError::Dimension {
                what: "animation parameters",
                expected: self.model.animation_units.len(),
                got: animation.len(),
            });
        }
        // Model-space position of this vertex with its animation (eq. 1).
        let mut p = self.shaped[vertex];
        for (unit, &w) in self.model.animation_units.iter().zip(animation) {
            if w != 0.0 {
                p += unit_displacement(unit, vertex) * w;
            }
        }
        let rotation = pose.rotation_matrix();
        let x = pose.scale * (rotation * p) + pose.translation;
        let [dj, di] = camera.projection_derivative(x);
        let image = |dx: DVec3| DVec2::new(dj.dot(dx), di.dot(dx));
        let dr = rotation_derivatives(pose.rotation);
        let pose_columns = [
            image(pose.scale * (dr[0] * p)),
            image(pose.scale * (dr[1] * p)),
            image(pose.scale * (dr[2] * p)),
            image(DVec3::X),
            image(DVec3::Y),
            image(DVec3::Z),
        ];
        let mut unit_columns = Vec::with_capacity(units.len());
        for &u in units {
            let unit = self
                .model
                .animation_units
                .get(u)
                .ok_or(CandideError::Dimension {
                    what: "animation unit position",
                    expected: self.model.animation_units.len(),
                    got: u,
                })?;
            let delta = unit_displacement(unit, vertex);
            // Eq. (24): the animation vector turns with the head, Δ° = R·Δ.
            unit_columns.push(image(pose.scale * (rotation * delta)));
        }
        Ok(VertexJacobian {
            pose: pose_columns,
            scale: image(rotation * p),
            units: unit_columns,
        })
    }
}

/// The displacement a unit gives one vertex (zero if the unit does not list it).
pub fn unit_displacement(unit: &Unit, vertex: usize) -> DVec3 {
    unit.displacements
        .iter()
        .find(|(v, _)| *v as usize == vertex)
        .map(|&(_, d)| d)
        .unwrap_or(DVec3::ZERO)
}
