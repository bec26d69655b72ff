//! What `encode` tells the user besides the library's notices: the summary line, mesh
//! overlays.

use candide::{Frame, ShapedFace};
use facecodec_cli::Failure;
use facecodec_encoder::EncodeStats;
use facecodec_video::VideoError;

pub fn summary(s: &EncodeStats) -> String {
    let mut line = format!(
        "{} frames ({:.1} s), parameters {:.0} bit/s, start-up texture {} bytes, all after it {:.0} bit/s, \
         in all {:.0} bit/s, {:.0} fps",
        s.frames,
        s.seconds,
        s.parameter_bitrate_bps,
        s.texture_bytes,
        s.after_texture_bitrate_bps,
        s.total_bitrate_bps,
        s.encode_fps.unwrap_or(0.0)
    );
    if s.patches > 0 {
        line += &format!(
            "; {} texture patches ({} bytes), {} reference switches",
            s.patches, s.patch_bytes, s.reference_switches
        );
    }
    if s.mouth_interiors > 0 {
        line += &format!("; {} mouth colours", s.mouth_interiors);
    }
    if s.tracking_loss_frames > 0 {
        line += &format!(
            "; tracking lost on {} frames, {} recalibrations",
            s.tracking_loss_frames, s.recalibrations
        );
    }
    line
}

/// The tracked mesh drawn on the input, one PNG per frame.
pub struct Overlay<'a> {
    pub frame: &'a Frame,
    pub format: &'a facecodec_video::VideoFormat,
    pub model: &'a candide::Model,
    pub camera: &'a candide::Camera,
}

impl Overlay<'_> {
    /// The same, quickly, for a live window (a preview's colours, the same mesh).
    pub fn draw_preview(&self, state: &candide::FaceState) -> Result<image::RgbImage, Failure> {
        let points = self.points(state)?;
        let mut img = facecodec_live::window::preview_rgb(self.frame);
        facecodec_video::draw::draw_mesh(&mut img, self.model, &points, 1);
        Ok(img)
    }

    /// The frame with the mesh of `state` drawn on it.
    pub fn draw(&self, state: &candide::FaceState) -> Result<image::RgbImage, Failure> {
        let points = self.points(state)?;
        Ok(facecodec_video::draw::mesh_overlay(
            self.frame,
            self.format.siting,
            self.model,
            &points,
            1,
        ))
    }

    /// The mesh vertices of `state` in the frame.
    fn points(&self, state: &candide::FaceState) -> Result<Vec<candide::ImagePoint>, Failure> {
        Ok(ShapedFace::new(self.model, &state.shape)?.project_state(self.camera, state)?)
    }

    pub fn write(
        &self,
        dir: &std::path::Path,
        index: u64,
        state: &candide::FaceState,
    ) -> Result<(), Failure> {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        let img = self.draw(state)?;
        let path = dir.join(format!("frame{index:04}.png"));
        img.save(&path).map_err(|e| VideoError::Png {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Ok(())
    }
}
