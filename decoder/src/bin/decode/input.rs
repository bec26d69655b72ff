//! The input edge of `decode`: the stream read on its own thread (stdin's lock is not
//! `Send`, so the input is opened there), each chunk stamped with its arrival time, so
//! that the main thread can wait for bytes and for a window's events at once.

use facecodec_live::monotonic_now;
use facecodec_transport::{CallSummary, ListenEvent, ListenOptions, Listener};
use std::io::Read;
use std::path::PathBuf;
use std::time::Duration;

pub enum Chunk {
    Bytes {
        data: Vec<u8>,
        arrived: Duration,
    },
    /// One whole packet (a call's).
    Packet {
        data: Vec<u8>,
        arrived: Duration,
    },
    /// A call begins; `join`: it was under way.
    CallStarted {
        join: bool,
        from: String,
        peer: String,
    },
    /// Datagrams lost (concealed; the sender was told).
    Lost(u64),
    /// The call is over.
    CallEnded(Box<CallSummary>),
    End,
    Failed(String),
}

/// Starts reading `path` (None or '-': stdin); chunks come on the returned channel.
pub fn start(path: Option<PathBuf>) -> Result<crossbeam_channel::Receiver<Chunk>, String> {
    let mut input: Box<dyn Read + Send> = match &path {
        Some(p) if p.as_os_str() != "-" => Box::new(
            std::fs::File::open(p).map_err(|e| format!("cannot open {}: {e}", p.display()))?,
        ),
        _ => {
            facecodec_cli::hint_if_stdin_is_a_terminal("decode", "a stream");
            Box::new(std::io::stdin())
        }
    };
    // A few chunks ahead at most: a file is not read into memory faster than decoded.
    let (tx, rx) = crossbeam_channel::bounded(4);
    std::thread::Builder::new()
        .name("input".into())
        .spawn(move || {
            let mut buf = vec![0u8; 1 << 14];
            loop {
                let chunk = match input.read(&mut buf) {
                    Ok(0) => Chunk::End,
                    Ok(n) => Chunk::Bytes {
                        data: buf[..n].to_vec(),
                        arrived: monotonic_now(),
                    },
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                    Err(e) => Chunk::Failed(format!("cannot read the stream: {e}")),
                };
                let last = !matches!(chunk, Chunk::Bytes { .. });
                if tx.send(chunk).is_err() || last {
                    return;
                }
            }
        })
        .map_err(|e| format!("cannot start the input thread: {e}"))?;
    Ok(rx)
}

/// Starts listening for calls: the address it listens on, and the chunks of each call
/// (refused senders and damaged datagrams are reported on stderr as they come).
pub fn listen(
    options: ListenOptions,
) -> Result<(std::net::SocketAddr, crossbeam_channel::Receiver<Chunk>), String> {
    let listener = Listener::start(options, monotonic_now).map_err(|e| e.to_string())?;
    let addr = listener.local_addr;
    let (tx, rx) = crossbeam_channel::unbounded();
    std::thread::Builder::new()
        .name("calls".into())
        .spawn(move || {
            for event in listener.events().iter() {
                let chunk = match event {
                    ListenEvent::CallStarted { from, peer, join } => Chunk::CallStarted {
                        join,
                        from: from.to_string(),
                        peer: peer.to_string(),
                    },
                    ListenEvent::Packet { data, arrived } => Chunk::Packet { data, arrived },
                    ListenEvent::Lost { count, .. } => Chunk::Lost(count),
                    ListenEvent::Damaged(why) => {
                        eprintln!("decode: dropped a datagram: {why}");
                        continue;
                    }
                    ListenEvent::Refused {
                        from,
                        fingerprint,
                        why,
                    } => {
                        let who =
                            fingerprint.map_or("no certificate".to_string(), |f| f.to_string());
                        eprintln!(
                            "decode: refused a sender at {from} ({who}): {why}; still listening"
                        );
                        continue;
                    }
                    ListenEvent::RefusedByPeer { from, why } => {
                        eprintln!(
                            "decode: the sender at {from} refused this receiver's certificate (it \
                             expects another fingerprint: check its --peer) ({why}); still listening"
                        );
                        continue;
                    }
                    ListenEvent::AttemptFailed { from, why } => {
                        eprintln!("decode: a connection attempt from {from} failed ({why}); still listening");
                        continue;
                    }
                    ListenEvent::CallEnded(summary) => Chunk::CallEnded(Box::new(summary)),
                    _ => continue,
                };
                if tx.send(chunk).is_err() {
                    return;
                }
            }
            let last = match listener.join() {
                Ok(()) => Chunk::End,
                Err(e) => Chunk::Failed(e.to_string()),
            };
            let _ = tx.send(last);
        })
        .map_err(|e| format!("cannot start the call thread: {e}"))?;
    Ok((addr, rx))
}
