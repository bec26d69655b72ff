//! The command line of `decode`: its options and its help.

use clap::Parser;
use std::path::PathBuf;

const LONG_ABOUT: &str = "\
Decodes a facecodec stream into video: the Candide-3 face model, textured with the
reference frame carried in the stream, is animated with the decoded head pose and
animation units, frame by frame.

Input: a stream file, or '-' / nothing for stdin; it is decoded incrementally, so the
decoder can sit at the end of a pipe. Output: y4m (to -o or stdout) with the input's frame
count, size, frame rate, pixel aspect and chroma siting as carried in the stream header,
and/or one PNG per frame with --png DIR. An output file appears only once there is a
frame to write. A one-line summary goes to stderr (-q: none).

Damage is not fatal: a corrupt packet mid-stream is skipped, the frames it carried are
concealed, a line on stderr says so, and what decoded is kept (exit status 1). A stream
with a texture and no parameters shows the texture. Fatal (exit 1, one line on stderr,
no output): input that is not a facecodec stream, a stream made with another face
model, a stream with nothing to show (cut before its texture).";

const AFTER_LONG_HELP: &str = "\
Examples:
  decode clip.fcdc -o clip.y4m
  encode carphone_qcif.yuv | decode > out.y4m
  decode clip.fcdc --png frames/                         # frames/frame0000.png ...
  decode clip.fcdc -o out.y4m --reference clip.y4m --stats stats.json
  decode clip.fcdc -o out.y4m --reference clip_qcif.yuv  # raw: size from the name or the stream
  decode clip.fcdc --model my_candide.wfm -o out.y4m     # the encoder's --model file
  decode clip.fcdc -o out.y4m --parameters shown.csv     # per-frame head pose and AUs
  encode --device /dev/video0 | decode --view            # a live call on one machine
  decode clip.fcdc --view -o out.y4m                     # watch it and keep it
  decode --fingerprint                                   # this receiver's identity
  decode --listen 0.0.0.0:4433 --allow sha256:… --view   # take a call over QUIC

--view shows the frames in a window at their presentation times (a frame interval
apart; the first frame of each packet as it arrives), scaled up for small sizes, with
the bit rate, frame rate and latency in the title. Closing the window (or Escape) ends
the decode cleanly; every other output still gets what was decoded. It needs a display
(DISPLAY or WAYLAND_DISPLAY; on a server, xvfb-run).

--listen ADDR:PORT takes a call from `encode --send` over QUIC (TLS 1.3 with pinned
certificates both ways): only senders given with --allow get in (--key is this side's
identity, made on first use; `decode --fingerprint` prints it for the sender's --peer).
Lost datagrams are concealed and reported to the sender, which answers with a Refresh
at once. A receiver that starts while the call is under way begins at the next Refresh
(the output then starts at that frame). The decode ends when the call does.

--stats writes JSON (one object, newline-terminated): frames, concealed frames, damage
reports, decode speed, a checksum of the decoded parameters, and with --reference
ORIGINAL the quality of every frame: frame_psnr_db (mean Y-PSNR over the frame) and
face_psnr_db (mean Y-PSNR inside the face oval of the 468-point mesh found on the
original frame, over the frames with a face, frame 0 included), each frame capped at
99 dB. A reference that does not match the stream (another size, fewer frames, another
video) is reported and its figures left out; the video is decoded all the same.

Exit status: 0 a clean stream decoded, 1 damage (output kept) or no stream (no output),
2 bad options, 130 stopped by Ctrl-C before the input ended (output kept, cut short;
reading a pipe, decode first reads on for up to 3 s until the sender closes it).";

#[derive(Debug, Parser)]
#[command(name = "decode", version, about = "Decode a facecodec stream into y4m or PNG frames", long_about = LONG_ABOUT, after_long_help = AFTER_LONG_HELP)]
pub struct Args {
    /// The stream ('-' or absent: stdin).
    pub input: Option<PathBuf>,
    /// Output y4m ('-' or absent: stdout, unless --png is given).
    #[arg(short, long, value_name = "OUTPUT.y4m")]
    pub output: Option<PathBuf>,
    /// Writes every frame as DIR/frameNNNN.png.
    #[arg(long, value_name = "DIR")]
    pub png: Option<PathBuf>,
    /// The original video (.y4m, or raw .yuv sized by its name or the stream), for PSNR
    /// in the summary and --stats.
    #[arg(long, value_name = "ORIGINAL")]
    pub reference: Option<PathBuf>,
    /// Shows the decoded frames in a window, at their presentation times.
    #[arg(long)]
    pub view: bool,
    /// Waits for a sender (`encode --send`) on ADDR:PORT (port 0: any free one; the
    /// address is printed as `listening on ADDR:PORT`) and decodes its call instead of
    /// reading a stream; ends when the call ends.
    #[arg(long, value_name = "ADDR:PORT", conflicts_with = "input")]
    pub listen: Option<String>,
    /// A sender's fingerprint (its `encode --fingerprint`) that may call; repeatable.
    /// Any other sender is refused, and the listener goes on waiting.
    #[arg(long, value_name = "sha256:HEX", value_parser = facecodec_cli::fingerprint, requires = "listen")]
    pub allow: Vec<facecodec_transport::Fingerprint>,
    /// Serves one call after another (-o FILE: the second call goes to FILE-2.y4m, and
    /// so on; --stats likewise) until Ctrl-C.
    #[arg(long, requires = "listen")]
    pub keep_listening: bool,
    /// Milliseconds a missing datagram is waited for before it is taken as lost.
    #[arg(long, default_value = "60", value_name = "MS", requires = "listen")]
    pub reorder_ms: u64,
    #[command(flatten)]
    pub identity: facecodec_cli::IdentityArgs,
    /// Writes per-frame times on CLOCK_MONOTONIC, CSV `frame,arrived_ns,shown_ns`
    /// (shown: put on screen with --view, else written out); join with encode --timing.
    #[arg(long, value_name = "FILE")]
    pub timing: Option<PathBuf>,
    #[command(flatten)]
    pub common: facecodec_cli::CommonArgs,
}
