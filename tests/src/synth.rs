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
    image::Rgb(sample_rgb_f(img, x, y).map(|v| v.round().clamp(0.0, 255.0) as u8))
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

/// The similarity warp of one frame: rotation (radians, about the frame centre), shift
/// (pixels) and scale of the picture.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Similarity {
    pub rotation: f64,
    pub shift: (f64, f64),
    pub scale: f64,
}

/// A still portrait moved by a smooth similarity warp (no expression, no 3-D turn):
/// in-plane rotation within ±`max_rotation_deg`, shifts up to 12 % of the width and 8 %
/// of the height, scale 0.9-1.1, each a smooth curve (two sinusoids of random phase)
/// that starts at rest (frame 0 is the unwarped crop) and reaches one end of its range. What a tracker must follow exactly:
/// the face only rotates, moves and changes size. Rendered at 4× and box-filtered.
pub fn similarity_sequence(
    width: usize,
    height: usize,
    frames: usize,
    seed: u64,
    max_rotation_deg: f64,
) -> Result<(Vec<Frame>, Vec<Similarity>), ToolError> {
    if width < 16 || height < 16 || width > 4096 || height > 4096 {
        return Err(ToolError::Usage(format!(
            "frame size {width}x{height} out of range (16..4096)"
        )));
    }
    let portrait = image::load_from_memory(PORTRAIT_PNG)?.to_rgb8();
    let mut rng = candide::synthetic::SplitMix64::new(seed);
    // Per parameter: two periods over the clip (1.3 and 0.55 cycles), random phases;
    // sin(φ + ωt) − sin φ is 0 at t = 0, and the amplitude keeps the sum in range.
    // Per parameter: two periods over the clip (1.3 and 0.55 cycles) of random phases,
    // sin(φ + ωt) − sin φ so that frame 0 is at rest, scaled so that the clip reaches
    // one end of the range exactly.
    let n = frames.max(2) - 1;
    let mut curve = || {
        let phases = [rng.uniform(), rng.uniform()].map(|u| u * std::f64::consts::TAU);
        let raw = |t: f64| {
            let a = (phases[0] + 1.3 * std::f64::consts::TAU * t).sin() - phases[0].sin();
            let b = (phases[1] + 0.55 * std::f64::consts::TAU * t).sin() - phases[1].sin();
            0.6 * a + 0.4 * b
        };
        let values: Vec<f64> = (0..frames).map(|f| raw(f as f64 / n as f64)).collect();
        let peak = values.iter().fold(1e-9f64, |m, v| m.max(v.abs()));
        values
            .into_iter()
            .map(move |v| v / peak)
            .collect::<Vec<f64>>()
    };
    let (rotation, shift_x, shift_y, scale) = (curve(), curve(), curve(), curve());
    let (w, h) = (width as f64, height as f64);
    let warps: Vec<Similarity> = (0..frames)
        .map(|f| Similarity {
            rotation: max_rotation_deg.to_radians() * rotation[f],
            shift: (0.12 * w * shift_x[f], 0.08 * h * shift_y[f]),
            scale: 1.0 + 0.1 * scale[f],
        })
        .collect();
    let (left, top, crop_w) = CROP;
    let k = crop_w / w;
    let ss = 4usize;
    let centre = ((w - 1.0) / 2.0, (h - 1.0) / 2.0);
    let mut out = Vec::with_capacity(frames);
    for warp in &warps {
        let (sin, cos) = warp.rotation.sin_cos();
        let mut rgb = image::RgbImage::new(width as u32, height as u32);
        for y in 0..height {
            for x in 0..width {
                let mut sum = [0.0f64; 3];
                for sy in 0..ss {
                    for sx in 0..ss {
                        // Output point → unwarped output point → portrait point.
                        let px = x as f64 - 0.5 + (sx as f64 + 0.5) / ss as f64;
                        let py = y as f64 - 0.5 + (sy as f64 + 0.5) / ss as f64;
                        let (dx, dy) = (px - centre.0 - warp.shift.0, py - centre.1 - warp.shift.1);
                        let ux = (cos * dx + sin * dy) / warp.scale + centre.0;
                        let uy = (-sin * dx + cos * dy) / warp.scale + centre.1;
                        let p = sample_rgb_f(
                            &portrait,
                            left + (ux + 0.5) * k - 0.5,
                            top + (uy + 0.5) * k - 0.5,
                        );
                        for i in 0..3 {
                            sum[i] += p[i];
                        }
                    }
                }
                let n = (ss * ss) as f64;
                rgb.put_pixel(
                    x as u32,
                    y as u32,
                    image::Rgb(sum.map(|v| (v / n).round().clamp(0.0, 255.0) as u8)),
                );
            }
        }
        out.push(facecodec_video::rgb::from_rgb(&rgb));
    }
    Ok((out, warps))
}

/// Bilinear RGB at a point of `img` (edges clamped), unrounded.
fn sample_rgb_f(img: &image::RgbImage, x: f64, y: f64) -> [f64; 3] {
    let (w, h) = (img.width() as f64, img.height() as f64);
    let x = x.clamp(0.0, w - 1.0);
    let y = y.clamp(0.0, h - 1.0);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (x1, y1) = ((x0 + 1.0).min(w - 1.0), (y0 + 1.0).min(h - 1.0));
    let p = |xx: f64, yy: f64| img.get_pixel(xx as u32, yy as u32).0.map(|c| c as f64);
    let (a, b, c, d) = (p(x0, y0), p(x1, y0), p(x0, y1), p(x1, y1));
    let mut out = [0.0; 3];
    for i in 0..3 {
        let top = a[i] + (b[i] - a[i]) * fx;
        let bottom = c[i] + (d[i] - c[i]) * fx;
        out[i] = top + (bottom - top) * fy;
    }
    out
}
