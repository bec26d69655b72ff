//! `call`: a two-way facecodec call over one QUIC connection. This side's camera (or a
//! file, played at its frame rate) is encoded and sent; the other side's stream is
//! decoded and shown (--view) or written (-o). One side listens, the other connects;
//! each pins the other's fingerprint.

// Shared with `encode`, which reads every field of it.
#[allow(dead_code)]
#[path = "../encode/capture.rs"]
mod capture;
#[path = "../encode/follow.rs"]
mod follow;

use capture::{Capture, SourcePlan};
use clap::Parser;
use facecodec_cli::{exit_with, load_model, usage, write_json, Failure};
use facecodec_decoder::{Decoder, Output as Decoded};
use facecodec_encoder::calibration::Calibration;
use facecodec_encoder::{EncodeStats, Encoder, EncoderConfig, EncoderOutput, TextureUpdates};
use facecodec_live::camera::CameraOptions;
use facecodec_live::view::View;
use facecodec_live::{interrupt, monotonic_now};
use facecodec_transport::{
    CallPeer, CallSummary, Fingerprint, ListenEvent, PeerOptions, Role, SendReport,
    DEFAULT_REORDER_WINDOW,
};
use facecodec_video::{FrameSink, RawOptions, VideoFormat, Y4mSink};
use follow::{follow_the_call, CALL_MIN_BITRATE_BPS};
use std::path::PathBuf;
use std::time::{Duration, Instant};

const LONG_ABOUT: &str = "\
A two-way facecodec call: this side's camera (--device) or a video file (played at its
frame rate) is encoded and sent over QUIC, and the other side's stream is decoded and
shown in a window (--view) or written as y4m (-o). Both streams share one connection.

One side waits (--listen ADDR:PORT --allow THEIR_FINGERPRINT), the other calls
(--connect HOST:PORT --peer THEIR_FINGERPRINT). Fingerprints come from `call
--fingerprint` on each machine (the identity is made on first use, see --key). The call
ends when either side hangs up (Ctrl-C, closing the window, the end of a file): the
other side is told and ends too.";

const AFTER_LONG_HELP: &str = "\
Two machines, alice (192.0.2.10) and bob:
  alice$ call --fingerprint                     # prints sha256:AAAA…
  bob$   call --fingerprint                     # prints sha256:BBBB…
  alice$ call --device /dev/video0 --view --listen 0.0.0.0:4433 --allow sha256:BBBB…
  bob$   call --device /dev/video0 --view --connect 192.0.2.10:4433 --peer sha256:AAAA…
The listening side needs UDP port 4433 open to the other.

On one machine, two files instead of cameras:
  call a.y4m -o a_saw.y4m --listen 127.0.0.1:4433 --allow sha256:BBBB… --key a.key
  call b.y4m -o b_saw.y4m --connect 127.0.0.1:4433 --peer sha256:AAAA… --key b.key

--stats writes JSON: what this side sent (the encoder's figures and the transport's),
and what it received (frames, concealed frames, the call's losses).

Exit status: 0 a clean call, 1 a failure or damage (what was received is kept),
2 bad options, 130 ended by Ctrl-C before the other side's stream ended.";

#[derive(Debug, Parser)]
#[command(name = "call", version, about = "A two-way facecodec call over QUIC", long_about = LONG_ABOUT, after_long_help = AFTER_LONG_HELP)]
struct Args {
    /// This side's video (.y4m or raw .yuv), played at its frame rate; or --device.
    input: Option<String>,
    /// This side's camera (V4L2), at 640x480 and 30 fps or its nearest mode.
    #[arg(long, value_name = "PATH", conflicts_with = "input")]
    device: Option<String>,
    /// Wait for the other side on ADDR:PORT (port 0: any free one; printed as
    /// `listening on ADDR:PORT`).
    #[arg(
        long,
        value_name = "ADDR:PORT",
        conflicts_with = "connect",
        requires = "allow"
    )]
    listen: Option<String>,
    /// The fingerprint of the side that may call in (repeatable).
    #[arg(long, value_name = "sha256:HEX", value_parser = facecodec_cli::fingerprint)]
    allow: Vec<Fingerprint>,
    /// Call the side listening at HOST:PORT.
    #[arg(long, value_name = "HOST:PORT", requires = "peer")]
    connect: Option<String>,
    /// The listening side's fingerprint: any other is refused.
    #[arg(long, value_name = "sha256:HEX", value_parser = facecodec_cli::fingerprint)]
    peer: Option<Fingerprint>,
    /// Seconds to keep trying to reach the other side.
    #[arg(long, default_value = "10", value_name = "S")]
    connect_timeout: f64,
    /// Target bit rate of this side's stream, bit/s (300-2000 by design).
    #[arg(short, long, default_value = "1000", value_name = "B")]
    bitrate: f64,
    /// Calibration JSON (from `encode --write-calibration`) instead of fitting the face.
    #[arg(long, value_name = "FILE")]
    calibration: Option<PathBuf>,
    /// Shows the other side in a window.
    #[arg(long)]
    view: bool,
    /// Writes the other side's video (y4m).
    #[arg(short, long, value_name = "RECEIVED.y4m")]
    output: Option<PathBuf>,
    /// Frame size of raw input (WxH, qcif, cif; default from the file name).
    #[arg(long, value_name = "WxH")]
    size: Option<String>,
    #[command(flatten)]
    identity: facecodec_cli::IdentityArgs,
    #[command(flatten)]
    common: facecodec_cli::CommonArgs,
}

#[derive(serde::Serialize)]
struct CallStats {
    sent: Option<EncodeStats>,
    transport: Option<SendReport>,
    /// Frames of this side dropped because analysis fell behind.
    dropped_frames: u64,
    received_frames: u64,
    received_first_frame: Option<u64>,
    concealed_frames: u64,
    lost_datagrams: u64,
    call: Option<CallSummary>,
    wall_seconds: f64,
    cpu_seconds: f64,
}

fn main() {
    let args = Args::parse();
    exit_with("call", run(&args));
}

fn run(args: &Args) -> Result<bool, Failure> {
    if args.identity.fingerprint {
        args.identity.print_fingerprint("call")?;
        return Ok(true);
    }
    let role = match (&args.listen, &args.connect) {
        (Some(l), None) => {
            use std::net::ToSocketAddrs;
            let addr = l
                .to_socket_addrs()
                .map_err(|e| usage(format!("--listen {l}: {e}")))?
                .next()
                .ok_or_else(|| usage(format!("--listen {l}: no address")))?;
            Role::Listen(addr)
        }
        (None, Some(c)) => Role::Connect(c.clone()),
        _ => return Err(usage(
            "say which side this is: --listen ADDR:PORT --allow … or --connect HOST:PORT --peer …",
        )),
    };
    if args.input.is_none() && args.device.is_none() {
        return Err(usage(
            "give this side's video: a file, or --device /dev/video0",
        ));
    }
    if args.output.is_none() && !args.view {
        return Err(usage(
            "give -o RECEIVED.y4m or --view: where the other side goes",
        ));
    }
    let model = load_model(args.common.model.as_deref())?;
    if args.view {
        facecodec_live::window::check_display().map_err(usage)?;
    }
    let identity = args.identity.load("call")?;
    let fingerprint = identity.fingerprint();
    let peers = match &role {
        Role::Listen(_) => args.allow.clone(),
        Role::Connect(_) => args.peer.into_iter().collect(),
    };
    let peer = CallPeer::start(
        PeerOptions {
            role,
            identity,
            peers,
            connect_timeout: Duration::from_secs_f64(args.connect_timeout.max(0.1)),
            bitrate_bps: args.bitrate,
            min_bitrate_bps: CALL_MIN_BITRATE_BPS.min(args.bitrate),
            reorder_window: DEFAULT_REORDER_WINDOW,
        },
        monotonic_now,
    )?;
    if let Some(a) = peer.local_addr {
        eprintln!("call: listening on {a} (this side is {fingerprint})");
    }
    let plan = match &args.device {
        Some(path) => SourcePlan::Camera {
            path: path.clone(),
            options: CameraOptions::default(),
        },
        None => SourcePlan::File {
            path: args.input.clone().unwrap_or_default(),
            raw: RawOptions {
                size: args
                    .size
                    .as_deref()
                    .map(facecodec_video::parse_size)
                    .transpose()
                    .map_err(usage)?,
                fps: (30, 1),
            },
            realtime: true,
        },
    };
    let capture = Capture::start(plan, 8)?;
    interrupt::install();
    let format = capture.opened.format;
    if let (Some((mode, _)), false) = (&capture.opened.camera, args.common.quiet) {
        eprintln!("call: camera {mode}");
    }
    let mut config = EncoderConfig::new(format);
    config.bitrate_bps = args.bitrate;
    config.backfill_before_face = false;
    // No texture patches over a call by default: a receiver that loses a patched frame
    // draws from the start-up texture until the restart its loss report brings (SPEC
    // §4.8), and at 20 % loss that cost more than the patches bring (README, Calls).
    config.texture_updates = TextureUpdates::off();
    // As `encode --send`: see `EncoderConfig::mouth_colour`.
    config.mouth_colour = false;
    if let Some(p) = &args.calibration {
        config.calibration = Some(
            Calibration::read(p, &model)
                .map_err(|e| format!("calibration {}: {e}", p.display()))?,
        );
    }
    let mut encoder = Encoder::new(model.clone(), config)?;
    encoder.prepare()?;
    let mut decoder = Decoder::for_packets(model);
    let start = Instant::now();
    let cpu_start = facecodec_live::cpu_time();
    let sender_events = peer.sender_events();
    let incoming = peer.incoming();
    let mut received = Received::new(args);
    let mut our_stream_ended = false;
    let mut their_stream_ended = false;
    let mut call_summary = None;
    let mut interrupted = false;
    let mut failure: Option<Failure> = None;
    loop {
        // This side: the next captured frame, if one is there.
        if !our_stream_ended {
            match capture.frames.recv_timeout(Duration::from_millis(5)) {
                Ok(Some(c)) => {
                    let sent = match c.time {
                        Some(t) => encoder.send_frame_at(c.frame, t),
                        None => encoder.send_frame(c.frame),
                    };
                    if let Err(e) = sent {
                        failure = Some(e.into());
                        our_stream_ended = true;
                    }
                    if !follow_the_call(&mut encoder, &sender_events, "call", args.common.quiet) {
                        our_stream_ended = true;
                    }
                    while let Some(o) = encoder.receive() {
                        match o {
                            EncoderOutput::Packet(p) => {
                                peer.send(p.data, p.reliable);
                            }
                            EncoderOutput::Notice(n) if !args.common.quiet => {
                                eprintln!("call: {n}")
                            }
                            _ => {}
                        }
                    }
                }
                Ok(None) => {}
                Err(_) => our_stream_ended = true, // the file ended, or the camera failed
            }
            if our_stream_ended || interrupt::interrupted() || received.closed() {
                interrupted |= interrupt::interrupted();
                our_stream_ended = true;
                if encoder.flush().is_ok() {
                    while let Some(p) = encoder.receive_packet() {
                        peer.send(p.data, p.reliable);
                    }
                }
                peer.end_stream();
            }
        } else {
            std::thread::sleep(Duration::from_millis(5));
        }
        // The other side. The call's thread gone (a refusal, no answer, the other side
        // not ending its stream in time) ends it as well.
        loop {
            let event = match incoming.try_recv() {
                Ok(e) => e,
                Err(crossbeam_channel::TryRecvError::Empty) => break,
                Err(crossbeam_channel::TryRecvError::Disconnected) => {
                    if !their_stream_ended {
                        their_stream_ended = true;
                        decoder.end_of_input();
                    }
                    break;
                }
            };
            match event {
                ListenEvent::CallStarted { from, peer, join } => {
                    if !args.common.quiet {
                        eprintln!("call: talking with {from} ({peer})");
                    }
                    if join {
                        decoder.join();
                    }
                }
                ListenEvent::Packet { data, arrived } => {
                    received.arrived(arrived, data.len());
                    decoder.send_packet(&data);
                }
                ListenEvent::Lost { count, .. } => received.lost += count,
                ListenEvent::Refused {
                    from,
                    fingerprint,
                    why,
                } => eprintln!(
                    "call: refused {from} ({}): {why}; still waiting",
                    fingerprint.map_or("no certificate".into(), |f| f.to_string())
                ),
                ListenEvent::RefusedByPeer { from, why } => eprintln!(
                    "call: {from} refused this side's certificate (it expects another \
                     fingerprint: check its --peer) ({why}); still waiting"
                ),
                ListenEvent::AttemptFailed { from, why } => {
                    eprintln!(
                        "call: a connection attempt from {from} failed ({why}); still waiting"
                    )
                }
                ListenEvent::CallEnded(s) => {
                    if !args.common.quiet {
                        eprintln!("call: the other side's stream ended ({})", s.why);
                    }
                    call_summary = Some(s);
                    their_stream_ended = true;
                    decoder.end_of_input();
                }
                _ => {}
            }
        }
        while let Some(out) = decoder.receive()? {
            received.take(out)?;
        }
        received.tick()?;
        if their_stream_ended && !our_stream_ended {
            // They hung up: so do we.
            our_stream_ended = true;
            if encoder.flush().is_ok() {
                while let Some(p) = encoder.receive_packet() {
                    peer.send(p.data, p.reliable);
                }
            }
            peer.end_stream();
        }
        if our_stream_ended && their_stream_ended {
            break;
        }
        // After a Ctrl-C the other side is told (our Bye) and hangs up too; a second
        // Ctrl-C stops at once (`interrupt`).
    }
    let (dropped, ended) = capture.finish();
    let source_error = match ended {
        Ok(e) => e.error.map(|f| f.message),
        Err(f) => Some(f.message),
    };
    if let Some(e) = &source_error {
        eprintln!("call: this side's video: {e}");
    }
    let (transport, summary) = peer.finish()?;
    let call_summary = call_summary.or(summary);
    let clean = call_summary.as_ref().is_some_and(|s| s.clean) && !decoder.summary().damaged();
    let stats = CallStats {
        sent: encoder.stats(),
        transport: Some(transport),
        dropped_frames: dropped,
        received_frames: received.frames,
        received_first_frame: received.first,
        concealed_frames: decoder.summary().concealed_frames,
        lost_datagrams: received.lost,
        call: call_summary,
        wall_seconds: start.elapsed().as_secs_f64(),
        cpu_seconds: (facecodec_live::cpu_time() - cpu_start).as_secs_f64(),
    };
    received.finish()?;
    if !args.common.quiet {
        eprintln!(
            "call: sent {} frames; received {} frames ({} concealed, {} datagrams lost)",
            stats.sent.as_ref().map_or(0, |s| s.frames),
            stats.received_frames,
            stats.concealed_frames,
            stats.lost_datagrams
        );
    }
    if let Some(p) = &args.common.stats {
        write_json(p, &stats)?;
    }
    if let Some(f) = failure {
        return Err(f);
    }
    if interrupted && !their_stream_ended {
        return Err(Failure {
            code: 130,
            message: "hung up (Ctrl-C)".into(),
        });
    }
    Ok(clean)
}

/// The other side's video: the window and/or the y4m file, opened at its header.
struct Received {
    output: Option<PathBuf>,
    view_wanted: bool,
    view: Option<View>,
    sink: Option<Box<dyn FrameSink>>,
    format: Option<VideoFormat>,
    frames: u64,
    first: Option<u64>,
    lost: u64,
    last_arrival: Duration,
}

impl Received {
    fn new(args: &Args) -> Received {
        Received {
            output: args.output.clone(),
            view_wanted: args.view,
            view: None,
            sink: None,
            format: None,
            frames: 0,
            first: None,
            lost: 0,
            last_arrival: Duration::ZERO,
        }
    }

    fn arrived(&mut self, at: Duration, bytes: usize) {
        self.last_arrival = at;
        if let Some(v) = self.view.as_mut() {
            v.bytes_arrived(at, bytes);
        }
    }

    fn take(&mut self, out: Decoded) -> Result<(), Failure> {
        match out {
            Decoded::Header(h) => {
                let format = facecodec_cli::video_format(&h);
                self.format = Some(format);
                if self.view_wanted && self.view.is_none() {
                    let mut v = View::new(
                        "facecodec call",
                        format.width,
                        format.height,
                        format.fps_f64(),
                        format.siting,
                    );
                    v.open().map_err(|e| e.to_string())?;
                    self.view = Some(v);
                }
            }
            Decoded::Frame(f) => {
                if let (None, Some(p), Some(format)) = (&self.sink, &self.output, &self.format) {
                    let file = std::fs::File::create(p)
                        .map_err(|e| format!("cannot create {}: {e}", p.display()))?;
                    self.sink = Some(Box::new(Y4mSink::new(
                        std::io::BufWriter::new(file),
                        format,
                    )?));
                }
                if let Some(s) = self.sink.as_mut() {
                    s.write_frame(f.index, &f.frame)?;
                }
                self.first.get_or_insert(f.index);
                self.frames += 1;
                if let Some(v) = self.view.as_mut() {
                    v.add(f.index, f.frame, self.last_arrival);
                }
            }
            Decoded::Notice(n) => eprintln!("call: received: {n}"),
        }
        Ok(())
    }

    fn tick(&mut self) -> Result<(), Failure> {
        if let Some(v) = self.view.as_mut() {
            v.tick(|_, _, _| {}).map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    fn closed(&self) -> bool {
        self.view.as_ref().is_some_and(|v| v.closed)
    }

    fn finish(&mut self) -> Result<(), Failure> {
        if let Some(s) = self.sink.as_mut() {
            s.flush()?;
        }
        Ok(())
    }
}
