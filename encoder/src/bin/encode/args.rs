//! The command line of `encode`: its options and its help.

use clap::Parser;
use facecodec_encoder::{MAX_BITRATE_BPS, MIN_BITRATE_BPS};
use std::path::PathBuf;

const LONG_ABOUT: &str = "\
Encodes a talking-head video into a facecodec stream of a few hundred bit/s.

The first frame with a face is calibrated (Candide-3 fitted to it, automatically or from
--calibration) and sent once as the reference texture (about 3 KB at QCIF, 8 KB at CIF
and above); then every frame's head pose and facial animation units are estimated by
optical flow and sent, quantised and arithmetic-coded, under a rate control that holds
--bitrate over every 2-s window. The decoder (`decode`) animates the model textured
with the reference frame.

What the rate means: --bitrate counts everything after the start-up texture. On a short
clip the texture dominates the total (a 1-s QCIF clip at 1000 bit/s is about 26 kbit/s
in all); over a call it is paid once (a minute at 1000 bit/s: about 1.4 kbit/s in all).

Input: a .y4m file, a raw planar 4:2:0 (I420) .yuv file, or '-' / nothing for stdin
(y4m or raw, recognised by the YUV4MPEG2 signature), or a camera (--device; see
--list-devices). Raw input needs a frame size:
--size WxH, or a token of the file name such as 'qcif' (176x144), 'cif' (352x288) or
'320x240' (carphone_qcif.yuv is 176x144). Output: the stream, to -o or stdout (never a
terminal). A one-line summary goes to stderr (-q: none).";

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
  ffmpeg -i in.y4m -f rawvideo -pix_fmt yuv420p carphone_qcif.yuv    # make a raw file
  encode --list-devices                                               # cameras and modes
  encode --device /dev/video0 | decode --view                         # a call on one machine
  encode --device /dev/video0 --device-size 1280x720 --view -o call.fcdc
  encode talk.y4m --realtime --low-delay | decode --view              # a file as if live
  encode --fingerprint                                                # this sender's identity
  encode --device /dev/video0 --send peer.example:4433 --peer sha256:…  # a call over QUIC

Live: --device /dev/video0 captures a V4L2 camera (the mode nearest --device-size
and --device-fps, 640x480 at 30 fps by default; wide frames are halved or more for
analysis, see --downscale); --realtime plays a file at its frame rate as a camera
would. Capture, analysis and output run on their own threads; from a live source,
when analysis falls behind, the oldest waiting frame is dropped (counted; the
decoder shows a skipped frame), while a file waits. A frame waits in the encoder until its packet is full (--packet-
interval; --low-delay for short packets at some bits' cost). Ctrl-C ends the stream
cleanly (a second Ctrl-C at once). --view shows the input with the tracked mesh.

Calls: --send HOST:PORT sends the stream over QUIC (TLS 1.3, no plaintext mode) to
`decode --listen`: the Header and textures on a reliable stream, the parameter packets
as datagrams; a lost one is answered with a Refresh at once. Both sides have an
identity (--key, made on first use) and pin each other by fingerprint: the sender
refuses any receiver but --peer, the receiver any sender not in its --allow list. A
receiver that starts late (or restarts) picks the call up at the next Refresh.

--stats writes JSON (one object, newline-terminated): frames, header_bytes,
texture_bytes (the start-up texture), parameter_bits, parameter_bitrate_bps,
total_bytes, total_bitrate_bps (all bytes over the duration), after_texture_bitrate_bps,
the rate controller's figures (coded/skipped frames, mean q, largest 2-s window),
texture patches, mouth_interiors (the open mouth's colours sent, SPEC §4.9) and
tracking; live runs add live: frames dropped, latency from capture to packet out
(mean, 95th percentile, max), CPU and wall time, resident memory.

Exit status: 0 done, 1 the input or an output failed (one line says why), 2 bad
options.";

/// Parses `on` or `off`.
fn on_off(text: &str) -> Result<bool, String> {
    match text.trim() {
        "on" => Ok(true),
        "off" => Ok(false),
        other => Err(format!("{other:?} is neither on nor off")),
    }
}

/// Parses `--bitrate`: a number of bit/s the rate control can hold.
fn bitrate(text: &str) -> Result<f64, String> {
    let v: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a number of bit/s (e.g. 600)"))?;
    if !(v.is_finite() && (MIN_BITRATE_BPS..=MAX_BITRATE_BPS).contains(&v)) {
        return Err(format!(
            "{text} bit/s cannot be met: the encoder holds {MIN_BITRATE_BPS}..{MAX_BITRATE_BPS} \
             bit/s (designed for 300-2000)"
        ));
    }
    Ok(v)
}

#[derive(Debug, Parser)]
#[command(name = "encode", version, about = "Encode a face video into a facecodec stream", long_about = LONG_ABOUT, after_long_help = AFTER_LONG_HELP)]
pub struct Args {
    /// Input video: .y4m, raw 4:2:0 .yuv, or '-' for stdin (the default).
    pub input: Option<String>,
    /// Output stream file ('-' or absent: stdout, which must not be a terminal).
    #[arg(short, long, value_name = "OUTPUT")]
    pub output: Option<PathBuf>,
    /// Target bit rate after the start-up texture, bit/s (200-100000; designed for
    /// 300-2000).
    #[arg(short, long, default_value = "1000", value_name = "B",
          value_parser = bitrate, allow_negative_numbers = true)]
    pub bitrate: f64,
    /// Frame size of raw input: WxH, qcif, cif, sqcif or 4cif (default: from the file name).
    #[arg(long, value_name = "WxH")]
    pub size: Option<String>,
    /// Frame rate of raw input: 30, 29.97, 30000/1001 (y4m carries its own).
    #[arg(long, default_value = "30", value_name = "F")]
    pub fps: String,
    /// Calibration JSON (from --write-calibration) instead of fitting the first frame.
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
    /// Writes the calibration used (JSON) to FILE.
    #[arg(long, value_name = "FILE")]
    pub write_calibration: Option<PathBuf>,
    /// Writes one PNG per frame with the tracked mesh drawn on the input (frameNNNN.png).
    #[arg(long, value_name = "DIR")]
    pub overlay: Option<PathBuf>,
    /// JPEG quality of the reference texture, 1-100 (default: the highest quality that
    /// fits 3 KB at QCIF, scaled with the frame area, at most 8 KB).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=100), value_name = "Q")]
    pub texture_quality: Option<u8>,
    /// Share of the start-up texture's budget that refines the face, 0-0.9 (SPEC
    /// §4.2.2: the JPEG of the whole frame gets the rest, the face's box a finer
    /// residual); 0 spends it all on the JPEG. Unused with --texture-quality.
    #[arg(long, value_name = "S", default_value_t = facecodec_encoder::DEFAULT_TEXTURE_FACE_SHARE)]
    pub texture_face_share: f64,
    /// Share of the rate above 300 bit/s spent on texture patches (what the warp of the
    /// start-up texture cannot show: an open mouth, a turned head, a hand gone), 0-0.9;
    /// 0 sends none; the parameters get the rest (SPEC §6.2). Default 0.6 for a file or
    /// pipe, 0 with --send: a receiver that loses a patched frame draws from the start-up
    /// texture until the restart its loss report brings (SPEC §4.8); on a clean path
    /// patches are worth 2.3 dB, at 20 % loss they cost 1.9 dB (README, Calls).
    #[arg(long, value_name = "S")]
    pub texture_share: Option<f64>,
    /// Sends the colour of an open mouth's interior as the frames show it (SPEC §4.9,
    /// a few 8-10-byte packets; without it an open mouth the start-up texture cannot
    /// show is drawn dark): on or off.
    /// Default on for a file or pipe, off with --send: a call at 20 % loss keeps none of
    /// the 0.57 dB it gives a loss-free one (README, Calls).
    #[arg(long, value_name = "on|off", value_parser = on_off)]
    pub mouth_colour: Option<bool>,
    /// Captures this V4L2 camera (e.g. /dev/video0) instead of reading a file.
    #[arg(long, value_name = "PATH", conflicts_with = "input")]
    pub device: Option<String>,
    /// Lists the cameras (or the one --device names) with their formats, sizes and rates.
    #[arg(long)]
    pub list_devices: bool,
    /// Camera size to ask for, WxH (default 640x480; the nearest the camera offers is
    /// used and reported).
    #[arg(long, value_name = "WxH", requires = "device")]
    pub device_size: Option<String>,
    /// Camera frame rate to ask for (default 30; the nearest offered is used).
    #[arg(long, value_name = "F", requires = "device")]
    pub device_fps: Option<String>,
    /// Camera pixel format to use: YUYV, UYVY, NV12, NV21, YU12, YV12 or MJPG (default:
    /// the cheapest the camera offers in the chosen size and rate).
    #[arg(long, value_name = "FOURCC", requires = "device")]
    pub device_format: Option<String>,
    /// Downscales camera frames by this factor before analysis and coding (default: the
    /// smallest that makes them at most 352 pixels wide; 1: none).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(1..=16), requires = "device")]
    pub downscale: Option<u8>,
    /// Delivers the frames of a file at their frame rate, as a camera would (the live
    /// pipeline, without a camera).
    #[arg(long, conflicts_with = "device")]
    pub realtime: bool,
    /// Seconds of frames per parameter packet (default: by the rate, 1 s below 500 bit/s,
    /// 0.5 s up to 1200, 0.25 s above). The longest a frame waits in the encoder.
    #[arg(long, value_name = "S", conflicts_with = "low_delay")]
    pub packet_interval: Option<f64>,
    /// Short packets for a live call: one every 0.1 s, each ending in a coded frame (so
    /// that no frame waits for the next packet). The framing comes out of the --bitrate
    /// budget: coarser parameters.
    #[arg(long)]
    pub low_delay: bool,
    /// Shows the input with the tracked mesh in a window (needs a display).
    #[arg(long)]
    pub view: bool,
    /// Frames that may wait for analysis in a live run before the oldest is dropped.
    #[arg(long, default_value = "8", value_name = "N", value_parser = clap::value_parser!(u16).range(1..=300))]
    pub queue_frames: u16,
    /// Writes per-frame times on CLOCK_MONOTONIC, CSV `frame,captured_ns,sent_ns` (join
    /// with decode --timing for the latency from capture to shown).
    #[arg(long, value_name = "FILE")]
    pub timing: Option<PathBuf>,
    /// Sends the stream over QUIC to a receiver (`decode --listen`) at HOST:PORT instead
    /// of writing it; a file is then played at its frame rate (as --realtime).
    #[arg(
        long,
        value_name = "HOST:PORT",
        conflicts_with = "output",
        requires = "peer"
    )]
    pub send: Option<String>,
    /// The receiver's fingerprint (what its `decode --fingerprint` prints): any other
    /// certificate is refused.
    #[arg(long, value_name = "sha256:HEX", value_parser = facecodec_cli::fingerprint, requires = "send")]
    pub peer: Option<facecodec_transport::Fingerprint>,
    /// Seconds to keep trying to reach the receiver before giving up (a connection that
    /// drops later is retried as long as the call goes on).
    #[arg(long, default_value = "10", value_name = "S", requires = "send")]
    pub connect_timeout: f64,
    #[command(flatten)]
    pub identity: facecodec_cli::IdentityArgs,
    /// Test hook: sleeps this many milliseconds per frame in analysis (an overloaded
    /// machine).
    #[arg(long, hide = true, value_name = "MS")]
    pub test_slow_analysis_ms: Option<u64>,
    #[command(flatten)]
    pub common: facecodec_cli::CommonArgs,
}

/// The packet interval of `--low-delay`, seconds.
pub const LOW_DELAY_INTERVAL_S: f64 = 0.1;
