//! `encode`: a face video (y4m or raw 4:2:0) → a facecodec stream. Argument parsing, a
//! frame source, the stream output and progress; the pipeline is the library's
//! [`Encoder`].

mod args;
mod report;

use args::Args;
use clap::Parser;
use facecodec_cli::{
    exit_with, hint_if_stdin_is_a_terminal, load_model, usage, write_json, Failure, Output,
};
use facecodec_encoder::calibration::Calibration;
use facecodec_encoder::{Encoder, EncoderConfig, EncoderError, EncoderOutput};
use facecodec_video::{parse_rate, parse_size, FileSource, FrameSource, RawOptions};
use report::{summary, Overlay};
use std::io::{IsTerminal, Write};
use std::time::Instant;

fn main() {
    let args = Args::parse();
    exit_with("encode", run(&args).map(|()| true));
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
    // Created with the first row: a run that finds no face leaves no file behind.
    let mut csv = match &args.common.parameters {
        Some(p) => Some(Output::new(Some(p), false, "parameters").map_err(usage)?),
        None => None,
    };
    let csv_header = facecodec_protocol::parameters_csv_header(&config.units);
    let mut encoder = Encoder::new(model, config).map_err(|e| match e {
        EncoderError::Bitrate { .. } | EncoderError::Settings(_) => usage(e),
        e => Failure::from(e),
    })?;
    let progress = std::io::stderr().is_terminal() && !args.common.quiet;
    let start = Instant::now();
    let mut wrote_signature = false;
    let mut bits = 0u64;
    while let Some(frame) = source.next_frame()? {
        let shown = args.overlay.as_ref().map(|_| frame.clone());
        encoder.send_frame(frame)?;
        while let Some(o) = encoder.receive() {
            match o {
                EncoderOutput::Packet(p) => {
                    if !wrote_signature {
                        out.write_all(&facecodec_protocol::signature())?;
                        wrote_signature = true;
                        // The stream opened: the calibration it starts from is known.
                        if let (Some(p), Some(c)) =
                            (&args.write_calibration, encoder.initial_calibration())
                        {
                            c.write(p)
                                .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
                        }
                    }
                    out.write_all(&p.data)?;
                    bits += p.data.len() as u64 * 8;
                    // Packets leave as soon as they are complete (live pipes).
                    out.flush()?;
                }
                EncoderOutput::Report(r) => {
                    if let Some(w) = csv.as_mut() {
                        if r.frame == 0 {
                            w.write_all(csv_header.as_bytes())?;
                        }
                        let row = facecodec_protocol::parameters_csv_row(r.frame, &r.parameters);
                        w.write_all(row.as_bytes())?;
                    }
                    if let (Some(dir), Some(h), Some(frame)) =
                        (&args.overlay, encoder.header(), &shown)
                    {
                        let picture = Overlay {
                            frame,
                            format: &format,
                            model: encoder.model(),
                            camera: &h.camera,
                        };
                        picture.write(dir, r.frame, &r.analysis.state)?;
                    }
                }
                EncoderOutput::Notice(n) => eprintln!("encode: {n}"),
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
        EncoderError::NoFace { .. } => {
            let mut message = format!("{e} (or pass --calibration FILE)");
            if !source.is_y4m() {
                message += &format!(
                    "; the input is read as raw {}x{} frames: if that is not its size, pass --size WxH",
                    format.width, format.height
                );
            }
            Failure::from(message)
        }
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
    if let Some(p) = &args.common.stats {
        write_json(p, &stats)?;
    }
    Ok(())
}
