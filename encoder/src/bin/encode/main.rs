//! `encode`: a face video (y4m or raw 4:2:0) → a facecodec stream. Argument parsing, a
//! frame source, the stream output and progress; the pipeline is the library's
//! [`Encoder`].

mod args;
mod report;

use args::Args;
use clap::Parser;
use facecodec_cli::{hint_if_stdin_is_a_terminal, load_model, write_json, Output};
use facecodec_encoder::calibration::Calibration;
use facecodec_encoder::{Encoder, EncoderConfig, EncoderError, EncoderOutput};
use facecodec_video::{parse_rate, parse_size, FileSource, FrameSource, RawOptions};
use report::{describe, summary, Overlay};
use std::io::{IsTerminal, Write};
use std::time::Instant;

/// Why `encode` stops: a sentence and an exit status (1: input or output, 2: options).
pub(crate) struct Failure(i32, String);

impl<E: std::fmt::Display> From<E> for Failure {
    fn from(e: E) -> Failure {
        Failure(1, e.to_string())
    }
}

fn usage(e: impl std::fmt::Display) -> Failure {
    Failure(2, e.to_string())
}

fn main() {
    let args = Args::parse();
    if let Err(Failure(code, message)) = run(&args) {
        eprintln!("encode: {message}");
        std::process::exit(code);
    }
}

fn run(args: &Args) -> Result<(), Failure> {
    let model = load_model(args.common.model.as_deref())?;
    let raw = RawOptions {
        size: args
            .size
            .as_deref()
            .map(parse_size)
            .transpose()
            .map_err(usage)?,
        fps: parse_rate(&args.fps).map_err(usage)?,
    };
    let input = args.input.as_deref().unwrap_or("-");
    let mut out = Output::new(args.output.as_deref(), true, "stream").map_err(usage)?;
    if input == "-" {
        hint_if_stdin_is_a_terminal("encode", "video");
    }
    let mut source = FileSource::open(input, raw)?;
    let format = source.format();
    let mut config = EncoderConfig::new(format);
    config.bitrate_bps = args.bitrate;
    config.texture_quality = args.texture_quality;
    config.frame_count = source.frame_count();
    config.frame_reports = args.common.parameters.is_some() || args.overlay.is_some();
    if let Some(p) = &args.calibration {
        let c = Calibration::read(p, &model)
            .map_err(|e| format!("calibration {}: {e}", p.display()))?;
        config.calibration = Some(c);
    }
    let mut csv = match &args.common.parameters {
        Some(p) => {
            let mut w = std::io::BufWriter::new(
                std::fs::File::create(p)
                    .map_err(|e| format!("cannot create {}: {e}", p.display()))?,
            );
            w.write_all(facecodec_protocol::parameters_csv_header(&config.units).as_bytes())?;
            Some(w)
        }
        None => None,
    };
    let mut encoder = Encoder::new(model, config).map_err(|e| match e {
        EncoderError::Bitrate { .. } | EncoderError::Settings(_) => usage(e),
        e => Failure::from(e),
    })?;
    let progress = std::io::stderr().is_terminal() && !args.common.quiet;
    let start = Instant::now();
    let mut wrote_signature = false;
    let mut bits = 0u64;
    while let Some(frame) = source.next_frame()? {
        encoder.send_frame(frame.clone())?;
        while let Some(o) = encoder.receive() {
            match o {
                EncoderOutput::Packet(p) => {
                    if !wrote_signature {
                        out.write_all(&facecodec_protocol::signature())?;
                        wrote_signature = true;
                    }
                    out.write_all(&p.data)?;
                    bits += p.data.len() as u64 * 8;
                    // Packets leave as soon as they are complete (live pipes).
                    out.flush()?;
                }
                EncoderOutput::Frame(r) => {
                    if let Some(w) = csv.as_mut() {
                        let row = facecodec_protocol::parameters_csv_row(r.frame, &r.parameters);
                        w.write_all(row.as_bytes())?;
                    }
                    if let (Some(dir), Some(h)) = (&args.overlay, encoder.header()) {
                        let picture = Overlay {
                            frame: &frame,
                            format: &format,
                            model: encoder.model(),
                            camera: &h.camera,
                        };
                        picture.write(dir, r.frame, &r.analysis.state)?;
                    }
                }
                EncoderOutput::Notice(n) => eprintln!("encode: {}", describe(&n)),
            }
        }
        let n = encoder.stats().map_or(0, |s| s.frames);
        if progress && n > 0 && n.is_multiple_of(10) {
            eprint!(
                "\rencode: {n} frames, {:.1} fps, {:.0} bit/s   ",
                n as f64 / start.elapsed().as_secs_f64().max(1e-9),
                bits as f64 * format.fps_f64() / n as f64
            );
        }
    }
    let mut stats = encoder.flush().map_err(|e| match e {
        EncoderError::NoFace { .. } if !source.is_y4m() => Failure(
            1,
            format!(
                "{e}; the input is read as raw {}x{} frames: if that is not its size, pass --size WxH",
                format.width, format.height
            ),
        ),
        e => Failure::from(e),
    })?;
    while let Some(p) = encoder.receive_packet() {
        out.write_all(&p.data)?;
    }
    out.flush()?;
    if let Some(mut w) = csv {
        w.flush()?;
    }
    stats.encode_fps = Some(stats.frames as f64 / start.elapsed().as_secs_f64().max(1e-9));
    if progress {
        eprint!("\r");
    }
    if !args.common.quiet {
        eprintln!("encode: {}", summary(&stats));
    }
    if let (Some(p), Some(c)) = (&args.write_calibration, encoder.initial_calibration()) {
        c.write(p)
            .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
    }
    if let Some(p) = &args.common.stats {
        write_json(p, &stats)?;
    }
    Ok(())
}
