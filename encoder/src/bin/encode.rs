//! `encode`: a face video (y4m or raw 4:2:0) → a facecodec stream.

use candide::{Frame, Model};
use clap::Parser;
use facecodec_encoder::calibration::{Calibration, Calibrator, MeshCalibrator};
use facecodec_encoder::pipeline::{same_camera, EncodeSession, EncodeSettings, SessionSetup};
use facecodec_encoder::source::{parse_rate, parse_size, FrameSource, RawOptions};
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

const LONG_ABOUT: &str = "\
Encodes a talking-head video into a facecodec stream of a few hundred bit/s.

The first frame is calibrated (Candide-3 fitted to the face, automatically or from
--calibration) and sent once as the reference texture; then every frame's head pose and
facial animation units are estimated by optical flow and sent, quantised and
arithmetic-coded, under a rate control that holds --bitrate over every 2-s window.
The decoder (`decode`) animates the model textured with the reference frame.

Input: a .y4m file, a raw planar 4:2:0 (I420) .yuv file, or '-' / nothing for stdin
(y4m or raw, recognised by the YUV4MPEG2 signature). Raw input needs a frame size:
--size WxH, or a token of the file name such as 'qcif' (176x144), 'cif' (352x288) or
'320x240' (carphone_qcif.yuv is 176x144). Output: the stream, to -o or stdout.";

const AFTER_LONG_HELP: &str = "\
Examples:
  encode carphone_qcif.yuv -o carphone.fcdc               # size from the name, 30 fps
  encode clip.yuv --size 176x144 --fps 29.97 -o clip.fcdc
  encode talk.y4m --bitrate 600 --stats stats.json -o talk.fcdc
  encode talk.y4m --parameters sent.csv -o talk.fcdc    # per-frame head pose and AUs
  encode talk.y4m --write-calibration talk.calib.json -o talk.fcdc   # keep the fit
  encode talk.y4m --calibration talk.calib.json -o talk.fcdc         # reuse it (no networks)
  encode carphone_qcif.yuv | decode > out.y4m                         # straight to video
  ffmpeg -i in.mp4 -f yuv4mpegpipe - | encode - > out.fcdc

--stats writes JSON: frames, header_bytes, texture_bytes, parameter_bits,
parameter_bitrate_bps, total_bitrate_bps (all bytes over the duration), the rate
controller's figures (coded/skipped frames, mean q, largest 2-s window) and tracking.";

#[derive(Debug, Parser)]
#[command(name = "encode", version, about = "Encode a face video into a facecodec stream", long_about = LONG_ABOUT, after_long_help = AFTER_LONG_HELP)]
struct Args {
    /// Input video: .y4m, raw 4:2:0 .yuv, or '-' for stdin (the default).
    input: Option<String>,
    /// Output stream file ('-' or absent: stdout).
    #[arg(short, long, value_name = "OUTPUT")]
    output: Option<PathBuf>,
    /// Target bit rate of the parameter stream, bit/s (design range 300-2000).
    #[arg(short, long, default_value_t = 1000.0, value_name = "B")]
    bitrate: f64,
    /// Frame size of raw input: WxH, qcif, cif, sqcif or 4cif (default: from the file name).
    #[arg(long, value_name = "WxH")]
    size: Option<String>,
    /// Frame rate of raw input: 30, 29.97, 30000/1001 (y4m carries its own).
    #[arg(long, default_value = "30", value_name = "F")]
    fps: String,
    /// A Candide model file (.wfm) instead of the embedded Candide-3.1.6; the decoder
    /// needs the same file.
    #[arg(long, value_name = "FILE")]
    model: Option<PathBuf>,
    /// Calibration JSON (from --write-calibration) instead of fitting the first frame.
    #[arg(long, value_name = "FILE")]
    calibration: Option<PathBuf>,
    /// Writes the calibration used (JSON) to FILE.
    #[arg(long, value_name = "FILE")]
    write_calibration: Option<PathBuf>,
    /// Writes one PNG per frame with the tracked mesh drawn on the input (frameNNNN.png).
    #[arg(long, value_name = "DIR")]
    overlay: Option<PathBuf>,
    /// JPEG quality of the reference texture, 1-100 (default: the highest quality that
    /// fits 3 KB at QCIF, scaled with the frame area, at most 8 KB).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=100), value_name = "Q")]
    texture_quality: Option<u8>,
    /// Writes the encoder's figures as JSON to FILE.
    #[arg(long, value_name = "FILE")]
    stats: Option<PathBuf>,
    /// Writes the analysed parameters of every frame (before quantisation) as CSV:
    /// frame, 3 rotations (rad), 3 translations (pel), the AUs; `decode --parameters`
    /// writes the decoded ones in the same columns.
    #[arg(long, value_name = "FILE.csv")]
    parameters: Option<PathBuf>,
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args) {
        eprintln!("encode: {e}");
        std::process::exit(1);
    }
}

type BoxError = Box<dyn std::error::Error>;

fn run(args: &Args) -> Result<(), BoxError> {
    let model = match &args.model {
        Some(p) => {
            let bytes =
                std::fs::read(p).map_err(|e| format!("cannot read model {}: {e}", p.display()))?;
            Model::from_wfm(&bytes).map_err(|e| format!("model {}: {e}", p.display()))?
        }
        None => Model::candide3(),
    };
    let raw = RawOptions {
        size: args.size.as_deref().map(parse_size).transpose()?,
        fps: parse_rate(&args.fps)?,
    };
    let input = args.input.as_deref().unwrap_or("-");
    let mut source = FrameSource::open(input, raw)?;
    let format = source.format();
    let Some(first) = source.next_frame()? else {
        return Err(format!("{input}: no frames in the input").into());
    };

    // Calibration: from the file, else fitted on the first frame with a face. Frames
    // before the face appears are sent as copies of that frame (the stream needs a
    // reference with a face), so the output keeps the input's frame count.
    let mut first = first;
    let mut waited = 0u64;
    let calibration = match &args.calibration {
        Some(p) => {
            let c = Calibration::read(p, &model)
                .map_err(|e| format!("calibration {}: {e}", p.display()))?;
            if c.frame_size != [format.width, format.height] {
                return Err(format!(
                    "calibration {} was made on {}x{} frames, the input is {}x{}",
                    p.display(),
                    c.frame_size[0],
                    c.frame_size[1],
                    format.width,
                    format.height
                )
                .into());
            }
            c
        }
        None => {
            let mut cal = MeshCalibrator::for_video(model.clone(), &format)?;
            loop {
                if let Some(c) = cal.calibrate(&first)? {
                    if waited > 0 {
                        eprintln!(
                            "encode: face found in frame {waited}; frames 0..{} are sent as copies of it",
                            waited - 1
                        );
                    }
                    break c;
                }
                if waited == 0 {
                    eprintln!("encode: no face in frame 0: waiting for one");
                }
                waited += 1;
                first = match source.next_frame()? {
                    Some(f) => f,
                    None => {
                        return Err(format!(
                            "no face found in any of the {waited} frames: the encoder needs a \
                             frontal face (or pass --calibration FILE)"
                        )
                        .into())
                    }
                };
            }
        }
    };
    if let Some(p) = &args.write_calibration {
        calibration
            .write(p)
            .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
    }

    let settings = EncodeSettings {
        bitrate_bps: args.bitrate,
        texture_quality: args.texture_quality,
        ..EncodeSettings::default()
    };
    let (mut session, header_bytes) = EncodeSession::new(
        SessionSetup {
            model: model.clone(),
            format,
            camera: calibration.camera,
            calibration: calibration.state.clone(),
            frame_count: source.frame_count(),
        },
        settings,
    )?;
    let mut out: Box<dyn Write> = match &args.output {
        Some(p) if p.as_os_str() != "-" => Box::new(std::io::BufWriter::new(
            std::fs::File::create(p).map_err(|e| format!("cannot create {}: {e}", p.display()))?,
        )),
        _ => Box::new(std::io::stdout().lock()),
    };
    out.write_all(&header_bytes)?;

    let mut parameters = match &args.parameters {
        Some(p) => {
            let mut w = std::io::BufWriter::new(
                std::fs::File::create(p)
                    .map_err(|e| format!("cannot create {}: {e}", p.display()))?,
            );
            w.write_all(
                facecodec_protocol::parameters_csv_header(&session.header().aus).as_bytes(),
            )?;
            Some(w)
        }
        None => None,
    };
    let progress = std::io::stderr().is_terminal();
    let start = Instant::now();
    let mut frame = Some(first);
    let mut index = 0u64;
    let mut bits = header_bytes.len() as u64 * 8;
    // Re-calibration after tracking loss: at most once a second, on the frame after a
    // lost one, with the same camera as the header.
    let mut recalibrator: Option<MeshCalibrator> = None;
    let mut lost = false;
    let mut last_recalibration = 0u64;
    let min_gap = format.fps_f64().ceil() as u64;
    while let Some(f) = frame {
        if lost && index >= last_recalibration + min_gap {
            if recalibrator.is_none() {
                recalibrator = Some(MeshCalibrator::for_video(model.clone(), &format)?);
            }
            if let Some(cal) = recalibrator.as_mut() {
                cal.reset();
                if let Some(c) = cal.calibrate(&f)? {
                    if same_camera(&c.camera, &calibration.camera) {
                        let bytes = session.recalibrate(&f, &c.state)?;
                        out.write_all(&bytes)?;
                        bits += bytes.len() as u64 * 8;
                        last_recalibration = index;
                    }
                }
            }
        }
        let result = session.push_frame(&f)?;
        lost = result.analysis.event.is_some();
        out.write_all(&result.bytes)?;
        // Packets leave as soon as they are complete (live pipes).
        if !result.bytes.is_empty() {
            out.flush()?;
        }
        bits += result.bytes.len() as u64 * 8;
        if let Some(w) = parameters.as_mut() {
            w.write_all(
                facecodec_protocol::parameters_csv_row(index, &result.parameters).as_bytes(),
            )?;
        }
        if let Some(dir) = &args.overlay {
            write_overlay(dir, index, &f, &model, &calibration, &result.analysis.state)?;
        }
        index += 1;
        if progress && index.is_multiple_of(10) {
            let t = start.elapsed().as_secs_f64();
            let seconds = index as f64 / format.fps_f64();
            eprint!(
                "\rencode: {index} frames, {:.1} fps, {:.0} bit/s   ",
                index as f64 / t.max(1e-9),
                bits as f64 / seconds
            );
        }
        frame = if waited > 0 {
            waited -= 1;
            Some(f)
        } else {
            source.next_frame()?
        };
    }
    let (tail, mut stats) = session.finish()?;
    out.write_all(&tail)?;
    out.flush()?;
    if let Some(mut w) = parameters {
        w.flush()?;
    }
    let elapsed = start.elapsed().as_secs_f64();
    stats.encode_fps = Some(stats.frames as f64 / elapsed.max(1e-9));
    if progress {
        eprintln!(
            "\rencode: {} frames, {:.1} fps, parameters {:.0} bit/s, total {:.0} bit/s (texture {} bytes)",
            stats.frames,
            stats.encode_fps.unwrap_or(0.0),
            stats.parameter_bitrate_bps,
            stats.total_bitrate_bps,
            stats.texture_bytes
        );
    }
    if stats.tracking_loss_frames > 0 {
        eprintln!(
            "encode: warning: tracking was lost on {} of {} frames ({} recalibrations)",
            stats.tracking_loss_frames, stats.frames, stats.recalibrations
        );
    }
    if let Some(p) = &args.stats {
        std::fs::write(p, serde_json::to_string_pretty(&stats)?)
            .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
    }
    Ok(())
}

/// The tracked mesh in green on the input's luma (grey), one PNG per frame.
fn write_overlay(
    dir: &Path,
    index: u64,
    frame: &Frame,
    model: &Model,
    calibration: &Calibration,
    state: &candide::FaceState,
) -> Result<(), BoxError> {
    std::fs::create_dir_all(dir)?;
    let (w, h) = (frame.width(), frame.height());
    let mut img = image::RgbImage::new(w as u32, h as u32);
    for (p, &y) in img.pixels_mut().zip(&frame.y.data) {
        *p = image::Rgb([y, y, y]);
    }
    let face = candide::ShapedFace::new(model, &state.shape)?;
    let points = face.project_state(&calibration.camera, state)?;
    for tri in &model.faces {
        for k in 0..3 {
            let (a, b) = (tri[k] as usize, tri[(k + 1) % 3] as usize);
            if let (Some(pa), Some(pb)) = (points.get(a), points.get(b)) {
                draw_line(&mut img, pa.position, pb.position);
            }
        }
    }
    let path = dir.join(format!("frame{index:04}.png"));
    img.save(&path)
        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    Ok(())
}

fn draw_line(img: &mut image::RgbImage, a: glam::DVec2, b: glam::DVec2) {
    if !(a.is_finite() && b.is_finite()) {
        return;
    }
    let steps = ((b - a).abs().max_element().ceil() as usize).clamp(1, 4096);
    for s in 0..=steps {
        let p = a + (b - a) * (s as f64 / steps as f64);
        let (x, y) = (p.x.round(), p.y.round());
        if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
            img.put_pixel(x as u32, y as u32, image::Rgb([0, 255, 0]));
        }
    }
}
