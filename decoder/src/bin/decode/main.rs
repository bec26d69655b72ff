//! `decode`: a facecodec stream → y4m video or PNG frames. Argument parsing, the input,
//! the sinks (opened when the first frame comes) and the figures; decoding and its
//! damage policy are the library's [`Decoder`].

mod args;
mod input;
mod reference;
mod stats;

use args::Args;
use clap::Parser;
use facecodec_cli::{exit_with, load_model, usage, write_json, Failure, Output};
use facecodec_decoder::{parameter_checksum, Decoder, Output as Decoded};
use facecodec_live::latency::LatencyMeter;
use facecodec_live::monotonic_now;
use facecodec_live::view::View;
use facecodec_video::{FrameSink, PngSink, VideoFormat, Y4mSink};
use input::Chunk;
use reference::Reference;
use stats::{summary_line, CallStats, DecodeStats};
use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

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
    /// Writes a frame to every sink: (index, frame) back for the window.
    fn take(
        &mut self,
        out: Decoded,
        args: &Args,
    ) -> Result<Option<(u64, candide::Frame)>, Failure> {
        match out {
            Decoded::Header(h) => {
                let format = facecodec_cli::video_format(&h);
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
                return Ok(Some((f.index, f.frame)));
            }
            Decoded::Notice(n) if n.is_routine() => {}
            Decoded::Notice(n) => eprintln!("decode: {n}"),
        }
        Ok(None)
    }
}

/// Ok(true): a clean stream decoded; Ok(false): damaged, the output kept.
fn run(args: &Args) -> Result<bool, Failure> {
    if args.identity.fingerprint {
        args.identity.print_fingerprint("decode")?;
        return Ok(true);
    }
    let model = load_model(args.common.model.as_deref())?;
    if args.view {
        facecodec_live::window::check_display().map_err(usage)?;
    }
    if let Some(addr) = &args.listen {
        return listen(args, model, addr);
    }
    let from_pipe = reads_a_pipe(args.input.as_deref());
    let input = input::start(args.input.clone())?;
    let output = args.output.clone();
    decode(
        args,
        model,
        &input,
        from_pipe,
        output.as_deref(),
        args.common.stats.as_deref(),
    )
}

/// `--listen`: one call (or, with --keep-listening, one after another).
fn listen(args: &Args, model: candide::Model, addr: &str) -> Result<bool, Failure> {
    use std::net::ToSocketAddrs;
    if args.allow.is_empty() {
        return Err(usage(
            "--listen needs at least one --allow sha256:… (a sender's `encode --fingerprint`): \
             without it no sender can get in",
        ));
    }
    if args.keep_listening && args.output.is_none() && args.png.is_none() && !args.view {
        return Err(usage(
            "--keep-listening needs -o FILE, --png DIR or --view: calls one after another \
             cannot share stdout",
        ));
    }
    let socket_addr = addr
        .to_socket_addrs()
        .map_err(|e| usage(format!("--listen {addr}: not an ADDR:PORT ({e})")))?
        .next()
        .ok_or_else(|| usage(format!("--listen {addr}: resolves to no address")))?;
    let identity = args.identity.load("decode")?;
    let fingerprint = identity.fingerprint();
    let (local, input) = input::listen(facecodec_transport::ListenOptions {
        addr: socket_addr,
        identity,
        allow: args.allow.clone(),
        keep_listening: args.keep_listening,
        reorder_window: Duration::from_millis(args.reorder_ms),
    })?;
    eprintln!("decode: listening on {local} (this receiver is {fingerprint})");
    let mut clean = true;
    for call in 1u32.. {
        let output = args.output.as_deref().map(|p| numbered(p, call));
        let stats = args.common.stats.as_deref().map(|p| numbered(p, call));
        match decode(
            args,
            model.clone(),
            &input,
            false,
            output.as_deref(),
            stats.as_deref(),
        ) {
            Ok(c) => clean &= c,
            // Ctrl-C between calls: the calls so far are whole.
            Err(f) if call > 1 && f.message == NO_CALL_INTERRUPTED => break,
            Err(f) if args.keep_listening && f.code != 130 && f.message != NO_CALL => {
                eprintln!("decode: {}", f.message);
                clean = false;
            }
            Err(f) => return Err(f),
        }
        if !args.keep_listening || facecodec_live::interrupt::interrupted() {
            break;
        }
    }
    Ok(clean)
}

/// The n-th call's file: the first keeps the name, later ones get `-n` before the
/// extension.
fn numbered(path: &std::path::Path, n: u32) -> std::path::PathBuf {
    if n == 1 || path.as_os_str() == "-" {
        return path.to_path_buf();
    }
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match path.extension() {
        Some(e) => format!("{stem}-{n}.{}", e.to_string_lossy()),
        None => format!("{stem}-{n}"),
    };
    path.with_file_name(name)
}

const NO_CALL: &str = "the listener stopped before a call came";
const NO_CALL_INTERRUPTED: &str = "interrupted before any call came";

/// Decodes one stream (a file, a pipe or a call) to the outputs.
fn decode(
    args: &Args,
    model: candide::Model,
    input: &crossbeam_channel::Receiver<Chunk>,
    from_pipe: bool,
    output: Option<&std::path::Path>,
    stats_path: Option<&std::path::Path>,
) -> Result<bool, Failure> {
    let y4m = match (output, &args.png, args.view) {
        (None, Some(_), _) | (None, None, true) => None,
        (o, _, _) => Some(Output::new(o, true, "video").map_err(usage)?),
    };
    let mut timing = match &args.timing {
        Some(p) => Some(Output::new(Some(p), false, "timing").map_err(usage)?),
        None => None,
    };
    // Ctrl-C: a file stops at once; a pipe (a live encoder, which got the same Ctrl-C)
    // is read on until its sender closes it, 3 s at most, so that nothing is cut.
    facecodec_live::interrupt::install();
    let mut interrupted_at: Option<Instant> = None;
    let mut sinks = Sinks {
        y4m,
        sinks: Vec::new(),
        format: None,
        reference: None,
        values: Vec::new(),
    };
    let listening = args.listen.is_some();
    let mut decoder = if listening {
        Decoder::for_packets(model)
    } else {
        Decoder::new(model)
    };
    let mut call: Option<CallStats> = None;
    let mut connected_at: Option<Duration> = None;
    let mut first_shown: Option<(u64, Duration)> = None;
    let progress = std::io::stderr().is_terminal() && !args.common.quiet && !args.view;
    let start = Instant::now();
    let cpu_start = facecodec_live::cpu_time();
    let mut stream_bytes = 0u64;
    let mut view: Option<View> = None;
    let mut output_latency = LatencyMeter::default();
    let mut last_arrival = monotonic_now();
    let mut input_done = false;
    let mut stopped_by = None;
    let mut timing_header = true;
    let mut record =
        |timing: &mut Option<Output>, index: u64, arrived: Duration, shown: Duration| {
            first_shown.get_or_insert((index, shown));
            if let Some(t) = timing.as_mut() {
                if std::mem::take(&mut timing_header) {
                    let _ = t.write_all(b"frame,arrived_ns,shown_ns\n");
                }
                let _ = writeln!(t, "{index},{},{}", arrived.as_nanos(), shown.as_nanos());
            }
        };
    loop {
        // Input: wait for bytes, but no longer than the window's next frame needs (and
        // not at all while the window's queue is full: then only the window waits).
        let window_wait = view
            .as_ref()
            .and_then(View::next_due_in)
            .unwrap_or(Duration::from_millis(10))
            .min(Duration::from_millis(10));
        let room = view.as_ref().is_none_or(View::has_room);
        if !input_done && room {
            let wait = if args.view {
                window_wait
            } else {
                // Short, so that a Ctrl-C is seen while the input is quiet.
                Duration::from_millis(200)
            };
            match input.recv_timeout(wait) {
                Ok(Chunk::Bytes { data, arrived }) => {
                    stream_bytes += data.len() as u64;
                    last_arrival = arrived;
                    if let Some(v) = view.as_mut() {
                        v.bytes_arrived(arrived, data.len());
                    }
                    decoder.send_bytes(&data);
                }
                Ok(Chunk::Packet { data, arrived }) => {
                    stream_bytes += data.len() as u64;
                    last_arrival = arrived;
                    if let Some(v) = view.as_mut() {
                        v.bytes_arrived(arrived, data.len());
                    }
                    decoder.send_packet(&data);
                }
                Ok(Chunk::CallStarted { join, from, peer }) => {
                    if !args.common.quiet {
                        eprintln!(
                            "decode: call from {from} (sender {peer}){}",
                            if join {
                                ", under way: it starts at the next Refresh"
                            } else {
                                ""
                            }
                        );
                    }
                    if join {
                        decoder.join();
                    }
                    connected_at = Some(monotonic_now());
                    call = Some(CallStats {
                        from,
                        sender: peer,
                        joined: join,
                        ..CallStats::default()
                    });
                }
                Ok(Chunk::Lost(n)) => {
                    if let Some(c) = call.as_mut() {
                        c.lost_datagrams += n;
                    }
                }
                Ok(Chunk::CallEnded(summary)) => {
                    if !summary.clean {
                        eprintln!("decode: the call ended early: {}", summary.why);
                    }
                    if let Some(c) = call.as_mut() {
                        c.summary = Some(*summary);
                    }
                    input_done = true;
                    decoder.end_of_input();
                }
                Ok(Chunk::End) | Err(crossbeam_channel::RecvTimeoutError::Disconnected) => {
                    if listening && call.is_none() {
                        return Err(Failure::from(NO_CALL));
                    }
                    input_done = true;
                    decoder.end_of_input();
                }
                Ok(Chunk::Failed(e)) => return Err(e.into()),
                Err(crossbeam_channel::RecvTimeoutError::Timeout) => {}
            }
        } else if view.is_some() {
            std::thread::sleep(window_wait);
        }
        // Decoded frames: to the sinks now, to the window's queue while it has room.
        while view.as_ref().is_none_or(View::has_room) {
            let Some(out) = decoder.receive()? else { break };
            let taken = sinks.take(out, args)?;
            // The window opens with the header, before any output is written: a display
            // that cannot be used fails before -o has anything.
            if let (true, None, Some(format)) = (args.view, &view, sinks.format) {
                let mut v = View::new(
                    "facecodec decode",
                    format.width,
                    format.height,
                    format.fps_f64(),
                    format.siting,
                );
                v.open().map_err(|e| e.to_string())?;
                view = Some(v);
            }
            if let Some((index, frame)) = taken {
                if let Some(v) = view.as_mut() {
                    v.add(index, frame, last_arrival);
                } else {
                    let now = monotonic_now();
                    output_latency.record(now.saturating_sub(last_arrival));
                    record(&mut timing, index, last_arrival, now);
                }
            }
        }
        // A pipe consumer gets every complete frame now.
        for s in &mut sinks.sinks {
            s.flush()?;
        }
        if facecodec_live::interrupt::interrupted() {
            if listening && call.is_none() {
                return Err(Failure {
                    code: 130,
                    message: NO_CALL_INTERRUPTED.into(),
                });
            }
            let at = *interrupted_at.get_or_insert_with(Instant::now);
            if !from_pipe || at.elapsed() > Duration::from_secs(3) {
                stopped_by = Some(INTERRUPTED.to_string());
                break;
            }
        }
        if let Some(v) = view.as_mut() {
            v.tick(|index, arrived, shown| record(&mut timing, index, arrived, shown))
                .map_err(|e| e.to_string())?;
            if v.closed {
                stopped_by = Some("the window was closed".to_string());
                break;
            }
            if input_done && v.is_idle() {
                break;
            }
        } else if input_done {
            break;
        }
        let frames = sinks.values.len();
        if progress && frames > 0 {
            let t = start.elapsed().as_secs_f64().max(1e-9);
            eprint!("\rdecode: {frames} frames, {:.1} fps   ", frames as f64 / t);
        }
    }
    if stopped_by.is_none() {
        while let Some(out) = decoder.receive()? {
            sinks.take(out, args)?;
        }
    }
    for s in &mut sinks.sinks {
        s.flush()?;
    }
    if let Some(t) = timing.as_mut() {
        t.flush()?;
    }
    if progress {
        eprint!("\r");
    }
    // Stopped by the user, the input is not ended: what was decoded is kept, not damage.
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
        implausible_frames: summary.implausible_frames,
        recalibrations: summary.recalibrations,
        new_references: summary.new_references,
        patches: summary.patches,
        reference_switches: summary.reference_switches,
        refinements: summary.refinements,
        mouth_interiors: summary.mouth_interiors,
        out_of_step: summary.out_of_step,
        face_lost_frames: summary.face_lost_frames,
        decode_fps: frames as f64 / start.elapsed().as_secs_f64().max(1e-9),
        parameter_checksum: format!(
            "{:016x}",
            parameter_checksum(sinks.values.iter().map(|(_, v)| v.as_slice()))
        ),
        frame_psnr_db: quality.as_ref().map(|q| q.frame_psnr_db),
        face_psnr_db: quality.as_ref().and_then(|q| q.face_psnr_db),
        quality,
        latency_packet_to_shown: view.as_ref().and_then(|v| v.latency.summary()),
        latency_packet_to_output: output_latency.summary(),
        shown_frames: view.as_ref().map(|v| v.shown),
        stopped_by: stopped_by.clone(),
        wall_seconds: start.elapsed().as_secs_f64(),
        cpu_seconds: (facecodec_live::cpu_time() - cpu_start).as_secs_f64(),
        call: call.map(|mut c| {
            c.first_frame = first_shown.map(|(i, _)| i);
            c.connect_to_first_frame_s = match (connected_at, first_shown) {
                (Some(a), Some((_, b))) => Some(b.saturating_sub(a).as_secs_f64()),
                _ => None,
            };
            c
        }),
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
    if let Some(p) = stats_path {
        write_json(p, &stats)?;
    }
    if stopped_by.as_deref() == Some(INTERRUPTED) {
        // The output is cut short: a script must not take it for a whole decode.
        return Err(Failure {
            code: 130,
            message: format!("interrupted: the output has the {frames} frames decoded so far"),
        });
    }
    Ok(!summary.damaged())
}

const INTERRUPTED: &str = "interrupted (Ctrl-C)";

/// The input is a pipe or socket (a live sender), not a file: by what it is, not by its
/// name (`decode < file` reads a file, a named FIFO is a pipe).
fn reads_a_pipe(path: Option<&std::path::Path>) -> bool {
    use std::os::unix::fs::FileTypeExt;
    let kind = match path {
        Some(p) if p.as_os_str() != "-" => std::fs::metadata(p).map(|m| m.file_type()),
        _ => std::fs::metadata("/dev/stdin").map(|m| m.file_type()),
    };
    kind.map_or(true, |t| t.is_fifo() || t.is_socket())
}
