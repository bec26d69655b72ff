//! `decode --view` in a real window, under Xvfb (skipped with a line
//! where Xvfb is not installed; `.ci/run` installs it), and the error without a display.

use facecodec_tests::cli::{stderr, temp_dir, wait_or_kill};
use facecodec_tests::fixture;
use facecodec_tests::xvfb::Xvfb;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const DECODE: &str = env!("CARGO_BIN_EXE_decode");

fn stream() -> String {
    fixture("carphone_clip_qcif.fcdc").display().to_string()
}

#[test]
fn view_without_a_display_is_a_clear_usage_error() {
    let o = Command::new(DECODE)
        .args([&stream(), "--view"])
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert_eq!(
        e.trim_end(),
        "decode: no display: neither DISPLAY nor WAYLAND_DISPLAY is set: --view needs a \
         desktop session (or Xvfb: `xvfb-run decode --view ...`)"
    );
}

#[test]
fn a_file_is_shown_at_its_frame_rate_and_written_too() {
    let Some(x) = Xvfb::start() else { return };
    let d = temp_dir("view", "file");
    let out = d.join("out.y4m");
    let stats = d.join("stats.json");
    let start = Instant::now();
    let o = Command::new(DECODE)
        .args([&stream(), "--view", "-o"])
        .arg(&out)
        .arg("--stats")
        .arg(&stats)
        .env("DISPLAY", &x.display)
        .env_remove("WAYLAND_DISPLAY")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let wall = start.elapsed();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    assert_eq!(s["shown_frames"], 30, "{s}");
    assert_eq!(s["frames"], 30);
    assert_eq!(s["latency_packet_to_shown"]["frames"], 30, "{s}");
    // 30 frames at 29.97 fps are on screen for a second, not as fast as they decode.
    assert!(wall >= Duration::from_millis(950), "{wall:?}");
    let y4m = std::fs::read(&out).unwrap();
    let frames = y4m.windows(6).filter(|w| w == b"FRAME\n").count();
    assert_eq!(frames, 30);
}

#[test]
fn closing_the_window_ends_the_decode_cleanly_and_keeps_the_output() {
    let Some(x) = Xvfb::start() else { return };
    if Command::new("xdotool").arg("version").output().is_err() {
        eprintln!("skipped: no xdotool here (Debian package xdotool) to press Escape");
        return;
    }
    let d = temp_dir("view", "close");
    let out = d.join("out.y4m");
    let stats = d.join("stats.json");
    let mut child = Command::new(DECODE)
        .args(["--view", "-o"])
        .arg(&out)
        .arg("--stats")
        .arg(&stats)
        .env("DISPLAY", &x.display)
        .env_remove("WAYLAND_DISPLAY")
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The stream up to its first parameter packet, and the pipe left open: a live call.
    let bytes = std::fs::read(fixture("carphone_clip_qcif.fcdc")).unwrap();
    let mut stdin = child.stdin.take().unwrap();
    std::io::Write::write_all(&mut stdin, &bytes[..bytes.len() - 34]).unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    let window = loop {
        let found = Command::new("xdotool")
            .args(["search", "--name", "facecodec decode: frame"])
            .env("DISPLAY", &x.display)
            .output()
            .unwrap();
        let id = String::from_utf8_lossy(&found.stdout)
            .lines()
            .next()
            .map(str::to_owned);
        if let Some(id) = id {
            break id;
        }
        if Instant::now() >= deadline || child.try_wait().ok().flatten().is_some() {
            // Say why: the decoder's own account, and whether it was still running.
            let running = child.try_wait().ok().flatten().is_none();
            let _ = child.kill();
            drop(stdin);
            let o = child.wait_with_output().unwrap();
            panic!(
                "no window appeared (decoder {}): {}",
                if running { "still running" } else { "exited" },
                stderr(&o)
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    Command::new("xdotool")
        .args(["key", "--window", &window, "Escape"])
        .env("DISPLAY", &x.display)
        .output()
        .unwrap();
    let status = wait_or_kill(
        &mut child,
        Duration::from_secs(10),
        "decode did not end when its window was closed",
    );
    drop(stdin);
    assert_eq!(status.code(), Some(0));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    assert_eq!(s["stopped_by"], "the window was closed", "{s}");
    let frames = s["frames"].as_u64().unwrap();
    assert!(frames >= 1, "{s}");
    let y4m = std::fs::read(&out).unwrap();
    assert_eq!(
        y4m.windows(6).filter(|w| w == b"FRAME\n").count() as u64,
        frames
    );
}

#[test]
fn ctrl_c_on_a_pipe_reads_on_until_the_sender_closes_it() {
    let d = temp_dir("view", "interrupt");
    let stats = d.join("stats.json");
    let mut child = Command::new(DECODE)
        .args(["-o"])
        .arg(d.join("out.y4m"))
        .arg("--stats")
        .arg(&stats)
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let bytes = std::fs::read(fixture("carphone_clip_qcif.fcdc")).unwrap();
    let mut stdin = child.stdin.take().unwrap();
    std::io::Write::write_all(&mut stdin, &bytes[..3000]).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    // The shell's Ctrl-C reaches both ends of `encode | decode`: the encoder then
    // closes its stream, and the decoder must still read it to the end.
    let killed = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    std::thread::sleep(Duration::from_millis(300));
    std::io::Write::write_all(&mut stdin, &bytes[3000..]).unwrap();
    drop(stdin);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    assert_eq!(s["frames"], 30, "{s}");
    assert!(s.get("stopped_by").is_none(), "{s}");
}
