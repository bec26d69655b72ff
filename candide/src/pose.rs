//! Global motion of the model: rotation, translation and scale (eq. 2-3).
//!
//! Axes are the model's: h = x to the viewer's right (the subject's left), v = y up,
//! r = z towards the viewer. Angles are in radians: θh about h (pitch, nodding),
//! θv about v (yaw, turning), θr about r (roll, tilting). Each is a right-handed
//! rotation, and the matrix is exact (not the small-angle form):
//!
//! ```text
//! R = Rr(θr) · Rv(θv) · Rh(θh)    (θh is applied first, θr last)
//! ```
//!
//! To first order R ≈ 1 + [Θ]×, which is eq. (23)-(27) of the paper.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// Global motion and scale: x = m·R·x̄' + T (eq. 2), with x̄' the shaped, animated model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// (θh, θv, θr) in radians.
    pub rotation: DVec3,
    /// (th, tv, tr) in pels (the camera's units), added after rotation and scale.
    pub translation: DVec3,
    /// m: pels per model unit.
    pub scale: f64,
}

impl Default for Pose {
    fn default() -> Self {
        Pose {
            rotation: DVec3::ZERO,
            translation: DVec3::ZERO,
            scale: 1.0,
        }
    }
}

/// The six global-motion parameters in the paper's order (eq. 28-29).
pub const POSE_PARAMETERS: [&str; 6] = ["theta_h", "theta_v", "theta_r", "t_h", "t_v", "t_r"];

impl Pose {
    /// R = Rr(θr)·Rv(θv)·Rh(θh).
    pub fn rotation_matrix(&self) -> DMat3 {
        rotation_matrix(self.rotation)
    }

    /// Model point (shaped and animated) to camera space: m·R·p + T.
    pub fn transform(&self, p: DVec3) -> DVec3 {
        self.scale * (self.rotation_matrix() * p) + self.translation
    }

    /// The six parameters as an array (θh, θv, θr, th, tv, tr).
    pub fn to_array(&self) -> [f64; 6] {
        let (r, t) = (self.rotation, self.translation);
        [r.x, r.y, r.z, t.x, t.y, t.z]
    }

    /// Pose from the six parameters and a scale.
    pub fn from_array(p: [f64; 6], scale: f64) -> Pose {
        Pose {
            rotation: DVec3::new(p[0], p[1], p[2]),
            translation: DVec3::new(p[3], p[4], p[5]),
            scale,
        }
    }
}

/// R = Rr(θr)·Rv(θv)·Rh(θh) for θ = (θh, θv, θr).
pub fn rotation_matrix(theta: DVec3) -> DMat3 {
    DMat3::from_rotation_z(theta.z)
        * DMat3::from_rotation_y(theta.y)
        * DMat3::from_rotation_x(theta.x)
}

/// ∂R/∂θh, ∂R/∂θv, ∂R/∂θr of the exact rotation (for the analytic Jacobians).
pub fn rotation_derivatives(theta: DVec3) -> [DMat3; 3] {
    let rx = DMat3::from_rotation_x(theta.x);
    let ry = DMat3::from_rotation_y(theta.y);
    let rz = DMat3::from_rotation_z(theta.z);
    // d/dθ of a rotation about axis a is [a]× times that rotation.
    let skew = |a: DVec3| {
        DMat3::from_cols(
            DVec3::new(0.0, a.z, -a.y),
            DVec3::new(-a.z, 0.0, a.x),
            DVec3::new(a.y, -a.x, 0.0),
        )
    };
    [
        rz * ry * (skew(DVec3::X) * rx),
        rz * (skew(DVec3::Y) * ry) * rx,
        (skew(DVec3::Z) * rz) * ry * rx,
    ]
}
