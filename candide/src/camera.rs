//! Perspective camera with the paper's conventions (`shared/docs/motion-model.md`):
//! the model sits at distance d, a camera-space point (x, y, r) has depth z = d − r, and
//!
//! ```text
//! j = j0 + fx·x/z,    i = i0 − fy·y/z     (row i grows downward)
//! ```
//!
//! so that the flow equations (13), (14), (28), (29) hold as printed. Pixel centres are
//! at integer (column, row) coordinates.

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// fx: focal length in pels along columns.
    pub fx: f64,
    /// fy: focal length in pels along rows.
    pub fy: f64,
    /// j0: principal point column.
    pub j0: f64,
    /// i0: principal point row.
    pub i0: f64,
    /// d: distance of the model origin from the camera, in pels.
    pub d: f64,
}

/// A projected vertex: image position (x = column j, y = row i) and depth z = d − r.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImagePoint {
    pub position: DVec2,
    pub depth: f64,
}

impl Camera {
    /// Default intrinsics for a frame: the paper's CIF ratio (fx = 354 for 352 columns,
    /// d = 400) scaled to the width, principal point at the centre, fy from the pixel
    /// aspect ratio (pixel width / height), so non-square pixels give fx ≠ fy.
    pub fn for_frame(width: u32, height: u32, pixel_aspect: f64) -> Camera {
        let fx = 354.0 / 352.0 * width as f64;
        let aspect = if pixel_aspect.is_finite() && pixel_aspect > 0.0 {
            pixel_aspect
        } else {
            1.0
        };
        Camera {
            fx,
            fy: fx * aspect,
            j0: (width as f64 - 1.0) / 2.0,
            i0: (height as f64 - 1.0) / 2.0,
            d: 400.0 / 352.0 * width as f64,
        }
    }

    /// The same camera for a frame `factor` times larger (supersampled rendering):
    /// pixel centres map as c' = factor·(c + 0.5) − 0.5.
    pub fn scaled(&self, factor: f64) -> Camera {
        Camera {
            fx: self.fx * factor,
            fy: self.fy * factor,
            j0: factor * (self.j0 + 0.5) - 0.5,
            i0: factor * (self.i0 + 0.5) - 0.5,
            d: self.d,
        }
    }

    /// Projects a camera-space point (x, y, r).
    pub fn project(&self, p: DVec3) -> ImagePoint {
        let z = self.d - p.z;
        ImagePoint {
            position: DVec2::new(self.j0 + self.fx * p.x / z, self.i0 - self.fy * p.y / z),
            depth: z,
        }
    }

    /// ∂(j, i)/∂(x, y, r) at a camera-space point: rows ∂j and ∂i.
    pub fn projection_derivative(&self, p: DVec3) -> [DVec3; 2] {
        let z = self.d - p.z;
        // ∂z/∂r = −1, hence the + sign on the r terms.
        [
            DVec3::new(self.fx / z, 0.0, self.fx * p.x / (z * z)),
            DVec3::new(0.0, -self.fy / z, -self.fy * p.y / (z * z)),
        ]
    }
}
