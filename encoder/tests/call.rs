//! Calls over QUIC on loopback, run as a user would: `decode --listen` and `encode
//! --send`, through a relay that loses, reorders and blacks out datagrams
//! (`facecodec_tests::relay`), refused peers, and the errors a network gives. Every
//! test is bounded in time and uses 127.0.0.1 only.

use facecodec_tests::cli::{temp_dir, wait_or_kill};
use facecodec_tests::relay::{PathConfig, Relay};
use facecodec_tests::{fixture, shared_sequence};
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const ENCODE: &str = env!("CARGO_BIN_EXE_encode");

/// The `decode` binary, built beside `encode` by `cargo test --workspace`.
fn decode_bin() -> PathBuf {
    let p = Path::new(ENCODE).with_file_name("decode");
    assert!(
        p.exists(),
        "{} is not built: run the workspace's tests (cargo test --workspace)",
        p.display()
    );
    p
}

fn clip() -> String {
    fixture("carphone_clip_qcif.y4m").display().to_string()
}

fn calibration() -> String {
    fixture("carphone_clip_qcif.calibration.json")
        .display()
        .to_string()
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn fingerprint(program: &Path, key: &Path) -> String {
    let o = Command::new(program)
        .args(["--fingerprint", "--key"])
        .arg(key)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap().trim().to_string()
}

/// A running `decode --listen`, its address and what it printed so far.
struct Receiver {
    child: Child,
    addr: SocketAddr,
    stderr: Arc<Mutex<String>>,
}

impl Receiver {
    fn start(key: &Path, allow: &[&str], extra: &[&str]) -> Receiver {
        let mut c = Command::new(decode_bin());
        c.args(["--listen", "127.0.0.1:0", "--key"]).arg(key);
        for a in allow {
            c.args(["--allow", a]);
        }
        let mut child = c
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stderr = Arc::new(Mutex::new(String::new()));
        let (tx, rx) = std::sync::mpsc::channel();
        let lines = BufReader::new(child.stderr.take().unwrap());
        let log = stderr.clone();
        std::thread::spawn(move || {
            for line in lines.lines().map_while(Result::ok) {
                if let Some(rest) = line.split("listening on ").nth(1) {
                    let addr = rest.split_whitespace().next().unwrap_or("").to_string();
                    let _ = tx.send(addr);
                }
                log.lock().unwrap().push_str(&(line + "\n"));
            }
        });
        let addr = rx
            .recv_timeout(Duration::from_secs(20))
            .unwrap_or_else(|_| panic!("decode --listen did not say where it listens"));
        Receiver {
            child,
            addr: addr.parse().unwrap(),
            stderr,
        }
    }

    fn log(&self) -> String {
        self.stderr.lock().unwrap().clone()
    }

    fn wait(&mut self, limit: Duration) -> std::process::ExitStatus {
        let s = wait_or_kill(&mut self.child, limit, "decode --listen did not end");
        // Let the reader thread take the last lines.
        std::thread::sleep(Duration::from_millis(100));
        s
    }
}

impl Drop for Receiver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `encode INPUT --send ADDR --peer PEER --key KEY` with the clip's calibration.
fn send(input: &str, addr: SocketAddr, peer: &str, key: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(ENCODE);
    c.arg(input)
        .args(["--calibration", &calibration(), "--send", &addr.to_string()])
        .args(["--peer", peer, "--key"])
        .arg(key)
        .args(extra)
        .stdin(Stdio::null());
    c
}

fn run_bounded(mut c: Command, limit: Duration, what: &str) -> Output {
    let mut child = c
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let status = wait_or_kill(&mut child, limit, what);
    let mut o = child.wait_with_output().unwrap();
    o.status = status;
    o
}

struct Keys {
    sender: PathBuf,
    receiver: PathBuf,
    sender_fp: String,
    receiver_fp: String,
}

fn keys(dir: &Path) -> Keys {
    let sender = dir.join("sender.key");
    let receiver = dir.join("receiver.key");
    Keys {
        sender_fp: fingerprint(Path::new(ENCODE), &sender),
        receiver_fp: fingerprint(&decode_bin(), &receiver),
        sender,
        receiver,
    }
}

#[test]
fn fingerprints_are_made_once_and_printed_as_sha256_hex() {
    let dir = temp_dir("call", "fingerprint");
    let key = dir.join("me.key");
    let a = fingerprint(Path::new(ENCODE), &key);
    assert!(a.starts_with("sha256:") && a.len() == 71, "{a}");
    assert!(a[7..]
        .bytes()
        .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b)));
    use std::os::unix::fs::PermissionsExt;
    let mode = std::fs::metadata(&key).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600);
    // The same identity for decode and on every later run: the file is kept.
    assert_eq!(fingerprint(&decode_bin(), &key), a);
    assert_eq!(fingerprint(Path::new(ENCODE), &key), a);
    // A damaged file is an error and is left alone.
    std::fs::write(&key, "garbage").unwrap();
    let o = Command::new(ENCODE)
        .args(["--fingerprint", "--key"])
        .arg(&key)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("not a facecodec key file"), "{e}");
    assert_eq!(std::fs::read_to_string(&key).unwrap(), "garbage");
}

#[test]
fn a_call_on_loopback_decodes_exactly_what_the_file_path_decodes() {
    let dir = temp_dir("call", "loopback");
    let k = keys(&dir);
    // The file path, without texture patches or the mouth's colour, as a call sends
    // neither (`--send`'s defaults).
    let file_stream = dir.join("file.fcdc");
    let o = Command::new(ENCODE)
        .args([&clip(), "--calibration", &calibration(), "-q"])
        .args(["--texture-share", "0", "--mouth-colour", "off", "-o"])
        .arg(&file_stream)
        .output()
        .unwrap();
    assert!(o.status.success());
    let file_video = dir.join("file.y4m");
    let o = Command::new(decode_bin())
        .arg(&file_stream)
        .arg("-o")
        .arg(&file_video)
        .arg("-q")
        .output()
        .unwrap();
    assert!(o.status.success());
    // The call.
    let out = dir.join("call.y4m");
    let stats = dir.join("d.json");
    let mut r = Receiver::start(
        &k.receiver,
        &[&k.sender_fp],
        &[
            "-o",
            out.to_str().unwrap(),
            "--stats",
            stats.to_str().unwrap(),
        ],
    );
    let e_stats = dir.join("e.json");
    let o = run_bounded(
        send(
            &clip(),
            r.addr,
            &k.receiver_fp,
            &k.sender,
            &["--stats", e_stats.to_str().unwrap()],
        ),
        Duration::from_secs(30),
        "encode --send did not end",
    );
    let elog = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{elog}");
    assert!(elog.contains("connected to 127.0.0.1"), "{elog}");
    let status = r.wait(Duration::from_secs(20));
    assert!(status.success(), "{}", r.log());
    assert!(r.log().contains("call from 127.0.0.1"), "{}", r.log());
    assert_eq!(
        std::fs::read(&out).unwrap(),
        std::fs::read(&file_video).unwrap(),
        "the call's video differs from the file's"
    );
    let d = json(&stats);
    assert_eq!(d["frames"], 30);
    assert_eq!(d["call"]["lost_datagrams"], 0);
    assert_eq!(d["call"]["joined"], false);
    assert_eq!(d["call"]["summary"]["clean"], true);
    let e = json(&e_stats);
    let t = &e["transport"];
    assert_eq!(t["connections"], 1);
    assert!(t["datagrams"].as_u64().unwrap() >= 1, "{t}");
    assert_eq!(t["unsent_datagrams"], 0);
    // Stream bytes: the same packets as the file (less its 6-byte signature).
    let file_bytes = std::fs::metadata(&file_stream).unwrap().len();
    assert_eq!(
        t["payload_bytes_after_handshake"].as_u64().unwrap(),
        file_bytes - 6,
        "{t}"
    );
}

#[test]
fn refused_peers_hear_why_and_the_receiver_keeps_listening() {
    let dir = temp_dir("call", "refused");
    let k = keys(&dir);
    let stranger = dir.join("stranger.key");
    let stranger_fp = fingerprint(Path::new(ENCODE), &stranger);
    let out = dir.join("call.y4m");
    let mut r = Receiver::start(&k.receiver, &[&k.sender_fp], &["-o", out.to_str().unwrap()]);
    // An unknown sender: refused at once, no retry; the receiver names it.
    let start = Instant::now();
    let o = run_bounded(
        send(&clip(), r.addr, &k.receiver_fp, &stranger, &[]),
        Duration::from_secs(20),
        "a refused encode did not stop",
    );
    let e = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        start.elapsed() < Duration::from_secs(8),
        "no retry: {:?}",
        start.elapsed()
    );
    assert!(
        e.contains("refused this sender") && e.contains(&stranger_fp),
        "{e}"
    );
    std::thread::sleep(Duration::from_millis(300));
    let log = r.log();
    assert!(
        log.contains("refused a sender")
            && log.contains(&stranger_fp)
            && log.contains("still listening"),
        "{log}"
    );
    // A sender that expects another receiver: it refuses the receiver's certificate.
    let o = run_bounded(
        send(&clip(), r.addr, &stranger_fp, &k.sender, &[]),
        Duration::from_secs(20),
        "encode with a wrong --peer did not stop",
    );
    let e = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains(&k.receiver_fp) && e.contains(&format!("not the expected {stranger_fp}")),
        "{e}"
    );
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        r.log().contains("refused this receiver's certificate"),
        "{}",
        r.log()
    );
    assert!(
        r.child.try_wait().unwrap().is_none(),
        "the receiver must keep listening"
    );
    // The right sender still gets in.
    let o = run_bounded(
        send(&clip(), r.addr, &k.receiver_fp, &k.sender, &["-q"]),
        Duration::from_secs(30),
        "the allowed encode did not end",
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(r.wait(Duration::from_secs(20)).success(), "{}", r.log());
    assert!(std::fs::metadata(&out).unwrap().len() > 30 * 38016);
}

#[test]
fn keep_listening_serves_one_call_after_another() {
    let dir = temp_dir("call", "keep");
    let k = keys(&dir);
    let out = dir.join("out.y4m");
    let mut r = Receiver::start(
        &k.receiver,
        &[&k.sender_fp],
        &["--keep-listening", "-o", out.to_str().unwrap()],
    );
    for _ in 0..2 {
        let o = run_bounded(
            send(&clip(), r.addr, &k.receiver_fp, &k.sender, &["-q"]),
            Duration::from_secs(30),
            "encode did not end",
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        r.child.try_wait().unwrap().is_none(),
        "still listening: {}",
        r.log()
    );
    let frame = 6 + 176 * 144 * 3 / 2;
    for name in ["out.y4m", "out-2.y4m"] {
        let v = std::fs::read(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let header = v.iter().position(|&b| b == b'\n').unwrap() + 1;
        assert_eq!((v.len() - header) / frame, 30, "{name}");
    }
    // Ctrl-C between calls: the calls so far were whole, exit 0.
    unsafe {
        libc::kill(r.child.id() as i32, libc::SIGINT);
    }
    let status = r.wait(Duration::from_secs(10));
    assert_eq!(status.code(), Some(0), "{}", r.log());
}

#[test]
fn a_lossy_reordering_path_is_concealed_and_repaired() {
    let dir = temp_dir("call", "lossy");
    let k = keys(&dir);
    let out = dir.join("call.y4m");
    let stats = dir.join("d.json");
    let mut r = Receiver::start(
        &k.receiver,
        &[&k.sender_fp],
        &[
            "-o",
            out.to_str().unwrap(),
            "--stats",
            stats.to_str().unwrap(),
        ],
    );
    let relay = Relay::start(
        r.addr,
        PathConfig {
            loss: 0.2,
            reorder: 0.2,
            pass_first: 12,
            seed: 7,
            ..PathConfig::default()
        },
    )
    .unwrap();
    let e_stats = dir.join("e.json");
    // Short packets: a few dozen datagrams in the one-second clip.
    let o = run_bounded(
        send(
            &clip(),
            relay.addr,
            &k.receiver_fp,
            &k.sender,
            &[
                "--packet-interval",
                "0.05",
                "--stats",
                e_stats.to_str().unwrap(),
            ],
        ),
        Duration::from_secs(40),
        "encode over the lossy path did not end",
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    r.wait(Duration::from_secs(30));
    let d = json(&stats);
    // Every frame is output, whatever was lost.
    assert_eq!(d["frames"], 30, "{}", r.log());
    let relayed = relay.stats();
    assert!(
        relayed.forward_dropped > 0 && relayed.reordered > 0,
        "{relayed:?}"
    );
    let e = json(&e_stats);
    let lost = d["call"]["lost_datagrams"].as_u64().unwrap();
    if lost > 0 {
        assert!(
            e["transport"]["refresh_requests"].as_u64().unwrap() > 0,
            "{e}"
        );
        assert!(d["concealed_frames"].as_u64().unwrap() > 0, "{d}");
    }
}

/// The clip `times` times over, as one y4m file in `dir`.
fn repeated_clip(dir: &Path, times: usize) -> PathBuf {
    let path = dir.join(format!("clip{times}.y4m"));
    let clip_bytes = std::fs::read(clip()).unwrap();
    let header_end = clip_bytes.iter().position(|&b| b == b'\n').unwrap() + 1;
    let mut bytes = clip_bytes.clone();
    for _ in 1..times {
        bytes.extend_from_slice(&clip_bytes[header_end..]);
    }
    std::fs::write(&path, bytes).unwrap();
    path
}

/// A path that cannot carry the rate (a bottleneck with a queue): the round trip grows
/// and the encoder lowers its target, by the steps of SPEC §7.5.
#[test]
fn the_target_follows_a_path_that_cannot_carry_it() {
    let dir = temp_dir("call", "bottleneck");
    let k = keys(&dir);
    let input = repeated_clip(&dir, 6);
    let stats = dir.join("d.json");
    let mut r = Receiver::start(
        &k.receiver,
        &[&k.sender_fp],
        &["-o", "/dev/null", "--stats", stats.to_str().unwrap()],
    );
    let relay = Relay::start(
        r.addr,
        PathConfig {
            bottleneck: Some((Duration::from_millis(1500), 1500.0)),
            ..PathConfig::default()
        },
    )
    .unwrap();
    let e_stats = dir.join("e.json");
    let o = run_bounded(
        send(
            input.to_str().unwrap(),
            relay.addr,
            &k.receiver_fp,
            &k.sender,
            &["--bitrate", "2000", "--stats", e_stats.to_str().unwrap()],
        ),
        Duration::from_secs(60),
        "encode through the bottleneck did not end",
    );
    let log = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{log}");
    r.wait(Duration::from_secs(60));
    let e = json(&e_stats);
    let changes = e["transport"]["rate_changes"].as_array().unwrap();
    assert!(!changes.is_empty(), "no change of target: {e}");
    assert_eq!(changes[0][1], 1400.0, "{changes:?}");
    assert!(changes.iter().all(|c| c[1].as_f64().unwrap() >= 300.0));
    assert!(log.contains("target now 1400 bit/s"), "{log}");
    // Each window within the limit of the highest target in force during it.
    assert_eq!(e["window_violations"], 0, "{e}");
    assert_eq!(e["window_10s_violations"], 0, "{e}");
    // Everything still arrives, later.
    assert_eq!(json(&stats)["frames"], 180);
}

#[test]
fn a_receiver_that_starts_late_picks_the_call_up() {
    let dir = temp_dir("call", "late");
    let k = keys(&dir);
    // Three times the clip: a three-second call.
    let long = repeated_clip(&dir, 3);
    // Reserve a port for the receiver, free it, and call it before it listens.
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let addr: SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let e_stats = dir.join("e.json");
    let mut encode = send(
        long.to_str().unwrap(),
        addr,
        &k.receiver_fp,
        &k.sender,
        &["--stats", e_stats.to_str().unwrap()],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    // Over the second a sender keeps the start for (OFFLINE_BACKLOG): a join.
    std::thread::sleep(Duration::from_millis(1800));
    let out = dir.join("call.y4m");
    let stats = dir.join("d.json");
    let mut c = Command::new(decode_bin());
    c.args(["--listen", &addr.to_string(), "--key"])
        .arg(&k.receiver)
        .args(["--allow", &k.sender_fp, "-o", out.to_str().unwrap()])
        .args(["--stats", stats.to_str().unwrap()])
        .stdin(Stdio::null())
        .stderr(Stdio::piped());
    let mut receiver = c.spawn().unwrap();
    let status = wait_or_kill(&mut encode, Duration::from_secs(30), "encode did not end");
    assert!(status.success());
    let rstatus = wait_or_kill(&mut receiver, Duration::from_secs(20), "decode did not end");
    let mut log = String::new();
    std::io::Read::read_to_string(&mut receiver.stderr.take().unwrap(), &mut log).unwrap();
    assert!(rstatus.success(), "{log}");
    let d = json(&stats);
    assert_eq!(d["call"]["joined"], true, "{d}");
    let first = d["call"]["first_frame"].as_u64().unwrap();
    assert!(first > 20, "starts where it joined, not at 0: {first}");
    // From the join on, every frame up to the end of the call.
    assert_eq!(d["frames"].as_u64().unwrap(), 90 - first, "{d}");
    let join_time = d["call"]["connect_to_first_frame_s"].as_f64().unwrap();
    assert!(
        join_time < 1.0,
        "the face within 1 s of connecting: {join_time} s"
    );
    assert!(log.contains("under way"), "{log}");
}

#[test]
fn network_errors_are_one_clear_line() {
    let dir = temp_dir("call", "errors");
    let k = keys(&dir);
    // A port in use.
    let taken = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let o = Command::new(decode_bin())
        .args([
            "--listen",
            &taken.local_addr().unwrap().to_string(),
            "--key",
        ])
        .arg(&k.receiver)
        .args(["--allow", &k.sender_fp])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("the port is in use"), "{e}");
    // Listening with nobody allowed.
    let o = Command::new(decode_bin())
        .args(["--listen", "127.0.0.1:0", "--key"])
        .arg(&k.receiver)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--allow"));
    // Nobody there: a clear error after --connect-timeout.
    let closed = taken.local_addr().unwrap();
    let start = Instant::now();
    let o = run_bounded(
        send(
            &clip(),
            closed,
            &k.receiver_fp,
            &k.sender,
            &["--connect-timeout", "1"],
        ),
        Duration::from_secs(20),
        "encode to nobody did not stop",
    );
    let e = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("receiver answered"), "{e}");
    assert!(
        start.elapsed() < Duration::from_secs(10),
        "{:?}",
        start.elapsed()
    );
    // A host that does not resolve.
    let o = Command::new(ENCODE)
        .args([
            &clip(),
            "--send",
            "no-such-host.invalid:4433",
            "--peer",
            &k.receiver_fp,
        ])
        .arg("--key")
        .arg(&k.sender)
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("no-such-host.invalid:4433"), "{e}");
    // Malformed fingerprints are bad options.
    let o = Command::new(ENCODE)
        .args([&clip(), "--send", "127.0.0.1:9", "--peer", "sha256:abc"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a fingerprint"));
    // Garbage at the listener's port is not QUIC: ignored, the listener goes on.
    let mut r = Receiver::start(&k.receiver, &[&k.sender_fp], &["-o", "/dev/null"]);
    let junk = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    for i in 0..50u8 {
        let _ = junk.send_to(&[i; 1300], r.addr);
        let _ = junk.send_to(&[0xc0, 0, 0, 0, 1, i], r.addr);
    }
    std::thread::sleep(Duration::from_millis(300));
    assert!(r.child.try_wait().unwrap().is_none(), "{}", r.log());
    let o = run_bounded(
        send(&clip(), r.addr, &k.receiver_fp, &k.sender, &["-q"]),
        Duration::from_secs(30),
        "encode after the junk did not end",
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(r.wait(Duration::from_secs(20)).success(), "{}", r.log());
}

/// Face PSNR of each frame of `video` against `original` (None: no face).
fn per_frame_face_psnr(video: &Path, original: &Path) -> Vec<(u64, Option<f64>)> {
    use facecodec_video::{FileSource, FrameSource, RawOptions};
    let mut o = FileSource::open(original.to_str().unwrap(), RawOptions::default()).unwrap();
    let mut d = FileSource::open(video.to_str().unwrap(), RawOptions::default()).unwrap();
    let mut meter = facecodec_quality::QualityMeter::new(&o.format()).unwrap();
    let mut out = Vec::new();
    let mut n = 0;
    while let (Some(a), Some(b)) = (o.next_frame().unwrap(), d.next_frame().unwrap()) {
        let q = meter.add(n, &b, &a).unwrap();
        out.push((n, q.face_psnr_db));
        n += 1;
    }
    out
}

/// Times (CLOCK_MONOTONIC) at which `decode --timing` wrote each frame.
fn shown_times(timing: &Path) -> Vec<(u64, Duration)> {
    std::fs::read_to_string(timing)
        .unwrap()
        .lines()
        .skip(1)
        .filter_map(|l| {
            let mut f = l.split(',');
            let frame = f.next()?.parse().ok()?;
            let _arrived: u64 = f.next()?.parse().ok()?;
            let shown: u64 = f.next()?.parse().ok()?;
            Some((frame, Duration::from_nanos(shown)))
        })
        .collect()
}

struct Run {
    face_psnr: f64,
    per_frame: Vec<(u64, Option<f64>)>,
    shown: Vec<(u64, Duration)>,
    blackout_end: Option<Duration>,
    decode: serde_json::Value,
    encode: serde_json::Value,
}

/// One call of `sequence` at `bitrate` through a relay with `path` (None: direct).
fn call(
    dir: &Path,
    k: &Keys,
    sequence: &Path,
    bitrate: u32,
    path: Option<PathConfig>,
    name: &str,
) -> Run {
    let out = dir.join(format!("{name}.y4m"));
    let d_stats = dir.join(format!("{name}.d.json"));
    let e_stats = dir.join(format!("{name}.e.json"));
    let timing = dir.join(format!("{name}.timing.csv"));
    let e_timing = dir.join(format!("{name}.etiming.csv"));
    let mut r = Receiver::start(
        &k.receiver,
        &[&k.sender_fp],
        &[
            "-o",
            out.to_str().unwrap(),
            "--stats",
            d_stats.to_str().unwrap(),
            // No --reference: measuring each frame as it comes would delay the output
            // being timed; the quality is measured afterwards.
            "--timing",
            timing.to_str().unwrap(),
        ],
    );
    let relay = path.map(|p| Relay::start(r.addr, p).unwrap());
    let to = relay.as_ref().map_or(r.addr, |x| x.addr);
    let mut c = Command::new(ENCODE);
    c.arg(sequence)
        .args(["--bitrate", &bitrate.to_string(), "--send", &to.to_string()])
        .args(["--peer", &k.receiver_fp, "--key"])
        .arg(&k.sender)
        .args([
            "--stats",
            e_stats.to_str().unwrap(),
            "--timing",
            e_timing.to_str().unwrap(),
            "-q",
        ]);
    let o = run_bounded(c, Duration::from_secs(180), "encode did not end");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    r.wait(Duration::from_secs(120));
    let decode = json(&d_stats);
    let blackout_end = relay.as_ref().and_then(|x| x.blackout_ends_monotonic());
    let per_frame = per_frame_face_psnr(&out, sequence);
    let faces: Vec<f64> = per_frame.iter().filter_map(|(_, p)| *p).collect();
    Run {
        face_psnr: faces.iter().sum::<f64>() / faces.len().max(1) as f64,
        per_frame,
        shown: shown_times(&timing),
        blackout_end,
        decode,
        encode: json(&e_stats),
    }
}

/// The acceptance figures of the call issue on a shared sequence: loss-free against
/// the file path, 5 % and 20 % random loss with reordering, a 2-s blackout, a late
/// receiver; bytes on the wire; latency and CPU. Prints the table it checks.
#[test]
#[ignore = "needs ../shared"]
fn call_figures_on_shared_sequences() {
    let Some(seq) = shared_sequence("deadline_qcif.y4m") else {
        panic!("needs ../shared (FACECODEC_SHARED)");
    };
    let dir = temp_dir("call", "figures");
    let k = keys(&dir);
    // The file path's face PSNR, without texture patches or the mouth's colour, as a
    // call sends neither by default.
    let stream = dir.join("file.fcdc");
    assert!(Command::new(ENCODE)
        .arg(&seq)
        .args(["-q", "--texture-share", "0", "--mouth-colour", "off", "-o"])
        .arg(&stream)
        .status()
        .unwrap()
        .success());
    let fstats = dir.join("file.json");
    let file_video = dir.join("file.y4m");
    assert!(Command::new(decode_bin())
        .arg(&stream)
        .arg("-o")
        .arg(&file_video)
        .args(["-q", "--reference"])
        .arg(&seq)
        .arg("--stats")
        .arg(&fstats)
        .status()
        .unwrap()
        .success());
    let file_psnr = json(&fstats)["face_psnr_db"].as_f64().unwrap();
    let frames = json(&fstats)["frames"].clone();
    let clean = call(&dir, &k, &seq, 1000, None, "clean");
    println!(
        "file path: face {file_psnr:.3} dB; loss-free call: face {:.3} dB, {} frames",
        clean.face_psnr, clean.decode["frames"]
    );
    assert_eq!(clean.decode["frames"], frames);
    // A live sender that falls behind real time skips frames (as a camera's would): then
    // the streams differ, and the cause is the machine's load, not the call.
    assert_eq!(
        clean.encode["missing_frames"].as_u64(),
        Some(0),
        "the sender fell behind real time and skipped frames (a loaded machine?)"
    );
    assert!(
        std::fs::read(dir.join("clean.y4m")).unwrap() == std::fs::read(&file_video).unwrap(),
        "the loss-free call decodes to the file path's video"
    );
    assert!(
        (clean.face_psnr - file_psnr).abs() < 1e-6,
        "{} {file_psnr}",
        clean.face_psnr
    );
    let reorder = |loss: f64, seed: u64| PathConfig {
        loss,
        reorder: 0.1,
        reorder_delay: Duration::from_millis(30),
        delay: Duration::from_millis(10),
        seed,
        ..PathConfig::default()
    };
    let mut rows = Vec::new();
    for (name, path) in [
        ("5% loss, 10% reordered", reorder(0.05, 3)),
        ("20% loss, 10% reordered", reorder(0.20, 4)),
        ("reordering only (10%, +30 ms)", reorder(0.0, 5)),
        (
            "2-s blackout at 4 s",
            PathConfig {
                blackout: Some((Duration::from_secs(4), Duration::from_secs(2))),
                ..PathConfig::default()
            },
        ),
    ] {
        let tag = name.split(' ').next().unwrap().replace(['%', '-'], "");
        let r = call(&dir, &k, &seq, 1000, Some(path), &tag);
        let cost = clean.face_psnr - r.face_psnr;
        println!(
            "{name}: face {:.2} dB ({cost:+.2} dB against loss-free), {} datagrams lost, {} concealed frames, {} refreshes asked for",
            r.face_psnr,
            r.decode["call"]["lost_datagrams"],
            r.decode["concealed_frames"],
            r.encode["transport"]["refresh_requests"]
        );
        assert_eq!(r.decode["frames"], frames);
        if let Some(end) = r.blackout_end {
            // The first frame shown after the blackout whose face is as good as the
            // loss-free call's (within 1 dB) and stays so for 10 frames.
            let good = |i: usize| match (r.per_frame[i].1, clean.per_frame[i].1) {
                (Some(a), Some(b)) => a > b - 1.0,
                _ => true,
            };
            let shown_after: Vec<&(u64, Duration)> =
                r.shown.iter().filter(|(_, t)| *t >= end).collect();
            let right = shown_after.iter().find(|(i, _)| {
                let i = *i as usize;
                (i..(i + 10).min(r.per_frame.len())).all(good)
            });
            let recovery = right.map(|(_, t)| t.saturating_sub(end).as_secs_f64());
            println!("    the face is right again {recovery:?} s after the blackout ends");
            assert!(recovery.is_some_and(|s| s < 1.0), "{recovery:?}");
        }
        rows.push((name, cost));
    }
    let twenty = rows.iter().find(|(n, _)| n.starts_with("20%")).unwrap().1;
    assert!(twenty < 2.0, "20 % loss costs {twenty:.2} dB");
    // Bytes on the wire, loss-free, at 300 and 1000 bit/s.
    let low = call(&dir, &k, &seq, 300, None, "clean300");
    for (rate, r) in [(300, &low), (1000, &clean)] {
        let t = &r.encode["transport"];
        let s = t["seconds_after_handshake"].as_f64().unwrap();
        let sent = t["wire_after_handshake"]["bytes_sent"].as_f64().unwrap();
        let got = t["wire_after_handshake"]["bytes_received"]
            .as_f64()
            .unwrap();
        let udp = t["wire_after_handshake"]["datagrams_sent"]
            .as_f64()
            .unwrap();
        let udp_back = t["wire_after_handshake"]["datagrams_received"]
            .as_f64()
            .unwrap();
        let payload = t["payload_bytes_after_handshake"].as_f64().unwrap();
        let packets = t["datagrams"].as_f64().unwrap() + t["stream_packets"].as_f64().unwrap();
        let texture = r.encode["texture_bytes"].as_f64().unwrap();
        let overhead = (sent - payload) * 8.0 / s;
        let allowed = (packets * 50.0 * 8.0) / s + 100.0;
        println!(
            "{rate} bit/s: payload {:.0} bit/s ({:.0} after the texture); sender wire {:.0} bit/s in {:.1} UDP datagrams/s: overhead {overhead:.0} bit/s ({:.1} bytes per packet), target ≤ {allowed:.0}; receiver wire {:.0} bit/s in {:.1} datagrams/s; IP+UDP headers add {:.0} and {:.0} bit/s",
            payload * 8.0 / s,
            (payload - texture) * 8.0 / s,
            sent * 8.0 / s,
            udp / s,
            (sent - payload) / packets,
            got * 8.0 / s,
            udp_back / s,
            udp * 28.0 * 8.0 / s,
            udp_back * 28.0 * 8.0 / s,
        );
        assert!(
            overhead <= allowed,
            "{rate} bit/s: overhead {overhead:.0} over {allowed:.0}"
        );
    }
    // Latency, capture (encode --timing) to written (decode --timing), loss-free.
    let captured: std::collections::HashMap<u64, Duration> =
        std::fs::read_to_string(dir.join("clean.etiming.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .filter_map(|l| {
                let mut f = l.split(',');
                Some((
                    f.next()?.parse().ok()?,
                    Duration::from_nanos(f.next()?.parse().ok()?),
                ))
            })
            .collect();
    let mut lat: Vec<f64> = clean
        .shown
        .iter()
        .filter_map(|(i, t)| {
            captured
                .get(i)
                .map(|c| t.saturating_sub(*c).as_secs_f64() * 1000.0)
        })
        .collect();
    lat.sort_by(f64::total_cmp);
    if !lat.is_empty() {
        println!(
            "loss-free: capture to written {:.0} ms mean, {:.0} ms 95 %, {:.0} ms max over {} frames",
            lat.iter().sum::<f64>() / lat.len() as f64,
            lat[lat.len() * 95 / 100],
            lat[lat.len() - 1],
            lat.len()
        );
    }
    // CPU, loss-free.
    let e = &clean.encode;
    println!(
        "loss-free: encode CPU {:.1} % of a core; decode CPU {:.1} % over {:.1} s",
        e["live"]["cpu_percent_of_one_core"].as_f64().unwrap(),
        100.0 * clean.decode["cpu_seconds"].as_f64().unwrap()
            / clean.decode["wall_seconds"].as_f64().unwrap(),
        clean.decode["wall_seconds"].as_f64().unwrap()
    );
}

trait BlackoutClock {
    fn blackout_ends_monotonic(&self) -> Option<Duration>;
}

impl BlackoutClock for Relay {
    /// The blackout's end on CLOCK_MONOTONIC (decode --timing's clock).
    fn blackout_ends_monotonic(&self) -> Option<Duration> {
        let end = self.blackout_ends()?;
        let now = Instant::now();
        let mono = facecodec_live::monotonic_now();
        Some(if end >= now {
            mono + (end - now)
        } else {
            mono.saturating_sub(now - end)
        })
    }
}

/// `call` between two processes on this machine: each sends the clip and shows the
/// other's (written with -o); both directions decode, clean, and what each received is
/// what a file of the other's stream decodes to.
#[test]
fn a_two_way_call_between_two_processes_decodes_both_directions() {
    let dir = temp_dir("call", "two-way");
    let call_bin = Path::new(ENCODE).with_file_name("call");
    assert!(call_bin.exists(), "{} is not built", call_bin.display());
    let (a_key, b_key) = (dir.join("a.key"), dir.join("b.key"));
    let a_fp = fingerprint(&call_bin, &a_key);
    let b_fp = fingerprint(&call_bin, &b_key);
    let (a_saw, b_saw) = (dir.join("a_saw.y4m"), dir.join("b_saw.y4m"));
    let (a_stats, b_stats) = (dir.join("a.json"), dir.join("b.json"));
    let mut a = Command::new(&call_bin)
        .args([
            &clip(),
            "--calibration",
            &calibration(),
            "--listen",
            "127.0.0.1:0",
        ])
        .args(["--allow", &b_fp, "--key"])
        .arg(&a_key)
        .arg("-o")
        .arg(&a_saw)
        .arg("--stats")
        .arg(&a_stats)
        .stdin(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(a.stderr.take().unwrap()).lines();
    let addr = loop {
        let line = lines.next().expect("call --listen says where").unwrap();
        if let Some(rest) = line.split("listening on ").nth(1) {
            break rest.split_whitespace().next().unwrap().to_string();
        }
    };
    std::thread::spawn(move || for _ in lines {});
    let o = run_bounded(
        {
            let mut c = Command::new(&call_bin);
            c.args([&clip(), "--calibration", &calibration(), "--connect", &addr])
                .args(["--peer", &a_fp, "--key"])
                .arg(&b_key)
                .arg("-o")
                .arg(&b_saw)
                .arg("--stats")
                .arg(&b_stats)
                .stdin(Stdio::null());
            c
        },
        Duration::from_secs(40),
        "call --connect did not end",
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let status = wait_or_kill(&mut a, Duration::from_secs(30), "call --listen did not end");
    assert!(status.success());
    let (a, b) = (json(&a_stats), json(&b_stats));
    for (side, me, other) in [("a", &a, &b), ("b", &b, &a)] {
        assert_eq!(me["call"]["clean"], true, "{side}: {me}");
        assert_eq!(me["concealed_frames"], 0, "{side}");
        assert_eq!(
            me["received_frames"], other["sent"]["frames"],
            "{side}: {me}"
        );
        assert!(
            me["received_frames"].as_u64().unwrap() >= 20,
            "{side}: {me}"
        );
    }
    // A call to nobody ends with one line, not a hang.
    let closed = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let start = Instant::now();
    let o = run_bounded(
        {
            let mut c = Command::new(&call_bin);
            c.args([&clip(), "--calibration", &calibration()])
                .args(["--connect", &closed.to_string(), "--peer", &a_fp, "--key"])
                .arg(&b_key)
                .args(["-o", "/dev/null", "--connect-timeout", "1"])
                .stdin(Stdio::null());
            c
        },
        Duration::from_secs(20),
        "call to nobody did not end",
    );
    let e = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("receiver answered"), "{e}");
    assert!(start.elapsed() < Duration::from_secs(10));
    // What a saw is b's stream decoded: the same as decoding a file of the clip, frame
    // for frame, up to where b hung up (its last packet may differ).
    let file_stream = dir.join("file.fcdc");
    assert!(Command::new(ENCODE)
        .args([&clip(), "--calibration", &calibration(), "-q"])
        .args(["--texture-share", "0", "--mouth-colour", "off", "-o"])
        .arg(&file_stream)
        .status()
        .unwrap()
        .success());
    let file_video = dir.join("file.y4m");
    assert!(Command::new(decode_bin())
        .arg(&file_stream)
        .arg("-o")
        .arg(&file_video)
        .arg("-q")
        .status()
        .unwrap()
        .success());
    let frame_bytes = 6 + 176 * 144 * 3 / 2;
    let header = |v: &[u8]| v.iter().position(|&c| c == b'\n').unwrap() + 1;
    let file = std::fs::read(&file_video).unwrap();
    for saw in [&a_saw, &b_saw] {
        let v = std::fs::read(saw).unwrap();
        let n = 15 * frame_bytes;
        assert_eq!(
            v[header(&v)..header(&v) + n],
            file[header(&file)..header(&file) + n],
            "{}: the first 15 frames",
            saw.display()
        );
    }
}
