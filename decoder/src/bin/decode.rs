//! `decode`: a facecodec stream → y4m video or PNG frames.

use candide::{Frame, Model, Plane};
use clap::Parser;
use facecodec_decoder::metrics::{QualityMeter, QualitySummary};
use facecodec_decoder::sink::{FrameSink, PngSink, Y4mSink};
use facecodec_decoder::{parameter_checksum, DecodeError, Decoder, Notice, Output};
use facecodec_facemesh::FrameFormat;
use facecodec_protocol::{ProtocolError, StreamDecoder, StreamEvent};
use serde::Serialize;
use std::io::{IsTerminal, Read, Write};
use std::path::PathBuf;
use std::time::Instant;

const LONG_ABOUT: &str = "\
Decodes a facecodec stream into video: the Candide-3 face model, textured with the
reference frame carried in the stream, is animated with the decoded head pose and
animation units, frame by frame.

Input: a stream file, or '-' / nothing for stdin; it is decoded incrementally, so the
decoder can sit at the end of a pipe. Output: y4m (to -o or stdout) with the input's frame
count, size, frame rate, pixel aspect and chroma siting as carried in the stream header,
and/or one PNG per frame with --png DIR.

Damage is not fatal: a corrupt packet mid-stream is skipped, the frames it carried are
concealed, and a line on stderr says so. Fatal (exit 1, one line on stderr): input that
is not a facecodec stream, a stream cut inside a packet (the frames before the cut are
written), a stream made with another face model.";

const AFTER_LONG_HELP: &str = "\
Examples:
  decode clip.fcdc -o clip.y4m
  encode carphone_qcif.yuv | decode > out.y4m
  decode clip.fcdc --png frames/                         # frames/frame0000.png ...
  decode clip.fcdc -o out.y4m --reference clip.y4m --stats stats.json
  decode clip.fcdc --model my_candide.wfm -o out.y4m     # the encoder's --model file
  decode clip.fcdc -o out.y4m --parameters shown.csv     # per-frame head pose and AUs

--stats writes JSON: frames, concealed frames, damage reports, decode speed, a checksum
of the decoded parameters, and with --reference ORIGINAL.y4m the quality of frames 1..N
(frame 0 is the reference texture itself): frame_psnr_db (mean Y-PSNR over the frame)
and face_psnr_db (mean Y-PSNR inside the face oval of the 468-point mesh found on the
original frame), each frame capped at 99 dB.";

#[derive(Debug, Parser)]
#[command(name = "decode", version, about = "Decode a facecodec stream into y4m or PNG frames", long_about = LONG_ABOUT, after_long_help = AFTER_LONG_HELP)]
struct Args {
    /// The stream ('-' or absent: stdin).
    input: Option<PathBuf>,
    /// Output y4m ('-' or absent: stdout, unless --png is given).
    #[arg(short, long, value_name = "OUTPUT.y4m")]
    output: Option<PathBuf>,
    /// Writes every frame as DIR/frameNNNN.png.
    #[arg(long, value_name = "DIR")]
    png: Option<PathBuf>,
    /// The Candide model file (.wfm) the encoder used (default: the embedded Candide-3).
    #[arg(long, value_name = "FILE")]
    model: Option<PathBuf>,
    /// The original video, for PSNR in --stats (frames 1..N, whole frame and face oval).
    #[arg(long, value_name = "ORIGINAL.y4m")]
    reference: Option<PathBuf>,
    /// Writes the decoder's figures as JSON to FILE.
    #[arg(long, value_name = "FILE")]
    stats: Option<PathBuf>,
    /// Writes the decoded parameters of every output frame as CSV (the columns of
    /// `encode --parameters`: frame, 3 rotations in rad, 3 translations in pel, AUs).
    #[arg(long, value_name = "FILE.csv")]
    parameters: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
struct DecodeStats {
    frames: u64,
    width: u32,
    height: u32,
    fps: f64,
    stream_bytes: u64,
    concealed_frames: u64,
    repeated_frames: u64,
    dropped_frames: u64,
    damage_reports: u64,
    decode_fps: f64,
    /// FNV-1a of the decoded parameter vectors (f32 LE), hex.
    parameter_checksum: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    frame_psnr_db: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    face_psnr_db: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    quality: Option<QualitySummary>,
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args) {
        eprintln!("decode: {e}");
        std::process::exit(1);
    }
}

/// The original video, read frame by frame beside the decoded one.
struct ReferenceVideo {
    decoder: y4m::Decoder<Box<dyn Read>>,
    meter: QualityMeter,
    frames_read: u64,
}

impl ReferenceVideo {
    fn open(path: &PathBuf) -> Result<ReferenceVideo, DecodeError> {
        let file = std::fs::File::open(path)
            .map_err(|e| DecodeError::Reference(format!("cannot open {}: {e}", path.display())))?;
        let reader: Box<dyn Read> = Box::new(std::io::BufReader::new(file));
        let decoder = y4m::decode(reader)
            .map_err(|e| DecodeError::Reference(format!("{}: {e:?}", path.display())))?;
        let aspect = decoder.get_pixel_aspect();
        let par = if aspect.num > 0 && aspect.den > 0 {
            aspect.num as f64 / aspect.den as f64
        } else {
            1.0
        };
        let siting = match decoder.get_colorspace() {
            y4m::Colorspace::C420mpeg2 => candide::ChromaSiting::Left,
            y4m::Colorspace::C420paldv => candide::ChromaSiting::TopLeft,
            _ => candide::ChromaSiting::Center,
        };
        Ok(ReferenceVideo {
            meter: QualityMeter::new(FrameFormat::new(par, siting))?,
            decoder,
            frames_read: 0,
        })
    }

    /// Compares decoded frame `index` with the original's next frame.
    fn add(&mut self, index: u64, decoded: &Frame) -> Result<(), DecodeError> {
        if index != self.frames_read {
            // Frames are output in order without gaps; anything else is a bug upstream.
            return Err(DecodeError::Reference(format!(
                "decoded frame {index} but the reference is at frame {}",
                self.frames_read
            )));
        }
        let (w, h) = (self.decoder.get_width(), self.decoder.get_height());
        if (w, h) != (decoded.width(), decoded.height()) {
            return Err(DecodeError::Reference(format!(
                "the reference is {w}x{h}, the stream {}x{}",
                decoded.width(),
                decoded.height()
            )));
        }
        let f = match self.decoder.read_frame() {
            Ok(f) => f,
            Err(y4m::Error::EOF) => {
                return Err(DecodeError::Reference(format!(
                    "the reference has only {index} frames"
                )))
            }
            Err(e) => return Err(DecodeError::Reference(format!("frame {index}: {e:?}"))),
        };
        let (cw, ch) = candide::frame::chroma_size(w, h);
        let original = Frame::from_planes(
            Plane::from_data(w, h, f.get_y_plane().to_vec())?,
            Plane::from_data(cw, ch, f.get_u_plane().to_vec())?,
            Plane::from_data(cw, ch, f.get_v_plane().to_vec())?,
        )?;
        self.frames_read += 1;
        self.meter.add(index, decoded, &original)
    }
}

struct Run {
    decoder: Decoder,
    sinks: Vec<Box<dyn FrameSink>>,
    y4m_out: Option<Box<dyn Write>>,
    png_dir: Option<PathBuf>,
    reference: Option<ReferenceVideo>,
    values: Vec<Vec<f32>>,
    concealed: u64,
    repeated: u64,
    dropped: u64,
    damage: u64,
    truncated: bool,
    progress: bool,
    start: Instant,
}

impl Run {
    fn event(&mut self, event: StreamEvent) -> Result<(), DecodeError> {
        if let StreamEvent::Damaged(e) = &event {
            match e {
                ProtocolError::BadMagic(m) => return Err(DecodeError::NotAStream(*m)),
                ProtocolError::UnexpectedEof { .. } => self.truncated = true,
                ProtocolError::Corrupt { cause, .. }
                    if matches!(**cause, ProtocolError::UnexpectedEof { .. }) =>
                {
                    self.truncated = true;
                    return Ok(());
                }
                _ => {}
            }
        }
        for out in self.decoder.push(event)? {
            self.output(out)?;
        }
        Ok(())
    }

    fn output(&mut self, out: Output) -> Result<(), DecodeError> {
        match out {
            Output::Header(h) => {
                if self.sinks.is_empty() {
                    if let Some(w) = self.y4m_out.take() {
                        self.sinks.push(Box::new(Y4mSink::new(w, &h)?));
                    }
                    if let Some(dir) = &self.png_dir {
                        self.sinks
                            .push(Box::new(PngSink::new(dir, h.chroma_siting)?));
                    }
                }
            }
            Output::Frame(f) => {
                for s in &mut self.sinks {
                    s.write_frame(f.index, &f.frame)?;
                }
                if let Some(r) = &mut self.reference {
                    r.add(f.index, &f.frame)?;
                }
                self.values.push(f.values);
                let n = self.values.len();
                if self.progress && n.is_multiple_of(10) {
                    let t = self.start.elapsed().as_secs_f64().max(1e-9);
                    eprint!("\rdecode: {n} frames, {:.1} fps   ", n as f64 / t);
                }
            }
            Output::Notice(n) => {
                match &n {
                    Notice::Concealed { count, .. } => self.concealed += count,
                    Notice::Repeated { count, .. } => self.repeated += count,
                    Notice::Dropped { count, .. } => self.dropped += count,
                    Notice::Damaged(_) => self.damage += 1,
                    _ => {}
                }
                eprintln!("decode: {}", describe(&n));
            }
        }
        Ok(())
    }
}

fn describe(n: &Notice) -> String {
    match n {
        Notice::Concealed {
            first,
            count,
            reason,
        } => format!(
            "concealed frames {first}..{} ({reason})",
            first + count.saturating_sub(1)
        ),
        Notice::Damaged(what) => format!("skipped damage: {what}"),
        Notice::NoTexture { frame } => {
            format!("no reference texture before frame {frame}: rendering on grey")
        }
        Notice::Repeated { first, count } => format!(
            "frames {first}..{} missing from the stream: last frame repeated",
            first + count.saturating_sub(1)
        ),
        Notice::Dropped { first, count } => {
            format!("{count} frames from {first} missing from the stream: not output")
        }
        Notice::Recalibrated { frame } => format!("recalibration at frame {frame}"),
    }
}

fn run(args: &Args) -> Result<(), DecodeError> {
    let model = match &args.model {
        Some(p) => {
            let bytes = std::fs::read(p).map_err(|e| {
                std::io::Error::new(e.kind(), format!("cannot read model {}: {e}", p.display()))
            })?;
            Model::from_wfm(&bytes)?
        }
        None => Model::candide3(),
    };
    let mut input: Box<dyn Read> = match &args.input {
        Some(p) if p.as_os_str() != "-" => Box::new(std::fs::File::open(p).map_err(|e| {
            std::io::Error::new(e.kind(), format!("cannot open {}: {e}", p.display()))
        })?),
        _ => Box::new(std::io::stdin().lock()),
    };
    let y4m_out: Option<Box<dyn Write>> = match (&args.output, &args.png) {
        (Some(p), _) if p.as_os_str() != "-" => Some(Box::new(std::io::BufWriter::new(
            std::fs::File::create(p).map_err(|e| {
                std::io::Error::new(e.kind(), format!("cannot create {}: {e}", p.display()))
            })?,
        ))),
        (Some(_), _) | (None, None) => Some(Box::new(std::io::stdout().lock())),
        (None, Some(_)) => None,
    };
    let reference = args
        .reference
        .as_ref()
        .map(ReferenceVideo::open)
        .transpose()?;
    let mut stream = StreamDecoder::new(&model);
    let mut state = Run {
        decoder: Decoder::new(model),
        sinks: Vec::new(),
        y4m_out,
        png_dir: args.png.clone(),
        reference,
        values: Vec::new(),
        concealed: 0,
        repeated: 0,
        dropped: 0,
        damage: 0,
        truncated: false,
        progress: std::io::stderr().is_terminal(),
        start: Instant::now(),
    };
    let mut buf = vec![0u8; 1 << 14];
    let mut stream_bytes = 0u64;
    loop {
        let n = match input.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e.into()),
        };
        stream_bytes += n as u64;
        for event in stream.feed(&buf[..n])? {
            state.event(event)?;
        }
        // A pipe consumer gets every complete frame now.
        for s in &mut state.sinks {
            s.flush()?;
        }
    }
    for event in stream.finish()? {
        state.event(event)?;
    }
    for out in state.decoder.finish() {
        state.output(out)?;
    }
    for s in &mut state.sinks {
        s.flush()?;
    }
    let frames = state.values.len() as u64;
    if state.progress {
        eprintln!(
            "\rdecode: {frames} frames, {:.1} fps   ",
            frames as f64 / state.start.elapsed().as_secs_f64().max(1e-9)
        );
    }
    let Some(header) = state.decoder.header().cloned() else {
        return Err(DecodeError::NoHeader);
    };
    if let Some(p) = &args.stats {
        let quality = state.reference.as_ref().map(|r| r.meter.summary());
        let stats = DecodeStats {
            frames,
            width: header.width,
            height: header.height,
            fps: header.fps_f64(),
            stream_bytes,
            concealed_frames: state.concealed,
            repeated_frames: state.repeated,
            dropped_frames: state.dropped,
            damage_reports: state.damage,
            decode_fps: frames as f64 / state.start.elapsed().as_secs_f64().max(1e-9),
            parameter_checksum: format!(
                "{:016x}",
                parameter_checksum(state.values.iter().map(Vec::as_slice))
            ),
            frame_psnr_db: quality.as_ref().map(|q| q.frame_psnr_db),
            face_psnr_db: quality.as_ref().and_then(|q| q.face_psnr_db),
            quality,
        };
        std::fs::write(p, serde_json::to_string_pretty(&stats)?).map_err(|e| {
            std::io::Error::new(e.kind(), format!("cannot write {}: {e}", p.display()))
        })?;
    }
    if let Some(p) = &args.parameters {
        let mut csv = facecodec_protocol::parameters_csv_header(&header.aus);
        for (index, values) in state.values.iter().enumerate() {
            csv.push_str(&facecodec_protocol::parameters_csv_row(
                index as u64,
                values,
            ));
        }
        std::fs::write(p, csv).map_err(|e| {
            std::io::Error::new(e.kind(), format!("cannot write {}: {e}", p.display()))
        })?;
    }
    if state.truncated {
        return Err(DecodeError::Truncated { frames });
    }
    Ok(())
}
