//! # candide: the Candide-3 face model
//!
//! The face model of facecodec, pure and free of I/O: the Candide-3.1.6 geometry
//! (J. Ahlberg, *CANDIDE-3 – an updated parameterised face*, LiTH-ISY-R-2326, 2001),
//! shape and animation units (eq. 1 of Mihalík & Michalčin 2007), global motion and
//! scale (eq. 2-3), perspective projection with the paper's conventions, analytic
//! Jacobians, the planar-textured renderer with its face mask, PSNR helpers, and a
//! generator of synthetic sequences with known ground truth.

mod camera;
mod error;
mod eyes;
mod face;
pub mod fit;
pub mod frame;
pub mod linalg;
mod model;
mod pose;
pub mod quality;
mod render;
pub mod synthetic;
mod texels;
mod units;
mod wfm;

pub use camera::{Camera, ImagePoint};
pub use error::{CandideError, Result};
pub use eyes::{ClosingLids, EYEBALL_DEPTH_BIAS, LID_STRETCH_TOLERANCE};
pub use face::{FaceState, ShapedFace, VertexJacobian};
pub use frame::{ChromaSiting, Frame, Plane};
pub use model::{Model, Unit, CANDIDE3_WFM};
pub use pose::{rotation_derivatives, Pose, POSE_PARAMETERS};
pub use render::{coverage, coverage_into, Coverage, Mask, Renderer, MOUTH_INTERIOR_YUV};
pub use texels::Texture;
pub use units::{Auv, Fapu, ANTAGONISTIC_PAIRS};
