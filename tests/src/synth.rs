//! Synthetic sequences on the committed portrait (`fixtures/astronaut.png`, public
//! domain, see `fixtures/PROVENANCE.md`): the crop that frames it, Candide placed on
//! the face by a landmark fit, and the whole generation with ground truth.

use crate::ToolError;
use candide::fit::{fit_landmarks, initial_pose, FitOptions, Landmark};
use candide::synthetic::{render_sequence, trajectory, GroundTruth, SyntheticConfig};
use candide::{Camera, FaceState, Frame, Model};
use glam::DVec2;

/// The portrait, embedded so the generator runs from any directory.
pub const PORTRAIT_PNG: &[u8] = include_bytes!("../fixtures/astronaut.png");

/// The head-and-shoulders crop of the 512x512 portrait: (left, top, width); the height
/// follows from the output frame's aspect ratio.
const CROP: (f64, f64, f64) = (110.0, 40.0, 230.0);

/// Face landmarks picked by hand on the portrait (pixel-centre coordinates of the
/// 512x512 image) and the Candide vertex each one is (R, Appendix A).
const PORTRAIT_LANDMARKS: [(usize, f64, f64); 14] = [
    (23, 236.0, 103.0), // inner corner, subject's left eye (image right)
    (20, 254.5, 105.0), // outer corner, left eye
    (56, 211.5, 101.5), // inner corner, right eye
    (53, 194.5, 101.5), // outer corner, right eye
    (5, 225.0, 126.0),  // nose tip
    (31, 243.5, 141.5), // lip corner, left
    (64, 202.5, 141.5), // lip corner, right
    (7, 224.0, 139.5),  // mid outer upper lip
    (8, 224.0, 152.5),  // mid outer lower lip
    (10, 225.0, 170.0), // bottom of chin
    (16, 247.5, 93.5),  // brow top, left
    (49, 204.0, 92.0),  // brow top, right
    (30, 262.0, 150.0), // jaw corner, left
    (63, 186.0, 148.0), // jaw corner, right
];

/// A portrait prepared for one output size: the canvas at `supersample` times the
/// output size, the output camera, and Candide placed on the face.
pub struct Portrait {
    pub canvas: Frame,
    pub camera: Camera,
    pub base: FaceState,
    pub width: usize,
    pub height: usize,
    /// RMS distance of the placed vertices from the hand-picked landmarks (output px).
    pub placement_rms_px: f64,
}

impl Portrait {
    pub fn new(
        model: &Model,
        width: usize,
        height: usize,
        supersample: usize,
    ) -> Result<Portrait, ToolError> {
        if width < 16 || height < 16 || width > 4096 || height > 4096 {
            return Err(ToolError::Usage(format!(
                "frame size {width}x{height} out of range (16..4096)"
            )));
        }
        let portrait = image::load_from_memory(PORTRAIT_PNG)?.to_rgb8();
        let (left, top, crop_w) = CROP;
        let ss = supersample.max(1);
        let (cw, ch) = (width * ss, height * ss);
        // Crop and resample in one pass (bilinear on the portrait).
        let k = crop_w / cw as f64;
        let mut canvas_rgb = image::RgbImage::new(cw as u32, ch as u32);
        for y in 0..ch {
            for x in 0..cw {
                let sx = left + (x as f64 + 0.5) * k - 0.5;
                let sy = top + (y as f64 + 0.5) * k - 0.5;
                canvas_rgb.put_pixel(x as u32, y as u32, sample_rgb(&portrait, sx, sy));
            }
        }
        let canvas = facecodec_video::rgb::from_rgb(&canvas_rgb);
        let camera = Camera::for_frame(width as u32, height as u32, 1.0);
        // Portrait coordinates to output-frame pixel-centre coordinates.
        let scale = width as f64 / crop_w;
        let landmarks: Vec<Landmark> = PORTRAIT_LANDMARKS
            .iter()
            .map(|&(vertex, x, y)| Landmark {
                vertex,
                position: DVec2::new(
                    (x + 0.5 - left) * scale - 0.5,
                    (y + 0.5 - top) * scale - 0.5,
                ),
                weight: 1.0,
            })
            .collect();
        let pose = initial_pose(model, &camera, &landmarks)?;
        let initial = FaceState::neutral(model, pose);
        let fit = fit_landmarks(model, &camera, &landmarks, &initial, &FitOptions::default())?;
        Ok(Portrait {
            canvas,
            camera,
            base: fit.state,
            width,
            height,
            placement_rms_px: fit.rms_px,
        })
    }
}

fn sample_rgb(img: &image::RgbImage, x: f64, y: f64) -> image::Rgb<u8> {
    let (w, h) = (img.width() as f64, img.height() as f64);
    let x = x.clamp(0.0, w - 1.0);
    let y = y.clamp(0.0, h - 1.0);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (x1, y1) = ((x0 + 1.0).min(w - 1.0), (y0 + 1.0).min(h - 1.0));
    let p = |xx: f64, yy: f64| img.get_pixel(xx as u32, yy as u32).0.map(|c| c as f64);
    let (a, b, c, d) = (p(x0, y0), p(x1, y0), p(x0, y1), p(x1, y1));
    let mut out = [0u8; 3];
    for i in 0..3 {
        let top = a[i] + (b[i] - a[i]) * fx;
        let bottom = c[i] + (d[i] - c[i]) * fx;
        out[i] = (top + (bottom - top) * fy).round().clamp(0.0, 255.0) as u8;
    }
    image::Rgb(out)
}

/// A generated sequence: frames and their exact truth.
pub struct SyntheticSequence {
    pub frames: Vec<Frame>,
    pub truth: GroundTruth,
}

/// Generates a whole synthetic sequence in memory.
pub fn generate(
    model: &Model,
    width: usize,
    height: usize,
    config: &SyntheticConfig,
) -> Result<SyntheticSequence, ToolError> {
    let portrait = Portrait::new(model, width, height, config.supersample)?;
    let states = trajectory(model, &portrait.camera, &portrait.base, config)?;
    let mut frames = Vec::with_capacity(states.len());
    render_sequence(
        model,
        &portrait.camera,
        &portrait.canvas,
        &portrait.base,
        &states,
        config,
        |_, f| {
            frames.push(f);
            Ok(())
        },
    )?;
    let truth = GroundTruth::new(
        model,
        &portrait.camera,
        (width, height),
        [30, 1],
        config,
        &portrait.base,
        &states,
    );
    Ok(SyntheticSequence { frames, truth })
}
