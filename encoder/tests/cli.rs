//! The `encode` command, run as a user would: its errors and its outputs.

mod common;

use facecodec_tests::cli::{in_terminal, stderr};
use facecodec_tests::fixture;
use std::path::PathBuf;
use std::process::Output;

const ENCODE: &str = env!("CARGO_BIN_EXE_encode");
const QCIF_FRAME: usize = 176 * 144 * 3 / 2;

fn temp_dir(name: &str) -> PathBuf {
    facecodec_tests::cli::temp_dir("cli", name)
}

fn run(args: &[&str], stdin: Option<&[u8]>) -> Output {
    facecodec_tests::cli::run(ENCODE, args, stdin.unwrap_or_default())
}

/// A user error: exit status 1 and exactly one line on stderr, prefixed `encode:`.
fn assert_user_error(o: &Output, needle: &str) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(1), "stderr: {e}");
    assert!(!e.contains("panicked"), "{e}");
    assert_eq!(e.trim_end().lines().count(), 1, "one line: {e}");
    assert!(e.starts_with("encode: "), "{e}");
    assert!(e.contains(needle), "expected {needle:?} in {e}");
}

/// The first `n` frames of the clip as raw I420.
fn raw_clip(n: usize) -> Vec<u8> {
    let y4m = std::fs::read(fixture("carphone_clip_qcif.y4m")).unwrap();
    let start = y4m.iter().position(|&b| b == b'\n').unwrap() + 1;
    let mut raw = Vec::new();
    for k in 0..n {
        let at = start + k * (6 + QCIF_FRAME) + 6;
        raw.extend_from_slice(&y4m[at..at + QCIF_FRAME]);
    }
    raw
}

#[test]
fn help_teaches_with_examples() {
    let o = run(&["--help"], None);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    for needle in [
        "Examples:",
        "encode carphone_qcif.yuv | decode > out.y4m",
        "--size",
        "--stats",
        "qcif",
    ] {
        assert!(text.contains(needle), "--help lacks {needle:?}");
    }
}

#[test]
fn raw_file_of_the_wrong_length_names_the_frame_size() {
    let d = temp_dir("wrong-size");
    let path = d.join("clip_qcif.yuv");
    let mut raw = raw_clip(2);
    raw.extend_from_slice(&[0; 1000]);
    std::fs::write(&path, &raw).unwrap();
    let o = run(&[path.to_str().unwrap(), "-o", "/dev/null"], None);
    assert_user_error(&o, &format!("{QCIF_FRAME} bytes each"));
    assert_user_error(&o, "176x144");
    // The same bytes with a --size that does not divide them either.
    let o = run(
        &[path.to_str().unwrap(), "--size", "cif", "-o", "/dev/null"],
        None,
    );
    assert_user_error(&o, "352x288");
}

#[test]
fn raw_file_without_a_size_says_how_to_pass_it() {
    let d = temp_dir("no-size");
    // "mycif" is not the token "cif".
    let path = d.join("mycif.yuv");
    std::fs::write(&path, raw_clip(1)).unwrap();
    let o = run(&[path.to_str().unwrap()], None);
    assert_user_error(&o, "--size");
    // A size that is no size is a bad option: exit 2.
    let o = run(&[path.to_str().unwrap(), "--size", "17"], None);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("WxH"), "{}", stderr(&o));
}

#[test]
fn unknown_formats_are_refused() {
    let d = temp_dir("unknown");
    let path = d.join("notes.txt");
    std::fs::write(&path, "hello, this is not a video\n").unwrap();
    let o = run(&[path.to_str().unwrap()], None);
    assert_user_error(&o, "unknown input format");
    // Garbage on stdin without --size.
    let o = run(&[], Some(b"GIF89a not a video at all"));
    assert_user_error(&o, "unknown input format");
    // A broken y4m header.
    let o = run(&["-"], Some(b"YUV4MPEG2 W0 Hx\n"));
    assert_eq!(o.status.code(), Some(1));
    assert!(!stderr(&o).contains("panicked"));
    // A y4m that is cut inside a frame.
    let y4m = std::fs::read(fixture("carphone_clip_qcif.y4m")).unwrap();
    let o = run(
        &[
            "-",
            "--calibration",
            fixture("carphone_clip_qcif.calibration.json")
                .to_str()
                .unwrap(),
        ],
        Some(&y4m[..y4m.len() - 500]),
    );
    assert_user_error(&o, "frame 29");
    // What was read is kept: the stream is closed with its End and decodes.
    assert!(stderr(&o).contains("the stream was closed cleanly after 29 frames"));
    let decoded = common::decode_stream(&o.stdout);
    assert_eq!(decoded.frames, 29);
    assert!(decoded.clean);
    // A missing file.
    let o = run(&["/nonexistent/clip.y4m"], None);
    assert_user_error(&o, "cannot open");
}

#[test]
fn raw_input_with_size_from_the_name_encodes_with_stats() {
    let d = temp_dir("raw-stats");
    let path = d.join("carphone_qcif.yuv");
    std::fs::write(&path, raw_clip(10)).unwrap();
    let out = d.join("out.fcdc");
    let stats = d.join("stats.json");
    let cal = fixture("carphone_clip_qcif.calibration.json");
    let o = run(
        &[
            path.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--bitrate",
            "600",
            "--calibration",
            cal.to_str().unwrap(),
            "--stats",
            stats.to_str().unwrap(),
        ],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // stderr is not a terminal here: no progress, just the summary line.
    let e = stderr(&o);
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(e.starts_with("encode: 10 frames"), "{e}");
    assert!(std::fs::read_to_string(&stats).unwrap().ends_with("}\n"));
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[..4], b"FCDC");
    let s: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    assert_eq!(s["frames"], 10);
    assert_eq!(s["fps"], 30.0);
    let num = |k: &str| s[k].as_f64().unwrap_or_else(|| panic!("stats lack {k}"));
    // The stream: header, start-up texture, parameter packets and texture updates.
    let total = num("header_bytes") * 8.0
        + num("texture_bytes") * 8.0
        + num("parameter_bits")
        + num("patch_bytes") * 8.0;
    assert_eq!(total, bytes.len() as f64 * 8.0);
    let seconds = 10.0 / 30.0;
    assert!((num("total_bitrate_bps") - bytes.len() as f64 * 8.0 / seconds).abs() < 1e-6);
    assert!((num("parameter_bitrate_bps") - num("parameter_bits") / seconds).abs() < 1e-6);
    assert!(num("texture_bytes") > 1000.0);
}

#[test]
fn raw_on_stdin_needs_and_takes_a_size() {
    let cal = fixture("carphone_clip_qcif.calibration.json");
    let raw = raw_clip(4);
    let o = run(&["-", "--calibration", cal.to_str().unwrap()], Some(&raw));
    assert_user_error(&o, "unknown input format");
    let o = run(
        &[
            "-",
            "--size",
            "qcif",
            "--fps",
            "25",
            "--calibration",
            cal.to_str().unwrap(),
        ],
        Some(&raw),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(&o.stdout[..4], b"FCDC");
    // A pipe that ends inside a frame is found when that frame is read.
    let o = run(
        &[
            "-",
            "--size",
            "176x144",
            "--calibration",
            cal.to_str().unwrap(),
        ],
        Some(&raw[..raw.len() - 10]),
    );
    assert_user_error(&o, "ends inside frame 3");
}

#[test]
fn stdin_to_stdout_gives_the_same_stream_as_files() {
    let d = temp_dir("pipe");
    let cal = fixture("carphone_clip_qcif.calibration.json");
    let clip = fixture("carphone_clip_qcif.y4m");
    let out = d.join("a.fcdc");
    let o = run(
        &[
            clip.to_str().unwrap(),
            "--calibration",
            cal.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let y4m = std::fs::read(&clip).unwrap();
    let o = run(&["--calibration", cal.to_str().unwrap()], Some(&y4m));
    assert!(o.status.success(), "{}", stderr(&o));
    let file = std::fs::read(&out).unwrap();
    // The committed stream was made this way (see decoder/tests/recorded.rs).
    assert_eq!(
        file,
        std::fs::read(fixture("carphone_clip_qcif.fcdc")).unwrap()
    );
    // From a pipe the frame count is unknown when the header is written: the header
    // differs (count 0 = unknown), everything after it is the same.
    assert_eq!(o.stdout.len(), file.len());
    let first_difference = o.stdout.iter().zip(&file).position(|(a, b)| a != b);
    // Signature (6), then the Header packet: type, 2-byte length varint, payload, CRC-32.
    assert!(file[8] & 0x80 == 0 && file[7] & 0x80 != 0, "2-byte length");
    let payload = (file[7] & 0x7f) as usize | (file[8] as usize) << 7;
    let header_end = 6 + 1 + 2 + payload + 4;
    assert!(first_difference.is_some_and(|p| p < header_end));
    assert_eq!(o.stdout[header_end..], file[header_end..]);
}

#[test]
fn automatic_calibration_is_written_and_reusable() {
    let d = temp_dir("autocal");
    let clip = fixture("carphone_clip_qcif.y4m");
    let cal = d.join("cal.json");
    let o = run(
        &[
            clip.to_str().unwrap(),
            "--write-calibration",
            cal.to_str().unwrap(),
            "-o",
            "/dev/null",
        ],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let c: serde_json::Value = serde_json::from_slice(&std::fs::read(&cal).unwrap()).unwrap();
    assert_eq!(c["frame_size"], serde_json::json!([176, 144]));
    let scale = c["state"]["pose"]["scale"].as_f64().unwrap();
    assert!(
        scale > 20.0 && scale < 80.0,
        "model scale {scale} pels/unit on QCIF"
    );
    // A calibration for another frame size is refused.
    let d2 = d.join("cif.yuv");
    std::fs::write(&d2, vec![128u8; 352 * 288 * 3 / 2]).unwrap();
    let o = run(
        &[d2.to_str().unwrap(), "--calibration", cal.to_str().unwrap()],
        None,
    );
    assert_user_error(&o, "176x144");
}

#[test]
fn user_models_are_read_and_bad_ones_refused() {
    let d = temp_dir("model");
    let good = d.join("candide3.wfm");
    std::fs::write(&good, candide::CANDIDE3_WFM).unwrap();
    let cal = fixture("carphone_clip_qcif.calibration.json");
    let clip = fixture("carphone_clip_qcif.y4m");
    let o = run(
        &[
            clip.to_str().unwrap(),
            "--model",
            good.to_str().unwrap(),
            "--calibration",
            cal.to_str().unwrap(),
        ],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        o.stdout,
        std::fs::read(fixture("carphone_clip_qcif.fcdc")).unwrap()
    );
    let bad = d.join("bad.wfm");
    std::fs::write(&bad, "# VERTEX LIST:\n3\n0 0\n").unwrap();
    let o = run(
        &[clip.to_str().unwrap(), "--model", bad.to_str().unwrap()],
        None,
    );
    assert_user_error(&o, "bad.wfm");
}

#[test]
fn frames_without_a_face_first_are_waited_for_and_kept() {
    let d = temp_dir("wait-face");
    let path = d.join("blank_then_face_qcif.yuv");
    // Three black frames (no face), then six frames of the clip.
    let mut raw = Vec::new();
    for _ in 0..3 {
        raw.extend(std::iter::repeat_n(16u8, 176 * 144));
        raw.extend(std::iter::repeat_n(128u8, QCIF_FRAME - 176 * 144));
    }
    raw.extend(raw_clip(6));
    std::fs::write(&path, &raw).unwrap();
    let stats = d.join("stats.json");
    let out = d.join("out.fcdc");
    let o = run(
        &[
            path.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--stats",
            stats.to_str().unwrap(),
        ],
        None,
    );
    let e = stderr(&o);
    assert!(o.status.success(), "{e}");
    assert!(e.contains("waiting"), "says it waits: {e}");
    assert!(e.contains("face found in frame 3"), "{e}");
    let s: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    assert_eq!(s["frames"], 9, "every input frame is in the stream");

    // Only blank frames: a clear error, not a stream.
    let only_blank = d.join("blank_qcif.yuv");
    std::fs::write(&only_blank, &raw[..3 * QCIF_FRAME]).unwrap();
    let o = run(
        &[
            only_blank.to_str().unwrap(),
            "-o",
            d.join("x.fcdc").to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("no face found in any of the 3 frames"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn parameters_csv_has_a_row_per_frame_with_the_sent_values() {
    let d = temp_dir("parameters");
    let csv_path = d.join("sent.csv");
    let o = run(
        &[
            fixture("carphone_clip_qcif.y4m").to_str().unwrap(),
            "--calibration",
            fixture("carphone_clip_qcif.calibration.json")
                .to_str()
                .unwrap(),
            "-o",
            d.join("clip.fcdc").to_str().unwrap(),
            "--parameters",
            csv_path.to_str().unwrap(),
        ],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(&csv_path).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 7 + 8, "{header:?}");
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 30);
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row[0], k as f64);
        assert!(row.iter().all(|v| v.is_finite()));
    }
    // The head moves in the clip: the sent pose is not the same on every frame.
    assert!(rows.iter().any(|r| (r[1] - rows[0][1]).abs() > 1e-3));
}

/// Rates: what works is said, what cannot be met is refused with a sentence (exit 2),
/// and the lowest accepted rate is met.
#[test]
fn bit_rates_outside_the_range_are_refused_and_the_range_is_met() {
    let clip = fixture("carphone_clip_qcif.y4m");
    let cal = fixture("carphone_clip_qcif.calibration.json");
    let d = temp_dir("rates");
    for bad in ["0.001", "100", "1e12", "-5", "fast", "NaN"] {
        let o = run(
            &[
                clip.to_str().unwrap(),
                "--bitrate",
                bad,
                "-o",
                d.join("x.fcdc").to_str().unwrap(),
            ],
            None,
        );
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "--bitrate {bad}: {e}");
        assert!(!e.contains("unexpected argument"), "--bitrate {bad}: {e}");
        assert!(e.contains("bit/s"), "--bitrate {bad}: {e}");
        assert!(!d.join("x.fcdc").exists(), "no output for a refused rate");
    }
    // The lowest accepted rate is held: every 2-s window within +10 %, the mean too.
    let stats = d.join("s.json");
    let o = run(
        &[
            clip.to_str().unwrap(),
            "--bitrate",
            "200",
            "--calibration",
            cal.to_str().unwrap(),
            "-o",
            d.join("low.fcdc").to_str().unwrap(),
            "--stats",
            stats.to_str().unwrap(),
            "-q",
        ],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    assert_eq!(s["window_violations"], 0);
    assert!(
        s["max_window_bits"].as_f64().unwrap() <= 1.1 * 200.0 * 2.0,
        "{s}"
    );
}

/// A raw size that is wrong but has the right byte count gives no face: the error says
/// the size may be wrong.
#[test]
fn a_wrong_raw_size_is_hinted_at() {
    let d = temp_dir("wrong-raw-size");
    let path = d.join("clip.yuv");
    std::fs::write(&path, raw_clip(8)).unwrap();
    // 88x72 frames are a quarter of a QCIF frame: 32 of them in 8 QCIF frames.
    let o = run(
        &[
            path.to_str().unwrap(),
            "--size",
            "88x72",
            "-o",
            d.join("x.fcdc").to_str().unwrap(),
        ],
        None,
    );
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    let last = e.trim_end().lines().last().unwrap_or_default();
    assert!(
        last.contains("no face found in any of the 32 frames"),
        "{e}"
    );
    assert!(last.contains("pass --size"), "{e}");
    assert!(!d.join("x.fcdc").exists(), "no output file");
}

/// Terminals: a hint when stdin is one, and no stream written onto one.
#[test]
fn terminals_get_a_hint_and_no_binary() {
    let clip = fixture("carphone_clip_qcif.y4m");
    // stdout is the terminal: refused before any work.
    let Some((code, text)) = in_terminal(&format!("{ENCODE} {} --bitrate 600", clip.display()))
    else {
        return;
    };
    assert!(text.contains("would go to the terminal"), "{text}");
    assert!(!text.contains("FCDC"), "no stream bytes on the terminal");
    assert_eq!(code, Some(2), "{text}");
    // stdin is the terminal: a hint, then it waits (ended by the timeout).
    if let Some((_, text)) = in_terminal(&format!("timeout 5 {ENCODE} -o /dev/null")) {
        assert!(text.contains("reading video from the terminal"), "{text}");
    }
}

/// `--stats /dev/stderr` with stderr redirected to a file: the summary and the JSON
/// both arrive whole (nothing truncated, no NUL bytes).
#[test]
fn stats_to_stderr_keep_the_log() {
    let d = temp_dir("stats-stderr");
    let log = d.join("log.txt");
    let clip = fixture("carphone_clip_qcif.y4m");
    let cal = fixture("carphone_clip_qcif.calibration.json");
    let status = std::process::Command::new("sh")
        .args([
            "-c",
            &format!(
                "{ENCODE} {} --calibration {} -o /dev/null --stats /dev/stderr 2> {}",
                clip.display(),
                cal.display(),
                log.display()
            ),
        ])
        .status()
        .unwrap();
    assert!(status.success());
    let text = std::fs::read(&log).unwrap();
    assert!(!text.contains(&0), "no NUL bytes");
    let text = String::from_utf8(text).unwrap();
    assert!(text.starts_with("encode: 30 frames"), "{text}");
    let json = &text[text.find('{').unwrap()..];
    let s: serde_json::Value = serde_json::from_str(json).unwrap();
    assert_eq!(s["frames"], 30);
}

#[test]
fn a_calibration_that_cannot_be_written_leaves_a_decodable_stream() {
    let d = temp_dir("calibration-unwritable");
    let stream = d.join("clip.fcdc");
    let o = run(
        &[
            fixture("carphone_clip_qcif.y4m").to_str().unwrap(),
            "--write-calibration",
            "/nonexistent/dir/c.json",
            "-o",
            stream.to_str().unwrap(),
        ],
        None,
    );
    assert_user_error(&o, "cannot write /nonexistent/dir/c.json");
    // The header went out before the failure: what was sent decodes.
    let decoded = common::decode_stream(&std::fs::read(&stream).unwrap());
    assert!(decoded.frames >= 1);
    assert!(decoded.header);
}

/// `--mouth-colour` takes on or off; anything else is refused before any output.
#[test]
fn the_mouth_colour_is_on_or_off() {
    let clip = fixture("carphone_clip_qcif.y4m");
    let cal = fixture("carphone_clip_qcif.calibration.json");
    let d = temp_dir("mouth");
    let out = d.join("x.fcdc");
    let o = run(
        &[
            clip.to_str().unwrap(),
            "--calibration",
            cal.to_str().unwrap(),
            "--mouth-colour",
            "maybe",
            "-o",
            out.to_str().unwrap(),
        ],
        None,
    );
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("neither on nor off"), "{e}");
    assert!(!out.exists());
    for value in ["on", "off"] {
        let o = run(
            &[
                clip.to_str().unwrap(),
                "--calibration",
                cal.to_str().unwrap(),
                "--mouth-colour",
                value,
                "-o",
                out.to_str().unwrap(),
            ],
            None,
        );
        assert!(o.status.success(), "{value}: {}", stderr(&o));
    }
}
