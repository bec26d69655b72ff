//! `encode`: a face video (y4m, raw 4:2:0 or a V4L2 camera) → a facecodec stream.
//! Argument parsing, the source on its capture thread ([`capture`]), the library's
//! [`Encoder`] on this thread, the stream written by an output thread ([`output`]),
//! progress, a preview window.

mod args;
mod capture;
mod follow;
mod output;
mod report;

use args::{Args, LOW_DELAY_INTERVAL_S};
use capture::{Capture, SourcePlan};
use clap::Parser;
use facecodec_cli::{
    exit_with, hint_if_stdin_is_a_terminal, load_model, usage, write_json, Failure, Output,
};
use facecodec_encoder::calibration::Calibration;
use facecodec_encoder::{
    EncodeStats, Encoder, EncoderConfig, EncoderError, EncoderOutput, TextureUpdates,
};
use facecodec_live::camera::{describe, device_paths, CameraOptions};
use facecodec_live::latency::LatencySummary;
use facecodec_live::modes::ModeRequest;
use facecodec_live::window::PreviewWindow;
use facecodec_live::{interrupt, PixelFormat};
use facecodec_transport::{CallSender, SendOptions, SendReport};
use facecodec_video::{parse_rate, parse_size, RawOptions};
use follow::{follow_the_call, CALL_MIN_BITRATE_BPS};
use output::{Destination, OutputThread, Sent};
use report::{summary, Overlay};
use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

fn main() {
    let args = Args::parse();
    exit_with("encode", run(&args).map(|()| true));
}

/// `--stats`: the library's figures and, for live runs, the live ones.
#[derive(serde::Serialize)]
struct Stats {
    #[serde(flatten)]
    encode: EncodeStats,
    #[serde(skip_serializing_if = "Option::is_none")]
    live: Option<LiveStats>,
    /// `--send`: what went over the network.
    #[serde(skip_serializing_if = "Option::is_none")]
    transport: Option<SendReport>,
}

#[derive(serde::Serialize)]
struct LiveStats {
    source: String,
    /// Frames captured, and dropped because analysis fell behind (skipped slots).
    captured_frames: u64,
    dropped_frames: u64,
    driver_dropped_frames: u64,
    /// Camera buffers that could not be a frame (skipped).
    bad_frames: u64,
    queue_frames: usize,
    frames_per_packet: u32,
    packet_interval_s: f64,
    /// From capture to the packet that carries the frame leaving the encoder.
    latency_capture_to_packet: Option<LatencySummary>,
    wall_seconds: f64,
    cpu_seconds: f64,
    cpu_percent_of_one_core: f64,
    peak_resident_mb: f64,
    /// Resident memory one second in and at the end (a bounded queue does not grow).
    resident_mb_after_1s: f64,
    resident_mb_at_end: f64,
}

fn list_devices(args: &Args) -> Result<(), Failure> {
    let paths = match &args.device {
        Some(p) => vec![p.clone()],
        None => device_paths(),
    };
    if paths.is_empty() {
        return Err(Failure::from(
            "no video devices (/dev/video*): no camera is connected, or its driver is not loaded",
        ));
    }
    if args.device.is_some() {
        // One device asked for: not readable is the answer, an error.
        for path in paths {
            println!("{}", describe(&path).map_err(|e| e.to_string())?);
        }
        return Ok(());
    }
    // Every device: one that cannot be read is a line, and the list goes on.
    for path in paths {
        match describe(&path) {
            Ok(info) => println!("{info}"),
            Err(e) => eprintln!("encode: {e}"),
        }
    }
    Ok(())
}

fn plan(args: &Args) -> Result<SourcePlan, Failure> {
    if let Some(path) = &args.device {
        let format = args
            .device_format
            .as_deref()
            .map(|f| {
                let upper = match f.to_ascii_uppercase().as_str() {
                    "I420" | "YUV420" => "YU12".to_string(),
                    "MJPEG" => "MJPG".to_string(),
                    other => other.to_string(),
                };
                let code: [u8; 4] = upper.as_bytes().try_into().unwrap_or(*b"????");
                PixelFormat::from_fourcc(code).ok_or_else(|| {
                    usage(format!(
                        "--device-format {f}: expected YUYV, UYVY, NV12, NV21, YU12, YV12 or MJPG"
                    ))
                })
            })
            .transpose()?;
        let fps = args
            .device_fps
            .as_deref()
            .map(|f| parse_rate(f).map(|(n, d)| n as f64 / d as f64))
            .transpose()
            .map_err(usage)?;
        let size = args
            .device_size
            .as_deref()
            .map(parse_size)
            .transpose()
            .map_err(usage)?;
        return Ok(SourcePlan::Camera {
            path: path.clone(),
            options: CameraOptions {
                mode: ModeRequest { size, fps, format },
                downscale: args.downscale.map(usize::from),
            },
        });
    }
    let raw = RawOptions {
        size: args
            .size
            .as_deref()
            .map(parse_size)
            .transpose()
            .map_err(usage)?,
        fps: parse_rate(&args.fps).map_err(usage)?,
    };
    let path = args.input.clone().unwrap_or_else(|| "-".into());
    if path == "-" {
        hint_if_stdin_is_a_terminal("encode", "video");
    }
    Ok(SourcePlan::File {
        path,
        raw,
        // A call is live: a file is played at its frame rate.
        realtime: args.realtime || args.send.is_some(),
    })
}

fn run(args: &Args) -> Result<(), Failure> {
    if args.list_devices {
        return list_devices(args);
    }
    if args.identity.fingerprint {
        return args.identity.print_fingerprint("encode");
    }
    let model = load_model(args.common.model.as_deref())?;
    if args.view {
        facecodec_live::window::check_display().map_err(usage)?;
    }
    // A call connects while the source opens and the networks load.
    let (destination, call_events) = match (&args.send, args.peer) {
        (Some(addr), Some(peer)) => {
            if !(args.connect_timeout.is_finite() && args.connect_timeout > 0.0) {
                return Err(usage(
                    "--connect-timeout must be a positive number of seconds",
                ));
            }
            let sender = CallSender::start(SendOptions {
                addr: addr.clone(),
                identity: args.identity.load("encode")?,
                peer,
                connect_timeout: Duration::from_secs_f64(args.connect_timeout),
                bitrate_bps: args.bitrate,
                min_bitrate_bps: CALL_MIN_BITRATE_BPS.min(args.bitrate),
            })?;
            let events = sender.events();
            (Destination::Call(sender), Some(events))
        }
        _ => {
            let out = Output::new(args.output.as_deref(), true, "stream").map_err(usage)?;
            (Destination::Stream(out), None)
        }
    };
    let queue_frames = usize::from(args.queue_frames);
    let capture = Capture::start(plan(args)?, queue_frames)?;
    let live = capture.live;
    if live {
        interrupt::install();
    }
    let format = capture.opened.format;
    if let Some((mode, downscale)) = &capture.opened.camera {
        if !args.common.quiet {
            let scaled = if *downscale > 1 {
                format!(
                    ", analysed at {}x{} (1/{downscale})",
                    format.width, format.height
                )
            } else {
                String::new()
            };
            eprintln!(
                "encode: {}: {mode}{}{scaled}",
                args.device.as_deref().unwrap_or(""),
                if mode.exact_size && mode.exact_rate {
                    ""
                } else {
                    " (the camera's nearest mode)"
                }
            );
        }
    }
    let mut config = EncoderConfig::new(format);
    config.bitrate_bps = args.bitrate;
    config.texture_quality = args.texture_quality;
    config.texture_face_share = args.texture_face_share;
    config.texture_updates.share = args.texture_share.unwrap_or(if args.send.is_some() {
        0.0
    } else {
        TextureUpdates::default().share
    });
    config.mouth_colour = args.mouth_colour.unwrap_or(args.send.is_none());
    config.frame_count = capture.opened.frame_count;
    config.frame_reports = args.common.parameters.is_some() || args.overlay.is_some() || args.view;
    config.packet_interval_s = if args.low_delay {
        Some(LOW_DELAY_INTERVAL_S)
    } else {
        args.packet_interval
    };
    config.anchor_packet_ends = args.low_delay;
    // A camera's stream starts at the face: no burst of copies of the wait before it.
    config.backfill_before_face = args.device.is_none();
    if let Some(p) = &args.calibration {
        let c = Calibration::read(p, &model)
            .map_err(|e| format!("calibration {}: {e}", p.display()))?;
        config.calibration = Some(c);
    }
    let frames_per_packet = config.frames_per_packet();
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
    if live {
        // The networks load before the first frame waits for them.
        encoder.prepare()?;
    }
    // The window opens before the first packet: a display that cannot be used is an
    // error before anything is sent.
    let mut window = if args.view {
        Some(
            PreviewWindow::open("facecodec encode", format.width, format.height)
                .map_err(|e| e.to_string())?,
        )
    } else {
        None
    };
    let writer = OutputThread::start(destination, args.timing.as_deref())?;
    let progress = std::io::stderr().is_terminal() && !args.common.quiet;
    let start = Instant::now();
    let cpu_start = facecodec_live::cpu_time();
    let mut wrote_calibration = false;
    let mut bits = 0u64;
    let mut peak_resident = 0u64;
    let mut resident_after_1s = 0u64;
    let mut last_sampled = u64::MAX;
    // Capture times of the coded slots whose packet has not left yet.
    let mut captured_at: BTreeMap<u64, Duration> = BTreeMap::new();
    let mut window_closed = false;
    let mut failure: Option<Failure> = None;
    // A failure inside the loop (a window, a side file, the output gone) ends it; the
    // stream is then still closed below, so that what was sent stays decodable.
    macro_rules! attempt {
        ($loop:lifetime, $e:expr) => {
            match $e {
                Ok(v) => v,
                Err(e) => {
                    failure = Some(e.into());
                    break $loop;
                }
            }
        };
    }
    'frames: while let Some(c) = capture.frames.recv() {
        if let Some(ms) = args.test_slow_analysis_ms {
            std::thread::sleep(Duration::from_millis(ms));
        }
        let shown = (args.overlay.is_some() || args.view).then(|| c.frame.clone());
        let before = encoder.next_slot();
        let sent = match c.time {
            Some(t) => encoder.send_frame_at(c.frame, t),
            None => encoder.send_frame(c.frame),
        };
        attempt!('frames, sent);
        if let Some(events) = &call_events {
            if !follow_the_call(&mut encoder, events, "encode", args.common.quiet) {
                // The call stopped for good: finish() says why.
                break 'frames;
            }
        }
        for slot in before..encoder.next_slot() {
            captured_at.insert(slot, c.captured);
        }
        if args.view {
            // While the encoder waits for a face, the raw input: the user frames
            // themselves.
            if let (None, Some(w), Some(frame)) = (encoder.header(), window.as_mut(), &shown) {
                attempt!('frames, w.show(frame, format.siting).map_err(|e| e.to_string()));
                w.set_title("facecodec encode: waiting for a face");
                if !w.is_open() {
                    window_closed = true;
                    break 'frames;
                }
            }
        }
        while let Some(o) = encoder.receive() {
            match o {
                EncoderOutput::Packet(p) => {
                    bits += p.data.len() as u64 * 8;
                    if !writer.send(Sent::of(p, &mut captured_at)) {
                        // The output failed (a reader that went away): finish() says how.
                        break 'frames;
                    }
                    if !wrote_calibration {
                        wrote_calibration = true;
                        // The stream opened (its header is on its way): the calibration it
                        // starts from is known.
                        if let (Some(p), Some(c)) =
                            (&args.write_calibration, encoder.initial_calibration())
                        {
                            attempt!('frames, c
                                .write(p)
                                .map_err(|e| format!("cannot write {}: {e}", p.display())));
                        }
                    }
                }
                EncoderOutput::Report(r) => {
                    if let Some(w) = csv.as_mut() {
                        if r.frame == 0 {
                            attempt!('frames, w.write_all(csv_header.as_bytes()));
                        }
                        let row = facecodec_protocol::parameters_csv_row(r.frame, &r.parameters);
                        attempt!('frames, w.write_all(row.as_bytes()));
                    }
                    if let (Some(h), Some(frame)) = (encoder.header(), &shown) {
                        let picture = Overlay {
                            frame,
                            format: &format,
                            model: encoder.model(),
                            camera: &h.camera,
                        };
                        if let Some(dir) = &args.overlay {
                            attempt!('frames, picture.write(dir, r.frame, &r.analysis.state));
                        }
                        if args.view {
                            let Some(w) = window.as_mut() else {
                                break 'frames;
                            };
                            let picture =
                                attempt!('frames, picture.draw_preview(&r.analysis.state));
                            attempt!('frames, w.show_rgb(&picture).map_err(|e| e.to_string()));
                            let params = encoder.stats().map_or(0.0, |s| s.parameter_bitrate_bps);
                            w.set_title(&format!(
                                "facecodec encode: frame {}, parameters {params:.0} bit/s, {} dropped",
                                r.frame,
                                capture.dropped()
                            ));
                            if !w.is_open() {
                                window_closed = true;
                            }
                        }
                    }
                }
                EncoderOutput::Notice(n) => {
                    if !args.common.quiet {
                        eprintln!("encode: {n}")
                    }
                }
            }
        }
        if window_closed {
            break;
        }
        let slot = encoder.next_slot();
        if slot != last_sampled && slot.is_multiple_of(30) {
            last_sampled = slot;
            let now = facecodec_live::resident_bytes().unwrap_or(0);
            peak_resident = peak_resident.max(now);
            if resident_after_1s == 0 && start.elapsed() >= Duration::from_secs(1) {
                resident_after_1s = now;
            }
        }
        let n = encoder.next_slot();
        if progress && n > 0 && n.is_multiple_of(10) {
            eprint!(
                "\rencode: {n} frames, {:.1} fps, {:.0} bit/s{}   ",
                n as f64 / start.elapsed().as_secs_f64().max(1e-9),
                bits as f64 * format.fps_f64() / n as f64,
                if live {
                    format!(", {} dropped", capture.dropped())
                } else {
                    String::new()
                }
            );
        }
    }
    let is_y4m = capture.opened.is_y4m;
    let (dropped, ended) = capture.finish();
    // A source that failed mid-stream (a camera unplugged) still gets a closed stream:
    // what was sent stays decodable. Its error is reported after.
    let (end, source_error) = match ended {
        Ok(e) => (Some(e.end), e.error.map(|f| f.message)),
        Err(f) => (None, Some(f.message)),
    };
    let flushed = encoder.flush();
    let mut stats = match flushed {
        Ok(s) => s,
        Err(e) => {
            let finished = writer.finish();
            if let Err(call_failure) = finished {
                if call_events.is_some() {
                    return Err(call_failure);
                }
            }
            if let Some(m) = source_error {
                return Err(Failure::from(m));
            }
            if let Some(f) = failure {
                return Err(f);
            }
            if window_closed {
                return Err(Failure::from(
                    "the window was closed before a face was found: nothing was sent",
                ));
            }
            if end.as_ref().is_some_and(|e| e.interrupted) {
                return Err(Failure::from(format!(
                    "interrupted before a face was found ({e}): nothing was sent"
                )));
            }
            return Err(match e {
                EncoderError::NoFace { .. } => {
                    let mut message = format!("{e} (or pass --calibration FILE)");
                    if !is_y4m && args.device.is_none() {
                        message += &format!(
                            "; the input is read as raw {}x{} frames: if that is not its size, pass --size WxH",
                            format.width, format.height
                        );
                    }
                    Failure::from(message)
                }
                e => Failure::from(e),
            });
        }
    };
    while let Some(p) = encoder.receive_packet() {
        writer.send(Sent::of(p, &mut captured_at));
    }
    let (latency, transport) = writer.finish()?;
    if let Some(mut w) = csv {
        w.flush()?;
    }
    let wall = start.elapsed().as_secs_f64();
    stats.encode_fps = Some(stats.frames as f64 / wall.max(1e-9));
    if progress {
        eprint!("\r");
    }
    let cpu = (facecodec_live::cpu_time() - cpu_start).as_secs_f64();
    let resident_at_end = facecodec_live::resident_bytes().unwrap_or(0);
    peak_resident = peak_resident.max(resident_at_end);
    let live_stats = live.then(|| LiveStats {
        source: args
            .device
            .clone()
            .map_or_else(|| "file, in real time".into(), |d| format!("camera {d}")),
        captured_frames: end.as_ref().map_or(0, |e| e.frames),
        dropped_frames: dropped,
        driver_dropped_frames: end.as_ref().map_or(0, |e| e.driver_drops),
        bad_frames: end.as_ref().map_or(0, |e| e.bad_frames),
        queue_frames,
        frames_per_packet,
        packet_interval_s: frames_per_packet as f64 / format.fps_f64(),
        latency_capture_to_packet: latency,
        wall_seconds: wall,
        cpu_seconds: cpu,
        cpu_percent_of_one_core: 100.0 * cpu / wall.max(1e-9),
        peak_resident_mb: peak_resident as f64 / 1e6,
        resident_mb_after_1s: resident_after_1s as f64 / 1e6,
        resident_mb_at_end: resident_at_end as f64 / 1e6,
    });
    // A failed source or output: its error is the one line (with what was kept), no
    // summary.
    if !args.common.quiet && source_error.is_none() && failure.is_none() {
        eprintln!("encode: {}", summary(&stats));
        if let Some(l) = &live_stats {
            eprintln!(
                "encode: live: {} frames captured, {} dropped, latency to packet out {}, CPU {:.1} % of a core",
                l.captured_frames,
                l.dropped_frames,
                l.latency_capture_to_packet
                    .map_or("-".into(), |s| s.to_string()),
                l.cpu_percent_of_one_core
            );
        }
        if let Some(t) = &transport {
            eprintln!("encode: call: {}", call_line(t));
        }
        if end.as_ref().is_some_and(|e| e.interrupted) {
            eprintln!("encode: interrupted: the stream was closed cleanly");
        }
    }
    let stats_frames = stats.frames;
    if let Some(p) = &args.common.stats {
        write_json(
            p,
            &Stats {
                encode: stats,
                live: live_stats,
                transport,
            },
        )?;
    }
    if let Some(f) = failure {
        return Err(f);
    }
    match source_error {
        Some(m) => Err(Failure::from(format!(
            "{m}; the stream was closed cleanly after {frames} frames",
            frames = stats_frames
        ))),
        None => Ok(()),
    }
}

/// The call in one line: what went over the network.
fn call_line(t: &SendReport) -> String {
    let s = t.seconds_after_handshake.max(1e-9);
    format!(
        "{} datagrams, {} stream packets, {} refreshes asked for; on the wire after the handshake {:.0} bit/s sent, {:.0} bit/s received ({} connection{})",
        t.datagrams,
        t.stream_packets,
        t.refresh_requests,
        t.wire_after_handshake.bytes_sent as f64 * 8.0 / s,
        t.wire_after_handshake.bytes_received as f64 * 8.0 / s,
        t.connections,
        if t.connections == 1 { "" } else { "s" }
    )
}
