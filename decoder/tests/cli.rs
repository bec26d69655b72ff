//! The `decode` command, run as a user would: outputs, metrics, and hostile input
//! (unknown formats, truncation at many offsets, bit flips, another model): always a
//! clean error or concealment, never a panic.

use facecodec_tests::cli::{in_terminal, stderr};
use facecodec_tests::fixture;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

#[path = "common/mod.rs"]
mod common;
use common::packet_ends;

const DECODE: &str = env!("CARGO_BIN_EXE_decode");
const QCIF_FRAME: usize = 176 * 144 * 3 / 2;

fn stream() -> Vec<u8> {
    std::fs::read(fixture("carphone_clip_qcif.fcdc")).unwrap()
}

fn temp_dir(name: &str) -> PathBuf {
    facecodec_tests::cli::temp_dir("dcli", name)
}

fn run(args: &[&str], stdin: &[u8]) -> Output {
    facecodec_tests::cli::run(DECODE, args, stdin)
}

/// Exit 0 or 1 (never a panic's 101 or a signal), every stderr line prefixed `decode:`.
fn assert_clean(o: &Output, what: &str) {
    let e = stderr(o);
    assert!(
        matches!(o.status.code(), Some(0) | Some(1)),
        "{what}: status {:?}, stderr {e}",
        o.status
    );
    assert!(!e.contains("panicked"), "{what}: {e}");
    for line in e.lines() {
        assert!(
            line.starts_with("decode: "),
            "{what}: stray stderr line {line:?}"
        );
    }
}

/// y4m output: header line and the number of whole frames.
fn y4m_frames(bytes: &[u8]) -> (String, usize) {
    let nl = bytes.iter().position(|&b| b == b'\n').unwrap();
    let header = String::from_utf8_lossy(&bytes[..nl]).into_owned();
    let body = bytes.len() - nl - 1;
    assert_eq!(body % (6 + QCIF_FRAME), 0, "whole frames only");
    (header, body / (6 + QCIF_FRAME))
}

#[test]
fn help_teaches_with_examples() {
    let o = run(&["--help"], b"");
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    for needle in [
        "Examples:",
        "encode carphone_qcif.yuv | decode > out.y4m",
        "--reference",
        "face_psnr_db",
    ] {
        assert!(text.contains(needle), "--help lacks {needle:?}");
    }
}

#[test]
fn stdin_to_stdout_keeps_the_input_format() {
    let o = run(&["-q"], &stream());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).is_empty(), "-q: {}", stderr(&o));
    let (header, frames) = y4m_frames(&o.stdout);
    // The clip's own y4m header: size, rate, pixel aspect, chroma siting.
    let clip = std::fs::read(fixture("carphone_clip_qcif.y4m")).unwrap();
    let nl = clip.iter().position(|&b| b == b'\n').unwrap();
    assert_eq!(header, String::from_utf8_lossy(&clip[..nl]));
    assert_eq!(frames, 30);
}

#[test]
fn png_and_stats_with_reference() {
    let d = temp_dir("png");
    let stats = d.join("stats.json");
    let input = fixture("carphone_clip_qcif.fcdc");
    let o = run(
        &[
            input.to_str().unwrap(),
            "--png",
            d.join("frames").to_str().unwrap(),
            "--reference",
            fixture("carphone_clip_qcif.y4m").to_str().unwrap(),
            "--stats",
            stats.to_str().unwrap(),
        ],
        b"",
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(o.stdout.is_empty(), "--png alone writes no y4m");
    // The summary on stderr by default, with the figures of the JSON.
    let e = stderr(&o);
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(e.contains("30 frames") && e.contains("face "), "{e}");
    assert!(std::fs::read_to_string(&stats).unwrap().ends_with("}\n"));
    let pngs = std::fs::read_dir(d.join("frames")).unwrap().count();
    assert_eq!(pngs, 30);
    let img = image::open(d.join("frames/frame0029.png")).unwrap();
    assert_eq!((img.width(), img.height()), (176, 144));
    let s: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    assert_eq!(s["frames"], 30);
    assert_eq!(s["concealed_frames"], 0);
    let face = s["face_psnr_db"].as_f64().unwrap();
    let frame = s["frame_psnr_db"].as_f64().unwrap();
    assert_eq!(
        s["quality"]["psnr_frames"], 30,
        "every frame, frame 0 included"
    );
    assert_eq!(
        s["quality"]["face_psnr_frames"], 30,
        "a face on every frame"
    );
    assert!(face > 24.0 && face < 99.0, "face {face}");
    assert!(frame > 20.0 && frame < 99.0, "frame {frame}");
    let expected: serde_json::Value = serde_json::from_slice(
        &std::fs::read(fixture("carphone_clip_qcif.expected.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(s["parameter_checksum"], expected["parameter_checksum"]);
}

#[test]
fn not_a_stream_is_refused_in_one_line() {
    for (what, bytes) in [
        (
            "y4m",
            std::fs::read(fixture("carphone_clip_qcif.y4m")).unwrap(),
        ),
        ("png", std::fs::read(fixture("astronaut.png")).unwrap()),
        ("text", b"hello world, no stream here".to_vec()),
    ] {
        let o = run(&[], &bytes);
        assert_clean(&o, what);
        assert_eq!(o.status.code(), Some(1), "{what}");
        let e = stderr(&o);
        assert_eq!(e.lines().count(), 1, "{what}: {e}");
        assert!(e.contains("not a facecodec stream"), "{what}: {e}");
    }
    let o = run(&[], b"");
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("no stream header"), "{}", stderr(&o));
    let o = run(&["/nonexistent/x.fcdc"], b"");
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("cannot open"), "{}", stderr(&o));
}

#[test]
fn truncation_at_many_offsets_is_an_error_or_a_shorter_video() {
    let s = stream();
    let (header_end, texture_end) = packet_ends(&s);
    let mut offsets: Vec<usize> = (0..40).collect();
    offsets.extend((40..s.len()).step_by(97));
    offsets.extend([header_end, texture_end - 1, texture_end, s.len() - 1]);
    for cut in offsets {
        let o = run(&["-q"], &s[..cut]);
        let what = format!("cut at {cut}");
        assert_clean(&o, &what);
        assert_eq!(
            o.status.code(),
            Some(1),
            "{what}: an incomplete stream is exit 1"
        );
        let e = stderr(&o);
        if cut < texture_end {
            // Before the texture is complete: nothing to show, no video at all.
            assert!(o.stdout.is_empty(), "{what}");
            assert!(
                e.contains("nothing to show") || e.contains("no stream header"),
                "{what}: {e}"
            );
        } else {
            // The texture arrived: every frame is shown (the texture where nothing
            // came after it), and the cut is reported.
            let (_, frames) = y4m_frames(&o.stdout);
            assert_eq!(frames, 30, "{what}: {e}");
            assert!(
                e.contains("truncated") || e.contains("missing"),
                "{what}: {e}"
            );
        }
    }
}

#[test]
fn bit_flips_are_concealed_or_refused_never_a_panic() {
    let s = stream();
    let mut rng = candide::synthetic::SplitMix64::new(0x2545_f491_4f6c_dd1d);
    let mut next = move || rng.next_u64();
    let mut concealed_runs = 0;
    for case in 0..40 {
        let mut b = s.clone();
        let flips = 1 + (next() % 4) as usize;
        for _ in 0..flips {
            // Half the cases hit the parameter packets after the texture.
            let at = if case % 2 == 0 {
                (next() as usize) % b.len()
            } else {
                3000 + (next() as usize) % (b.len() - 3000)
            };
            b[at] ^= 1 << (next() % 8);
        }
        let o = run(&["-q"], &b);
        let what = format!("case {case}");
        assert_clean(&o, &what);
        // Damage in the parameter packets is concealed: the video keeps its length, the
        // damage is reported and the exit status says so.
        if case % 2 == 1 && !o.stdout.is_empty() {
            let (_, frames) = y4m_frames(&o.stdout);
            assert_eq!(frames, 30, "{what}: {}", stderr(&o));
            if !stderr(&o).is_empty() {
                assert_eq!(o.status.code(), Some(1), "{what}: damage is exit 1");
                concealed_runs += 1;
            }
        }
    }
    assert!(
        concealed_runs > 5,
        "flips in parameter packets must be reported"
    );
}

#[test]
fn another_model_is_refused_clearly() {
    let d = temp_dir("model");
    let wfm = String::from_utf8(candide::CANDIDE3_WFM.to_vec()).unwrap();
    let other = wfm.replacen(
        "0.000000    1.061000    -0.371000",
        "0.000000    1.071000    -0.371000",
        1,
    );
    assert_ne!(other, wfm);
    let path = d.join("other.wfm");
    std::fs::write(&path, other).unwrap();
    let o = run(&["--model", path.to_str().unwrap()], &stream());
    assert_clean(&o, "other model");
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(
        e.contains("model mismatch") && e.contains("fingerprint"),
        "{e}"
    );
    // The same model from a file is accepted.
    let same = d.join("same.wfm");
    std::fs::write(&same, candide::CANDIDE3_WFM).unwrap();
    let o = run(&["--model", same.to_str().unwrap()], &stream());
    assert!(o.status.success(), "{}", stderr(&o));
}

/// `encode … | decode > out.y4m` with the real binaries (the `encode` binary sits beside
/// this one when the workspace is built, e.g. by `cargo test --workspace`).
#[test]
fn encode_pipe_decode() {
    let encode =
        Path::new(DECODE).with_file_name(format!("encode{}", std::env::consts::EXE_SUFFIX));
    if !encode.exists() {
        eprintln!(
            "skipped: {} not built (run cargo test --workspace)",
            encode.display()
        );
        return;
    }
    let clip = fixture("carphone_clip_qcif.y4m");
    let cal = fixture("carphone_clip_qcif.calibration.json");
    let mut enc = Command::new(&encode)
        .args([
            clip.to_str().unwrap(),
            "--calibration",
            cal.to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pipe = enc.stdout.take().unwrap();
    let dec = Command::new(DECODE)
        .stdin(pipe)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = dec.wait_with_output().unwrap();
    let e = enc.wait_with_output().unwrap();
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
    assert!(out.status.success(), "{}", stderr(&out));
    let (header, frames) = y4m_frames(&out.stdout);
    assert!(
        header.starts_with("YUV4MPEG2 W176 H144 F30000:1001"),
        "{header}"
    );
    assert_eq!(frames, 30);
}

#[test]
fn parameters_csv_holds_exactly_the_decoded_values() {
    let d = temp_dir("parameters");
    let csv_path = d.join("shown.csv");
    let o = run(
        &[
            fixture("carphone_clip_qcif.fcdc").to_str().unwrap(),
            "-o",
            d.join("out.y4m").to_str().unwrap(),
            "--parameters",
            csv_path.to_str().unwrap(),
        ],
        &[],
    );
    assert_clean(&o, "decode --parameters");
    let csv = std::fs::read_to_string(&csv_path).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        &header[..7],
        ["frame", "theta_h", "theta_v", "theta_r", "t_h", "t_v", "t_r"]
    );
    assert!(header.contains(&"jaw_drop"), "{header:?}");
    let rows: Vec<Vec<f32>> = lines
        .enumerate()
        .map(|(k, line)| {
            let fields: Vec<&str> = line.split(',').collect();
            assert_eq!(fields.len(), header.len(), "row {k}");
            assert_eq!(fields[0], k.to_string());
            fields[1..]
                .iter()
                .map(|v| v.parse::<f32>().unwrap())
                .collect()
        })
        .collect();
    // The values round-trip exactly: their checksum is the recorded one.
    let expected: serde_json::Value = serde_json::from_slice(
        &std::fs::read(fixture("carphone_clip_qcif.expected.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(rows.len() as u64, expected["frames"].as_u64().unwrap());
    let checksum = facecodec_decoder::parameter_checksum(rows.iter().map(Vec::as_slice));
    assert_eq!(
        format!("{checksum:016x}"),
        expected["parameter_checksum"].as_str().unwrap()
    );
}

/// The first-hour cases of a new user: what each gives, and that an output file appears
/// only when there is a frame to write.
#[test]
fn cut_streams_show_the_texture_or_say_there_is_nothing_to_show() {
    let d = temp_dir("cuts");
    let s = stream();
    let (header_end, texture_end) = packet_ends(&s);
    let clip = fixture("carphone_clip_qcif.y4m");
    let original = std::fs::read(&clip).unwrap();
    // Cut right after the texture: the texture is shown for every frame.
    let cut = d.join("after_texture.fcdc");
    std::fs::write(&cut, &s[..texture_end]).unwrap();
    let out = d.join("after_texture.y4m");
    let o = run(&[cut.to_str().unwrap(), "-o", out.to_str().unwrap()], &[]);
    assert_clean(&o, "cut after the texture");
    assert_eq!(o.status.code(), Some(1), "incomplete: exit 1");
    let e = stderr(&o);
    assert!(e.contains("the reference texture is shown"), "{e}");
    assert!(!e.contains("last frame repeated"), "{e}");
    let (_, frames) = y4m_frames(&std::fs::read(&out).unwrap());
    assert_eq!(frames, 30);
    let y4m = std::fs::read(&out).unwrap();
    let at = y4m.iter().position(|&b| b == b'\n').unwrap() + 7;
    let first = &y4m[at..at + 176 * 144];
    let orig_at = original.iter().position(|&b| b == b'\n').unwrap() + 7;
    let p = candide::quality::psnr(first, &original[orig_at..orig_at + 176 * 144]);
    assert!(p > 25.0, "the texture, not grey: {p:.1} dB against frame 0");
    // Cut after the header, inside the texture, random bytes, empty input, /dev/null:
    // no output file, exit 1, one sentence.
    let random: Vec<u8> = (0..4000u32)
        .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
        .collect();
    for (what, bytes, needle) in [
        ("header only", s[..header_end].to_vec(), "nothing to show"),
        (
            "inside the texture",
            s[..(header_end + texture_end) / 2].to_vec(),
            "nothing to show",
        ),
        ("random bytes", random, "not a facecodec stream"),
        ("empty", Vec::new(), "no stream header"),
    ] {
        let input = d.join("in.fcdc");
        std::fs::write(&input, &bytes).unwrap();
        let out = d.join("never.y4m");
        let o = run(&[input.to_str().unwrap(), "-o", out.to_str().unwrap()], &[]);
        assert_clean(&o, what);
        assert_eq!(o.status.code(), Some(1), "{what}");
        let e = stderr(&o);
        assert_eq!(e.lines().count(), 1, "{what}: {e}");
        assert!(e.contains(needle), "{what}: {e}");
        assert!(!out.exists(), "{what}: no output file");
    }
    let out = d.join("never.y4m");
    let o = run(&["/dev/null", "-o", out.to_str().unwrap()], &[]);
    assert_eq!(o.status.code(), Some(1));
    assert!(!out.exists(), "/dev/null in: no output file");
    // Non-regular outputs keep working.
    for target in ["/dev/null", "-"] {
        let input = fixture("carphone_clip_qcif.fcdc");
        let o = run(&[input.to_str().unwrap(), "-o", target, "-q"], &[]);
        assert!(o.status.success(), "-o {target}: {}", stderr(&o));
        if target == "-" {
            assert_eq!(y4m_frames(&o.stdout).1, 30);
        }
    }
}

/// A reference is for measuring: whatever is wrong with it is a warning, the figures
/// are left out, and the video is decoded in full (exit 0).
#[test]
fn a_wrong_reference_is_a_warning_never_a_shorter_video() {
    let d = temp_dir("references");
    let input = fixture("carphone_clip_qcif.fcdc");
    let clip = std::fs::read(fixture("carphone_clip_qcif.y4m")).unwrap();
    let nl = clip.iter().position(|&b| b == b'\n').unwrap() + 1;
    let frame = 6 + QCIF_FRAME;
    // Another video of the same size: flat grey frames.
    let mut grey = clip[..nl].to_vec();
    for _ in 0..30 {
        grey.extend_from_slice(b"FRAME\n");
        grey.extend(std::iter::repeat_n(128u8, QCIF_FRAME));
    }
    let short = clip[..nl + 10 * frame].to_vec();
    let cif_header = String::from_utf8_lossy(&clip[..nl]).replace("W176 H144", "W352 H288");
    let mut other_size = cif_header.into_bytes();
    other_size.extend_from_slice(b"FRAME\n");
    other_size.extend(std::iter::repeat_n(128u8, 352 * 288 * 3 / 2));
    for (what, bytes, needle) in [
        (
            "another video",
            Some(grey),
            "does not look like the encoded video",
        ),
        ("shorter", Some(short), "only 10 frames"),
        ("other size", Some(other_size), "352x288"),
        ("missing", None, "cannot open"),
    ] {
        let reference = d.join(format!("{}.y4m", what.replace(' ', "_")));
        if let Some(bytes) = &bytes {
            std::fs::write(&reference, bytes).unwrap();
        }
        let stats = d.join("stats.json");
        let out = d.join("out.y4m");
        let o = run(
            &[
                input.to_str().unwrap(),
                "-o",
                out.to_str().unwrap(),
                "--reference",
                reference.to_str().unwrap(),
                "--stats",
                stats.to_str().unwrap(),
            ],
            &[],
        );
        assert_clean(&o, what);
        assert_eq!(o.status.code(), Some(0), "{what}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(e.contains("warning") && e.contains(needle), "{what}: {e}");
        assert_eq!(y4m_frames(&std::fs::read(&out).unwrap()).1, 30, "{what}");
        let s: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
        assert!(s.get("face_psnr_db").is_none(), "{what}: figures left out");
    }
    // A raw reference takes its size from its name (or the stream's), like encode.
    let raw = d.join("clip_qcif.yuv");
    let mut bytes = Vec::new();
    for k in 0..30 {
        bytes.extend_from_slice(&clip[nl + k * frame + 6..nl + (k + 1) * frame]);
    }
    std::fs::write(&raw, &bytes).unwrap();
    let stats = d.join("raw.json");
    let o = run(
        &[
            input.to_str().unwrap(),
            "-o",
            "/dev/null",
            "--reference",
            raw.to_str().unwrap(),
            "--stats",
            stats.to_str().unwrap(),
        ],
        &[],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(!stderr(&o).contains("warning"), "{}", stderr(&o));
    assert!(!stderr(&o).contains("Error("), "sentences, not debug text");
    let s: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    assert!(s["face_psnr_db"].as_f64().unwrap() > 24.0, "{s}");
}

/// Started in a terminal with nothing piped in, decode says what it waits for; it
/// refuses to write video to the terminal.
#[test]
fn terminals_get_a_hint_and_no_binary() {
    // stdin and stdout are the terminal; refused before reading.
    let Some((code, text)) = in_terminal(&format!("{DECODE} < /dev/tty")) else {
        return;
    };
    assert!(text.contains("would go to the terminal"), "{text}");
    assert_eq!(code, Some(2), "{text}");
    // stdin is the terminal: a hint, then it waits (ended by the timeout).
    if let Some((_, text)) = in_terminal(&format!("timeout 5 {DECODE} -o /dev/null -q")) {
        assert!(
            text.contains("reading a stream from the terminal"),
            "{text}"
        );
    }
}
