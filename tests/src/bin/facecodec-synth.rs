//! Generates a synthetic face sequence with known ground truth (y4m + JSON).

use candide::synthetic::{render_sequence, trajectory, GroundTruth, SyntheticConfig};
use candide::{Auv, Model, ShapedFace};
use clap::Parser;
use facecodec_tests::synth::{similarity_sequence, Portrait};
use facecodec_tests::ToolError;
use facecodec_video::draw::{contact_sheet, mesh_overlay, upscale};
use facecodec_video::rgb::to_rgb;
use facecodec_video::{FrameSink, VideoFormat, Y4mSink};
use std::io::{BufWriter, IsTerminal, Write};
use std::path::PathBuf;

/// Render a talking, moving face from the committed portrait with Candide-3 placed on
/// it, along a smooth random trajectory of head pose and animation units, and write
/// the frames (y4m) and the exact per-frame parameters (JSON).
///
/// With --similarity, the portrait itself moves instead, by a smooth similarity warp
/// (in-plane rotation, shift, scale: no expression, no 3-D turn); the JSON holds each
/// frame's warp.
///
/// Examples:
///   facecodec-synth --size qcif --frames 90 --seed 1 -o synth_qcif.y4m --truth synth_qcif.json --sheet sheet.png
///   facecodec-synth --similarity --size cif --frames 150 -o still_cif.y4m
#[derive(Parser, Debug)]
#[command(version, verbatim_doc_comment)]
struct Args {
    /// Frame size: qcif (176x144), cif (352x288) or WxH.
    #[arg(long, default_value = "qcif")]
    size: String,
    /// Number of frames.
    #[arg(long, default_value_t = 90)]
    frames: usize,
    /// Seed of the trajectory (and of the noise).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output y4m file ("-" for stdout).
    #[arg(short, long)]
    output: PathBuf,
    /// Ground-truth JSON file (default: the output with .json).
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Contact sheet PNG of the first, middle and last frames, with and without the mesh.
    #[arg(long)]
    sheet: Option<PathBuf>,
    /// Largest rotation about each axis, degrees (default 20; with --similarity, the
    /// in-plane rotation, default 15).
    #[arg(long)]
    max_rotation: Option<f64>,
    /// Move the still portrait by a similarity warp: rotation within ±max-rotation,
    /// shifts up to 12 % of the width and 8 % of the height, scale 0.9-1.1.
    #[arg(long)]
    similarity: bool,
    /// Largest AU activation (each AU sweeps 0..this).
    #[arg(long, default_value_t = 0.8)]
    max_au: f64,
    /// Frames between key frames of the trajectory (smaller = faster motion).
    #[arg(long, default_value_t = 15)]
    keyframe_interval: usize,
    /// Supersampling factor of the renderer.
    #[arg(long, default_value_t = 4)]
    supersample: usize,
    /// Sensor noise: standard deviation on Y in code values (0 = none).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// Slow lighting change: total gain drift over the clip (0.1 = 10 %).
    #[arg(long, default_value_t = 0.0)]
    lighting: f64,
}

fn run(args: Args) -> Result<(), ToolError> {
    let (width, height) = facecodec_video::parse_size(&args.size)
        .map_err(|_| ToolError::Usage(format!("--size {:?}: use qcif, cif or WxH", args.size)))?;
    if args.frames == 0 {
        return Err(ToolError::Usage("--frames must be at least 1".into()));
    }
    if args.similarity {
        return similarity(&args, width, height);
    }
    let model = Model::candide3();
    let config = SyntheticConfig {
        frames: args.frames,
        seed: args.seed,
        supersample: args.supersample.clamp(1, 8),
        max_rotation_deg: args.max_rotation.unwrap_or(20.0),
        units: Auv::TRACKED.to_vec(),
        max_au: args.max_au,
        keyframe_interval: args.keyframe_interval.max(1),
        noise_sigma: args.noise.max(0.0),
        lighting_drift: args.lighting,
        ..SyntheticConfig::default()
    };
    let portrait = Portrait::new(&model, width, height, config.supersample)?;
    eprintln!(
        "placed Candide on the portrait: {:.2} px RMS from the hand-picked landmarks",
        portrait.placement_rms_px
    );
    let states = trajectory(&model, &portrait.camera, &portrait.base, &config)?;
    let format = VideoFormat::new(width, height, (30, 1));
    let mut y4m = y4m_output(&args, &format)?;
    let sheet_frames = [0, args.frames / 2, args.frames - 1];
    let mut sheet_images = Vec::new();
    let face = ShapedFace::new(&model, &portrait.base.shape)?;
    let progress = std::io::stderr().is_terminal();
    render_sequence(
        &model,
        &portrait.camera,
        &portrait.canvas,
        &portrait.base,
        &states,
        &config,
        |index, frame| {
            y4m.write_frame(index as u64, &frame)
                .map_err(|e| candide::CandideError::FrameSize(e.to_string()))?;
            if sheet_frames.contains(&index) && args.sheet.is_some() {
                let points = face.project_state(&portrait.camera, &states[index])?;
                let zoom = if width <= 200 { 3 } else { 2 };
                let siting = format.siting;
                let plain = upscale(&to_rgb(&frame, siting), zoom);
                sheet_images.push((plain, mesh_overlay(&frame, siting, &model, &points, zoom)));
            }
            if progress {
                eprint!("\rframe {}/{}", index + 1, args.frames);
            }
            Ok(())
        },
    )?;
    y4m.flush()?;
    if progress {
        eprintln!();
    }
    let truth_path = args
        .truth
        .clone()
        .unwrap_or_else(|| args.output.with_extension("json"));
    let truth = GroundTruth::new(
        &model,
        &portrait.camera,
        (width, height),
        [format.fps.0, format.fps.1],
        &config,
        &portrait.base,
        &states,
    );
    std::fs::write(&truth_path, serde_json::to_vec_pretty(&truth)?)?;
    if let Some(sheet) = &args.sheet {
        let (plain, meshed): (Vec<_>, Vec<_>) = sheet_images.into_iter().unzip();
        contact_sheet(&[plain, meshed]).save(sheet)?;
        eprintln!(
            "contact sheet (frames {sheet_frames:?}) written to {}",
            sheet.display()
        );
    }
    eprintln!(
        "wrote {} frames {width}x{height} to {} and the truth to {}",
        args.frames,
        args.output.display(),
        truth_path.display()
    );
    Ok(())
}

/// The y4m writer of `--output` ("-": standard output).
fn y4m_output(
    args: &Args,
    format: &VideoFormat,
) -> Result<Y4mSink<BufWriter<Box<dyn Write>>>, ToolError> {
    let sink: Box<dyn Write> = if args.output.as_os_str() == "-" {
        Box::new(std::io::stdout().lock())
    } else {
        Box::new(std::fs::File::create(&args.output)?)
    };
    Ok(Y4mSink::new(BufWriter::new(sink), format)?)
}

/// `--similarity`: the warped still and each frame's warp.
fn similarity(args: &Args, width: usize, height: usize) -> Result<(), ToolError> {
    let (frames, warps) = similarity_sequence(
        width,
        height,
        args.frames,
        args.seed,
        args.max_rotation.unwrap_or(15.0),
    )?;
    let format = VideoFormat::new(width, height, (30, 1));
    let mut y4m = y4m_output(args, &format)?;
    for (index, frame) in frames.iter().enumerate() {
        y4m.write_frame(index as u64, frame)?;
    }
    y4m.flush()?;
    let truth_path = args
        .truth
        .clone()
        .unwrap_or_else(|| args.output.with_extension("json"));
    std::fs::write(&truth_path, serde_json::to_vec_pretty(&warps)?)?;
    eprintln!(
        "wrote {} similarity-warped frames {width}x{height} to {} and the warps to {}",
        args.frames,
        args.output.display(),
        truth_path.display()
    );
    Ok(())
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(args) {
        eprintln!("facecodec-synth: {e}");
        std::process::exit(1);
    }
}
