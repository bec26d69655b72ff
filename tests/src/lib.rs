//! Shared helpers of facecodec's end-to-end tests and tools: the synthetic-sequence
//! set-up on the committed portrait, running the CLIs, and the locations of the
//! fixtures and `../shared`. (Video files, pictures and contact sheets are
//! `facecodec-video`'s.)

pub mod cli;
pub mod fake_camera;
pub mod relay;
pub mod synth;
pub mod xvfb;

use std::path::PathBuf;

/// The `shared` folder: `FACECODEC_SHARED`, else `shared` beside the workspace root.
pub fn shared_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("FACECODEC_SHARED") {
        return PathBuf::from(dir);
    }
    workspace_root()
        .parent()
        .map(|p| p.join("shared"))
        .unwrap_or_else(|| PathBuf::from("../shared"))
}

/// The workspace root (the parent of this package's folder).
pub fn workspace_root() -> PathBuf {
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().map(PathBuf::from).unwrap_or(manifest)
}

/// A committed test fixture (`tests/fixtures/NAME`).
pub fn fixture(name: &str) -> PathBuf {
    workspace_root().join("tests").join("fixtures").join(name)
}

/// A recorded sequence in `shared/data/sequences`, if that folder is present.
pub fn shared_sequence(name: &str) -> Option<PathBuf> {
    let path = shared_dir().join("data").join("sequences").join(name);
    path.exists().then_some(path)
}

/// `frame` with its content moved `dx` pels to the left (a head leaving the frame),
/// black coming in from the right.
pub fn moved_left(frame: &candide::Frame, dx: usize) -> candide::Frame {
    let mut out = frame.clone();
    for (plane, shift, black) in [
        (&mut out.y, dx, 16),
        (&mut out.u, dx / 2, 128),
        (&mut out.v, dx / 2, 128),
    ] {
        let w = plane.width;
        for row in plane.data.chunks_exact_mut(w.max(1)) {
            row.copy_within(shift.min(w).., 0);
            row[w - shift.min(w)..].fill(black);
        }
    }
    out
}

/// Errors of the test tools.
#[derive(Debug, thiserror::Error)]
pub enum ToolError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("{0}")]
    Video(#[from] facecodec_video::VideoError),
    #[error("image: {0}")]
    Image(#[from] image::ImageError),
    #[error("model: {0}")]
    Candide(#[from] candide::CandideError),
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
    #[error("{0}")]
    Usage(String),
}
