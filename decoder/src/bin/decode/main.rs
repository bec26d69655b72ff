//! `decode`: a facecodec stream → y4m video or PNG frames. Argument parsing, the input,
//! the sinks (opened when the first frame comes) and the figures; decoding and its
//! damage policy are the library's [`Decoder`].

mod args;
mod reference;
mod stats;

use args::Args;
use clap::Parser;
use facecodec_cli::{
    exit_with, hint_if_stdin_is_a_terminal, load_model, usage, write_json, Failure, Output,
};
use facecodec_decoder::{parameter_checksum, Decoder, Output as Decoded};
use facecodec_video::{FrameSink, PngSink, VideoFormat, Y4mSink};
use reference::Reference;
use stats::{summary_line, DecodeStats};
use std::io::{IsTerminal, Read};
use std::time::Instant;

fn main() {
    let args = Args::parse();
    exit_with("decode", run(&args));
}

/// What the decode writes to, opened as frames come.
struct Sinks {
    y4m: Option<Output>,
    sinks: Vec<Box<dyn FrameSink>>,
    format: Option<VideoFormat>,
    reference: Option<Reference>,
    /// (frame index, values) of every frame output.
    values: Vec<(u64, Vec<f32>)>,
}

impl Sinks {
    fn take(&mut self, out: Decoded, args: &Args) -> Result<(), Failure> {
        match out {
            Decoded::Header(h) => {
                let format = VideoFormat {
                    width: h.width as usize,
                    height: h.height as usize,
                    fps: h.fps,
                    pixel_aspect: h.pixel_aspect,
                    siting: h.chroma_siting,
                };
                if self.format.is_none() {
                    if let Some(p) = &args.reference {
                        self.reference = Some(Reference::open(p, &h, &format));
                    }
                }
                self.format = Some(format);
            }
            Decoded::Frame(f) => {
                if let (true, Some(format)) = (self.sinks.is_empty(), &self.format) {
                    if let Some(w) = self.y4m.take() {
                        self.sinks.push(Box::new(Y4mSink::new(w, format)?));
                    }
                    if let Some(dir) = &args.png {
                        self.sinks.push(Box::new(PngSink::new(dir, format)?));
                    }
                }
                for s in &mut self.sinks {
                    s.write_frame(f.index, &f.frame)?;
                }
                if let Some(r) = &mut self.reference {
                    r.add(f.index, &f.frame);
                }
                self.values.push((f.index, f.values));
            }
            Decoded::Notice(n) => eprintln!("decode: {n}"),
        }
        Ok(())
    }
}

/// Ok(true): a clean stream decoded; Ok(false): damaged, the output kept.
fn run(args: &Args) -> Result<bool, Failure> {
    let model = load_model(args.common.model.as_deref())?;
    let mut input: Box<dyn Read> = match &args.input {
        Some(p) if p.as_os_str() != "-" => Box::new(
            std::fs::File::open(p).map_err(|e| format!("cannot open {}: {e}", p.display()))?,
        ),
        _ => {
            hint_if_stdin_is_a_terminal("decode", "a stream");
            Box::new(std::io::stdin().lock())
        }
    };
    let y4m = match (&args.output, &args.png) {
        (None, Some(_)) => None,
        (o, _) => Some(Output::new(o.as_deref(), true, "video").map_err(usage)?),
    };
    let mut sinks = Sinks {
        y4m,
        sinks: Vec::new(),
        format: None,
        reference: None,
        values: Vec::new(),
    };
    let mut decoder = Decoder::new(model);
    let progress = std::io::stderr().is_terminal() && !args.common.quiet;
    let start = Instant::now();
    let mut buf = vec![0u8; 1 << 14];
    let mut stream_bytes = 0u64;
    loop {
        let n = match input.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(format!("cannot read the stream: {e}").into()),
        };
        stream_bytes += n as u64;
        decoder.send_bytes(&buf[..n]);
        while let Some(out) = decoder.receive()? {
            sinks.take(out, args)?;
        }
        // A pipe consumer gets every complete frame now.
        for s in &mut sinks.sinks {
            s.flush()?;
        }
        let frames = sinks.values.len();
        if progress && frames > 0 {
            let t = start.elapsed().as_secs_f64().max(1e-9);
            eprint!("\rdecode: {frames} frames, {:.1} fps   ", frames as f64 / t);
        }
    }
    decoder.end_of_input();
    while let Some(out) = decoder.receive()? {
        sinks.take(out, args)?;
    }
    for s in &mut sinks.sinks {
        s.flush()?;
    }
    if progress {
        eprint!("\r");
    }
    let summary = decoder.outcome()?;
    let header = decoder.header().cloned().ok_or("no stream header")?;
    let frames = sinks.values.len() as u64;
    let quality = sinks.reference.as_mut().and_then(|r| r.summary(frames));
    let stats = DecodeStats {
        frames,
        width: header.width,
        height: header.height,
        fps: header.fps_f64(),
        stream_bytes,
        concealed_frames: summary.concealed_frames,
        repeated_frames: summary.repeated_frames,
        dropped_frames: summary.dropped_frames,
        damage_reports: summary.damage_reports,
        truncated: summary.truncated,
        decode_fps: frames as f64 / start.elapsed().as_secs_f64().max(1e-9),
        parameter_checksum: format!(
            "{:016x}",
            parameter_checksum(sinks.values.iter().map(|(_, v)| v.as_slice()))
        ),
        frame_psnr_db: quality.as_ref().map(|q| q.frame_psnr_db),
        face_psnr_db: quality.as_ref().and_then(|q| q.face_psnr_db),
        quality,
    };
    if let Some(p) = &args.common.parameters {
        let mut csv = facecodec_protocol::parameters_csv_header(&header.aus);
        for (index, values) in &sinks.values {
            csv.push_str(&facecodec_protocol::parameters_csv_row(*index, values));
        }
        std::fs::write(p, csv).map_err(|e| format!("cannot write {}: {e}", p.display()))?;
    }
    if !args.common.quiet {
        eprintln!("decode: {}", summary_line(&stats, &summary));
    }
    if let Some(p) = &args.common.stats {
        write_json(p, &stats)?;
    }
    Ok(!summary.damaged())
}
