//! The codecs people already use, through the `ffmpeg` on PATH: libaom-av1 at constant
//! quality (one keyframe) and libx264 two-pass at its lowest accepted bit rates. The
//! sequence's own frames go in (as y4m on ffmpeg's stdin, so every codec sees the same
//! pixels), the elementary stream comes out (AV1 low-overhead OBUs, H.264 Annex B: no
//! container bytes counted), and is decoded back and measured on the same face masks.

use crate::original::Original;
use crate::point::{fps, Measure, PointResult};
use crate::row::{Row, AV1, X264};
use crate::{Progress, SweepError};
use facecodec_video::FrameSource;
use facecodec_video::{FileSource, FrameSink, RawOptions, Y4mSink};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// One keyframe: a GOP longer than any sequence.
const ONE_KEYFRAME: &str = "1000000";

/// The ffmpeg found on PATH and which of the two encoders it has.
#[derive(Debug, Clone)]
pub struct Ffmpeg {
    pub av1: bool,
    pub x264: bool,
    /// ffprobe beside it (packet sizes: the keyframe's bytes); without it the start-up
    /// columns stay empty.
    pub ffprobe: bool,
}

/// What a comparison point asks of a codec.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Setting {
    /// libaom-av1 `-crf Q -b:v 0`.
    Av1Crf(u32),
    /// libx264 two-pass at this many kbit/s.
    X264Kbps(u32),
}

impl Setting {
    pub fn codec(&self) -> &'static str {
        match self {
            Setting::Av1Crf(_) => AV1,
            Setting::X264Kbps(_) => X264,
        }
    }

    pub fn label(&self) -> String {
        match self {
            Setting::Av1Crf(q) => format!("crf {q}"),
            Setting::X264Kbps(k) => format!("{k} kbit/s 2-pass"),
        }
    }
}

/// ffmpeg's last few lines of stderr, on one line: its reason is usually the first
/// of the last three.
fn last_lines(stderr: &[u8]) -> String {
    let text = String::from_utf8_lossy(stderr);
    let lines: Vec<&str> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect();
    if lines.is_empty() {
        return "no message".into();
    }
    lines[lines.len().saturating_sub(3)..].join(" / ")
}

impl Ffmpeg {
    /// The ffmpeg on PATH, or the one-line notice that says why there is none to use.
    pub fn find() -> Result<Ffmpeg, String> {
        let out = Command::new("ffmpeg")
            .args(["-hide_banner", "-encoders"])
            .stdin(Stdio::null())
            .output()
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::NotFound => {
                    "no comparison with AV1 and x264: ffmpeg is not on PATH \
                     (Debian: apt-get install ffmpeg)"
                        .to_string()
                }
                _ => format!("no comparison with AV1 and x264: cannot run ffmpeg ({e})"),
            })?;
        if !out.status.success() {
            return Err(format!(
                "no comparison with AV1 and x264: `ffmpeg -encoders` failed ({})",
                last_lines(&out.stderr)
            ));
        }
        let list = String::from_utf8_lossy(&out.stdout);
        let has = |name: &str| {
            list.lines()
                .any(|l| l.split_whitespace().nth(1) == Some(name))
        };
        let ffprobe = Command::new("ffprobe")
            .arg("-version")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        Ok(Ffmpeg {
            av1: has("libaom-av1"),
            x264: has("libx264"),
            ffprobe,
        })
    }

    /// One line for each encoder this ffmpeg lacks.
    pub fn notices(&self) -> Vec<String> {
        let mut n = Vec::new();
        if !self.av1 {
            n.push("ffmpeg has no libaom-av1 encoder: no AV1 points".to_string());
        }
        if !self.x264 {
            n.push("ffmpeg has no libx264 encoder: no x264 points".to_string());
        }
        if !self.ffprobe {
            n.push("no ffprobe: the AV1 and x264 start-up columns stay empty".to_string());
        }
        n
    }

    /// The lowest two-pass rate x264 accepts for `original` (kbit/s), one above what it says
    /// when its second pass is asked for less than its first pass found possible (its
    /// estimate depends on the content, so a first pass over the sequence is run).
    pub fn x264_min_kbps(
        &self,
        original: &Original,
        workdir: &Path,
        progress: &dyn Progress,
    ) -> Result<u32, SweepError> {
        let passlog = workdir.join(format!("{}-pass", unique_stem(original, "probe")));
        let log = passlog.to_string_lossy().into_owned();
        let pass = |pass: &str| {
            let mut a = x264_args("1k", pass, &log);
            a.extend(["-f".into(), "null".into()]);
            a
        };
        let result = encode(original, &pass("1"), Path::new("-"), progress).and_then(|()| {
            match encode(original, &pass("2"), Path::new("-"), progress) {
                // 1 kbit/s accepted: that is the lowest asked for.
                Ok(()) => Ok(1),
                // "requested bitrate is too low. estimated minimum is 4 kbps"
                Err(SweepError::Ffmpeg(text)) => text
                    .split("estimated minimum is ")
                    .nth(1)
                    .and_then(|rest| rest.split_whitespace().next()?.parse::<u32>().ok())
                    // It rounds its estimate down, and refuses that rate too.
                    .map(|m| m + 1)
                    .ok_or(SweepError::Ffmpeg(text)),
                Err(e) => Err(e),
            }
        });
        remove_passlog(&passlog);
        result
    }

    /// Encodes, decodes back and measures one point.
    pub fn run(
        &self,
        original: &Original,
        setting: Setting,
        workdir: &Path,
        sheet_indices: &[u64],
        progress: &dyn Progress,
    ) -> Result<PointResult, SweepError> {
        let stem = unique_stem(original, &setting.label());
        let (file, format_name) = match setting {
            Setting::Av1Crf(_) => (workdir.join(format!("{stem}.obu")), "obu"),
            Setting::X264Kbps(_) => (workdir.join(format!("{stem}.264")), "h264"),
        };
        let passlog = workdir.join(format!("{stem}-pass"));
        let result = self.run_in(
            original,
            setting,
            &file,
            format_name,
            &passlog,
            sheet_indices,
            progress,
        );
        let _ = std::fs::remove_file(&file);
        remove_passlog(&passlog);
        result
    }

    fn run_in(
        &self,
        original: &Original,
        setting: Setting,
        file: &Path,
        format_name: &str,
        passlog: &Path,
        sheet_indices: &[u64],
        progress: &dyn Progress,
    ) -> Result<PointResult, SweepError> {
        let frames = original.frames.len();
        let start = Instant::now();
        match setting {
            Setting::Av1Crf(q) => {
                let mut av1: Vec<String> = [
                    "-c:v",
                    "libaom-av1",
                    "-cpu-used",
                    "4",
                    "-crf",
                    &q.to_string(),
                    "-b:v",
                    "0",
                    "-g",
                    ONE_KEYFRAME,
                    "-keyint_min",
                    ONE_KEYFRAME,
                    "-threads",
                    "1",
                ]
                .map(String::from)
                .to_vec();
                av1.extend(["-f".into(), format_name.into()]);
                encode(original, &av1, file, progress)?;
            }
            Setting::X264Kbps(k) => {
                let rate = format!("{k}k");
                let log = passlog.to_string_lossy().into_owned();
                let mut first = x264_args(&rate, "1", &log);
                first.extend(["-f".into(), "null".into()]);
                encode(original, &first, Path::new("-"), progress)?;
                let mut second = x264_args(&rate, "2", &log);
                // x264 writes its options string (about 700 bytes) into the first
                // frame as an SEI unit: not video, and a fifth of a 4-s clip's lowest
                // rate. Its decoder does not need it.
                second.extend([
                    "-bsf:v".into(),
                    "filter_units=remove_types=6".into(),
                    "-f".into(),
                    format_name.into(),
                ]);
                encode(original, &second, file, progress)?;
            }
        }
        let encode_time = start.elapsed();
        progress.advance(frames as u64);
        let bytes = std::fs::metadata(file)
            .map_err(|e| SweepError::Ffmpeg(format!("ffmpeg wrote no {}: {e}", file.display())))?
            .len();

        let mut measure = Measure::new(original, sheet_indices);
        let decode_time = decode(file, format_name, progress, &mut |i, frame| {
            measure.add(i, frame)?;
            progress.advance(1);
            Ok(())
        })?;
        let measured = measure.finish()?;
        let startup = if self.ffprobe {
            first_packet_bytes(file)?
        } else {
            None
        };
        let duration = original.duration_s();
        let row = Row {
            sequence: original.name.clone(),
            codec: setting.codec().into(),
            setting: setting.label(),
            frames: Some(frames as u64),
            size: original.size(),
            target_bps: match setting {
                Setting::X264Kbps(k) => Some(k as f64 * 1000.0),
                Setting::Av1Crf(_) => None,
            },
            all_in_bps: Some(bytes as f64 * 8.0 / duration),
            after_startup_bps: startup.map(|s| bytes.saturating_sub(s) as f64 * 8.0 / duration),
            startup_bytes: startup,
            encode_fps: Some(fps(frames, encode_time)),
            decode_fps: Some(fps(frames, decode_time)),
            ..Row::default()
        };
        Ok(measured.into_result(row, Vec::new()))
    }
}

/// Point files of one process never share a name (two points of the same sequence
/// and setting, two sequences of the same name).
fn unique_stem(original: &Original, what: &str) -> String {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    let name: String = format!("{}-{what}", original.name)
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("{n}-{name}")
}

/// libx264 two-pass at `rate`, one keyframe, one thread.
fn x264_args(rate: &str, pass: &str, passlog: &str) -> Vec<String> {
    [
        "-c:v",
        "libx264",
        "-preset",
        "veryslow",
        "-b:v",
        rate,
        "-pass",
        pass,
        "-passlogfile",
        passlog,
        "-g",
        ONE_KEYFRAME,
        "-keyint_min",
        ONE_KEYFRAME,
        "-sc_threshold",
        "0",
        "-threads",
        "1",
    ]
    .map(String::from)
    .to_vec()
}

/// x264's two-pass statistics files.
fn remove_passlog(passlog: &Path) {
    for suffix in [
        "-0.log",
        "-0.log.mbtree",
        "-0.log.temp",
        "-0.log.mbtree.temp",
    ] {
        let _ = std::fs::remove_file(PathBuf::from(format!("{}{suffix}", passlog.display())));
    }
}

/// Runs one ffmpeg encode of the original's frames (fed as y4m on stdin) into `output`
/// (`-` with `-f null`: a first pass).
fn encode(
    original: &Original,
    codec_args: &[String],
    output: &Path,
    progress: &dyn Progress,
) -> Result<(), SweepError> {
    let mut child = own_group(
        Command::new("ffmpeg")
            .args(["-hide_banner", "-loglevel", "error", "-y"])
            .args(["-f", "yuv4mpegpipe", "-i", "-", "-an"])
            .args(codec_args)
            .arg(output)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped()),
    )
    .spawn()
    .map_err(|e| SweepError::Ffmpeg(format!("cannot run ffmpeg: {e}")))?;
    let err = drain_stderr(&mut child);
    let fed = (|| -> Result<(), SweepError> {
        let Some(stdin) = child.stdin.take() else {
            return Ok(());
        };
        let mut sink = Y4mSink::new(std::io::BufWriter::new(stdin), &original.format)?;
        for (i, f) in original.frames.iter().enumerate() {
            if progress.stop() {
                return Err(SweepError::Interrupted);
            }
            sink.write_frame(i as u64, f)?;
        }
        sink.flush()?;
        // Dropping the sink closes ffmpeg's stdin: the end of the input.
        Ok(())
    })();
    if matches!(fed, Err(SweepError::Interrupted)) {
        let _ = child.kill();
    }
    let status = wait_or_stop(&mut child, progress)?;
    let err_text = err.join().unwrap_or_default();
    if progress.stop() {
        return Err(SweepError::Interrupted);
    }
    if !status.success() {
        return Err(SweepError::Ffmpeg(format!(
            "ffmpeg {}: {}",
            codec_args.get(1).map_or("", String::as_str),
            last_lines(&err_text)
        )));
    }
    fed
}

/// Reads the child's stderr to its end on a thread of its own (a full pipe would stop
/// ffmpeg while we write its stdin or read its stdout).
fn drain_stderr(child: &mut std::process::Child) -> std::thread::JoinHandle<Vec<u8>> {
    let mut stderr = child.stderr.take();
    std::thread::spawn(move || {
        let mut buf = Vec::new();
        if let Some(e) = stderr.as_mut() {
            let _ = e.read_to_end(&mut buf);
        }
        buf
    })
}

/// Decodes the elementary stream back with ffmpeg and hands each frame, in order, to
/// `each`; returns the time spent decoding (waiting for ffmpeg's frames), not measuring.
fn decode(
    file: &Path,
    format_name: &str,
    progress: &dyn Progress,
    each: &mut dyn FnMut(u64, candide::Frame) -> Result<(), SweepError>,
) -> Result<Duration, SweepError> {
    let start = Instant::now();
    let mut child = own_group(
        Command::new("ffmpeg")
            .args([
                "-hide_banner",
                "-loglevel",
                "error",
                "-nostdin",
                "-threads",
                "1",
            ])
            .args(["-f", format_name, "-i"])
            .arg(file)
            .args([
                "-f",
                "yuv4mpegpipe",
                "-pix_fmt",
                "yuv420p",
                "-fps_mode",
                "passthrough",
                "-",
            ])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
    )
    .spawn()
    .map_err(|e| SweepError::Ffmpeg(format!("cannot run ffmpeg: {e}")))?;
    let err = drain_stderr(&mut child);
    let mut measuring = Duration::ZERO;
    let read = (|| -> Result<(), SweepError> {
        let Some(out) = child.stdout.take() else {
            return Ok(());
        };
        let mut source =
            FileSource::from_reader(Box::new(out), "ffmpeg", RawOptions::default(), None)?;
        let mut index = 0;
        while let Some(frame) = source.next_frame()? {
            if progress.stop() {
                return Err(SweepError::Interrupted);
            }
            let t = Instant::now();
            each(index, frame)?;
            measuring += t.elapsed();
            index += 1;
        }
        Ok(())
    })();
    if read.is_err() {
        // Its output is no longer read: it would block on a full pipe.
        let _ = child.kill();
    }
    let status = child.wait()?;
    let err_text = err.join().unwrap_or_default();
    if progress.stop() {
        return Err(SweepError::Interrupted);
    }
    if !status.success() && read.is_ok() {
        return Err(SweepError::Ffmpeg(format!(
            "ffmpeg decoding {}: {}",
            file.display(),
            last_lines(&err_text)
        )));
    }
    read?;
    Ok(start.elapsed().saturating_sub(measuring))
}

/// Waits for `child`, killing it when the user asks to stop.
fn wait_or_stop(
    child: &mut std::process::Child,
    progress: &dyn Progress,
) -> Result<std::process::ExitStatus, SweepError> {
    loop {
        if let Some(status) = child.try_wait()? {
            return Ok(status);
        }
        if progress.stop() {
            let _ = child.kill();
            return Ok(child.wait()?);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// ffmpeg in a process group of its own: a Ctrl-C in the terminal reaches the sweep
/// only, which then stops its children itself (instead of finding them dead and
/// reporting their points as failures).
fn own_group(command: &mut Command) -> &mut Command {
    use std::os::unix::process::CommandExt;
    command.process_group(0)
}

/// The size of the stream's first packet (the keyframe with its sequence headers).
fn first_packet_bytes(file: &Path) -> Result<Option<u64>, SweepError> {
    let out = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-show_entries",
            "packet=size",
        ])
        .args(["-of", "csv=p=0", "-read_intervals", "%+#1"])
        .arg(file)
        .stdin(Stdio::null())
        .output()?;
    if !out.status.success() {
        return Err(SweepError::Ffmpeg(format!(
            "ffprobe {}: {}",
            file.display(),
            last_lines(&out.stderr)
        )));
    }
    Ok(String::from_utf8_lossy(&out.stdout)
        .lines()
        .next()
        .and_then(|l| l.trim().trim_end_matches(',').parse().ok()))
}
