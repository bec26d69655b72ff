//! The receiving edge: a thread running QUIC that waits for senders, refuses the ones
//! not allowed, and turns each call's datagrams and stream packets back into the
//! stream's packets in order ([`Reassembly`]), reporting losses to the sender.

use crate::quic::{endpoint_config, server_config};
use crate::reorder::{Delivery, Reassembly, ReorderStats};
use crate::verify::Seen;
use crate::wire::{DatagramHeader, Message, MessageReader, MAX_SENDER_MESSAGE, TRANSPORT_VERSION};
use crate::{Fingerprint, Identity, TransportError, WireCounts};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long a missing datagram is waited for before it is given up as lost: a
/// reordered one comes within a few milliseconds on real paths; a loss costs this much
/// delay before its repair is asked for.
pub const DEFAULT_REORDER_WINDOW: Duration = Duration::from_millis(60);
/// A handshake that does not complete within this is dropped.
pub(crate) const HANDSHAKE_WAIT: Duration = Duration::from_secs(3);
/// A sender that connects but opens no media stream within this is dropped.
const STREAM_WAIT: Duration = Duration::from_secs(5);

#[derive(Debug, Clone)]
pub struct ListenOptions {
    pub addr: SocketAddr,
    pub identity: Identity,
    /// Senders accepted (by certificate fingerprint).
    pub allow: Vec<Fingerprint>,
    /// Serve one call after another; otherwise stop after the first.
    pub keep_listening: bool,
    pub reorder_window: Duration,
}

/// What happened, in order.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum ListenEvent {
    CallStarted {
        from: SocketAddr,
        peer: Fingerprint,
        /// The call was under way: output starts at the Refresh that follows.
        join: bool,
    },
    /// A stream packet (SPEC §3 bytes) for the decoder, and when it arrived (on
    /// `facecodec_live`'s clock: CLOCK_MONOTONIC since boot).
    Packet {
        data: Vec<u8>,
        arrived: Duration,
    },
    /// Datagrams given up (reported to the sender, which sends a Refresh).
    Lost {
        first: u64,
        count: u64,
    },
    /// A datagram that does not follow SPEC §7 (it is dropped).
    Damaged(String),
    /// A connection attempt that failed before any certificate was checked (the sender
    /// gave up, the network); the listener goes on.
    AttemptFailed {
        from: SocketAddr,
        why: String,
    },
    /// A sender that refused this side's certificate (it expects another fingerprint);
    /// the listener goes on.
    RefusedByPeer {
        from: SocketAddr,
        why: String,
    },
    /// A sender that was not let in; the listener goes on.
    Refused {
        from: SocketAddr,
        fingerprint: Option<Fingerprint>,
        why: String,
    },
    CallEnded(CallSummary),
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CallSummary {
    /// The sender said goodbye and every datagram was delivered or given up.
    pub clean: bool,
    pub why: String,
    pub reorder: ReorderStats,
    pub wire: WireCounts,
    pub seconds: f64,
}

pub struct Listener {
    pub local_addr: SocketAddr,
    events: crossbeam_channel::Receiver<ListenEvent>,
    thread: JoinHandle<Result<(), TransportError>>,
}

impl Listener {
    /// Binds now (a port in use is an error here) and serves on its own thread.
    pub fn start(
        options: ListenOptions,
        now: fn() -> Duration,
    ) -> Result<Listener, TransportError> {
        let bind_err = |why: String| TransportError::Bind {
            addr: options.addr.to_string(),
            why,
        };
        let socket = std::net::UdpSocket::bind(options.addr).map_err(|e| {
            bind_err(match e.kind() {
                std::io::ErrorKind::AddrInUse => {
                    "the port is in use (another decode --listen?); choose another, or 0 for any free one".into()
                }
                std::io::ErrorKind::AddrNotAvailable => {
                    "no such local address on this machine".into()
                }
                _ => e.to_string(),
            })
        })?;
        let local_addr = socket.local_addr().map_err(|e| bind_err(e.to_string()))?;
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| TransportError::Io(format!("cannot start the network runtime: {e}")))?;
        let seen: Seen = Arc::new(Mutex::new(None));
        let server = server_config(
            &options.identity,
            options.allow.clone(),
            seen.clone(),
            false,
        )?;
        let endpoint = {
            let _guard = runtime.enter();
            let rt = quinn::default_runtime()
                .ok_or_else(|| TransportError::Io("no async runtime".into()))?;
            quinn::Endpoint::new(endpoint_config(), Some(server), socket, rt)
                .map_err(|e| bind_err(e.to_string()))?
        };
        let (tx, events) = crossbeam_channel::unbounded();
        let thread = std::thread::Builder::new()
            .name("listen".into())
            .spawn(move || runtime.block_on(serve(endpoint, options, seen, tx, now)))
            .map_err(|e| TransportError::Io(format!("cannot start the network thread: {e}")))?;
        Ok(Listener {
            local_addr,
            events,
            thread,
        })
    }

    pub fn events(&self) -> &crossbeam_channel::Receiver<ListenEvent> {
        &self.events
    }

    /// After the events ended: why the listener stopped, if it failed.
    pub fn join(self) -> Result<(), TransportError> {
        self.thread
            .join()
            .unwrap_or_else(|_| Err(TransportError::Io("the network thread panicked".into())))
    }
}

async fn serve(
    endpoint: quinn::Endpoint,
    options: ListenOptions,
    seen: Seen,
    events: crossbeam_channel::Sender<ListenEvent>,
    now: fn() -> Duration,
) -> Result<(), TransportError> {
    while let Some(incoming) = endpoint.accept().await {
        let from = incoming.remote_address();
        if let Ok(mut s) = seen.lock() {
            *s = None;
        }
        // Bounded: a host that starts a handshake and goes silent holds the listener
        // (one handshake at a time) for this long at most.
        let conn = match tokio::time::timeout(HANDSHAKE_WAIT, incoming).await {
            Ok(Ok(c)) => c,
            Ok(Err(e)) => {
                let _ = events.send(refusal_or_failure(from, &e, &seen, &options.allow));
                continue;
            }
            Err(_) => {
                let _ = events.send(ListenEvent::AttemptFailed {
                    from,
                    why: format!("no handshake within {} s", HANDSHAKE_WAIT.as_secs()),
                });
                continue;
            }
        };
        let peer = conn
            .peer_identity()
            .and_then(|i| {
                i.downcast::<Vec<quinn::rustls::pki_types::CertificateDer<'static>>>()
                    .ok()
            })
            .and_then(|certs| certs.first().map(|c| Fingerprint::of(c)));
        let Some(peer) = peer else {
            conn.close(1u32.into(), b"no certificate");
            continue;
        };
        let summary = inbound(&conn, peer, options.reorder_window, &events, now, true).await;
        let _ = events.send(ListenEvent::CallEnded(summary));
        if !options.keep_listening {
            break;
        }
    }
    endpoint.close(0u32.into(), b"done");
    let _ = tokio::time::timeout(Duration::from_secs(1), endpoint.wait_idle()).await;
    Ok(())
}

/// What a failed handshake was: a refused certificate (either way), or an attempt that
/// failed for another reason.
pub(crate) fn refusal_or_failure(
    from: SocketAddr,
    e: &quinn::ConnectionError,
    seen: &Seen,
    allow: &[Fingerprint],
) -> ListenEvent {
    let fingerprint = seen.lock().ok().and_then(|s| *s);
    match fingerprint {
        Some(f) if !allow.contains(&f) => ListenEvent::Refused {
            from,
            fingerprint,
            why: "its certificate is not in the --allow list".into(),
        },
        _ if crate::quic::is_tls_refusal(e) => ListenEvent::RefusedByPeer {
            from,
            why: e.to_string(),
        },
        _ => ListenEvent::AttemptFailed {
            from,
            why: e.to_string(),
        },
    }
}

/// One call's incoming media: until the sender's goodbye is complete (then our side of
/// its stream is finished, and with `close` the connection closed), or the connection
/// ends.
pub(crate) async fn inbound(
    conn: &quinn::Connection,
    peer: Fingerprint,
    reorder_window: Duration,
    events: &crossbeam_channel::Sender<ListenEvent>,
    now: fn() -> Duration,
    close: bool,
) -> CallSummary {
    let started = Instant::now();
    let mut reassembly = Reassembly::new(reorder_window);
    let end = |clean: bool, why: String, r: &Reassembly| CallSummary {
        clean,
        why,
        reorder: r.stats().clone(),
        wire: WireCounts::of(&conn.stats()),
        seconds: started.elapsed().as_secs_f64(),
    };
    let (mut send, mut recv) = match tokio::time::timeout(STREAM_WAIT, conn.accept_bi()).await {
        Ok(Ok(s)) => s,
        Ok(Err(e)) => return end(false, format!("the sender went away ({e})"), &reassembly),
        Err(_) => {
            conn.close(2u32.into(), b"no media stream");
            return end(
                false,
                "the sender opened no media stream".into(),
                &reassembly,
            );
        }
    };
    let mut reader = MessageReader::new(MAX_SENDER_MESSAGE);
    let mut buf = vec![0u8; 1 << 16];
    let mut greeted = false;
    let mut stream_done = false;
    loop {
        let deadline = reassembly.deadline();
        let sleep = async {
            match deadline {
                Some(d) => tokio::time::sleep(d.saturating_sub(now())).await,
                None => std::future::pending::<()>().await,
            }
        };
        tokio::select! {
            read = recv.read(&mut buf), if !stream_done => match read {
                Ok(Some(n)) => {
                    reader.feed(&buf[..n]);
                    loop {
                        match reader.poll() {
                            Ok(Some(Message::Hello { version, join })) if !greeted => {
                                greeted = true;
                                if version != TRANSPORT_VERSION {
                                    conn.close(3u32.into(), b"transport version");
                                    return end(false, format!("the sender speaks transport version {version}, this receiver {TRANSPORT_VERSION}"), &reassembly);
                                }
                                let _ = events.send(ListenEvent::CallStarted { from: conn.remote_address(), peer, join });
                            }
                            Ok(Some(Message::Packet { datagrams_before, packet })) if greeted => {
                                reassembly.stream_packet(datagrams_before, packet, now());
                            }
                            Ok(Some(Message::Bye { datagrams })) if greeted => reassembly.goodbye(datagrams, now()),
                            Ok(None) => break,
                            Ok(Some(m)) => {
                                conn.close(4u32.into(), b"protocol violation");
                                return end(false, format!("the sender broke the transport protocol (unexpected {m:?})"), &reassembly);
                            }
                            Err(e) => {
                                conn.close(4u32.into(), b"protocol violation");
                                return end(false, e.to_string(), &reassembly);
                            }
                        }
                    }
                }
                Ok(None) => {
                    stream_done = true;
                    if reader.pending() > 0 {
                        return end(false, "the media stream ends inside a message".into(), &reassembly);
                    }
                }
                Err(e) => return end(false, format!("the sender went away ({e})"), &reassembly),
            },
            datagram = conn.read_datagram() => match datagram {
                // A datagram may overtake the Hello: it waits for its stream packets.
                Ok(d) => match DatagramHeader::parse(&d) {
                    Ok((h, packet)) => reassembly.datagram(h.number, h.reliable_before, packet, now()),
                    Err(e) => { let _ = events.send(ListenEvent::Damaged(e.to_string())); }
                },
                Err(e) => {
                    deliver(&mut reassembly, events, &mut send, now).await;
                    let clean = reassembly.is_complete();
                    return end(clean, if clean { "the call ended".into() } else { format!("the connection ended ({e})") }, &reassembly);
                }
            },
            _ = sleep => {}
        }
        deliver(&mut reassembly, events, &mut send, now).await;
        if let Some(why) = reassembly.violation() {
            let why = format!("the sender broke the transport protocol: {why}");
            conn.close(4u32.into(), b"protocol violation");
            return end(false, why, &reassembly);
        }
        if reassembly.is_complete() {
            let _ = send.finish();
            if close {
                // Wait (briefly) for the finish to reach the sender before closing.
                let _ = tokio::time::timeout(Duration::from_millis(500), send.stopped()).await;
                conn.close(0u32.into(), b"got it all");
            }
            return end(true, "the call ended".into(), &reassembly);
        }
    }
}

async fn deliver(
    reassembly: &mut Reassembly,
    events: &crossbeam_channel::Sender<ListenEvent>,
    send: &mut quinn::SendStream,
    now: fn() -> Duration,
) {
    while let Some(d) = reassembly.poll(now()) {
        match d {
            Delivery::Packet(data) => {
                let _ = events.send(ListenEvent::Packet {
                    data,
                    arrived: now(),
                });
            }
            Delivery::Lost { first, count } => {
                let _ = send
                    .write_all(&Message::Lost { first, count }.encode())
                    .await;
                let _ = events.send(ListenEvent::Lost { first, count });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quic::client_config;
    use crate::wire::ALPN;

    fn clock() -> Duration {
        // Any monotonic clock will do for the reassembly.
        static START: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
        START.get_or_init(Instant::now).elapsed()
    }

    /// An authenticated sender that sends junk: malformed datagrams are reported and
    /// dropped, a hostile number is refused, a malformed message ends the call with a
    /// reason; nothing panics, and the listener takes the next call.
    #[test]
    fn hostile_bytes_from_an_allowed_sender_end_its_call_not_the_listener() {
        assert_eq!(ALPN, b"facecodec/1");
        let receiver = Identity::generate().unwrap();
        let sender = Identity::generate().unwrap();
        let listener = Listener::start(
            ListenOptions {
                addr: "127.0.0.1:0".parse().unwrap(),
                identity: receiver.clone(),
                allow: vec![sender.fingerprint()],
                keep_listening: true,
                reorder_window: Duration::from_millis(20),
            },
            clock,
        )
        .unwrap();
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let addr = listener.local_addr;
        let run = |send_bad_message: bool| {
            rt.block_on(async {
                let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
                let endpoint = quinn::Endpoint::new(
                    endpoint_config(),
                    None,
                    socket,
                    quinn::default_runtime().unwrap(),
                )
                .unwrap();
                let seen = Arc::new(Mutex::new(None));
                let client = client_config(&sender, receiver.fingerprint(), seen, true).unwrap();
                let conn = tokio::time::timeout(
                    Duration::from_secs(10),
                    endpoint.connect_with(client, addr, "facecodec").unwrap(),
                )
                .await
                .unwrap()
                .unwrap();
                let (mut send, _recv) = conn.open_bi().await.unwrap();
                send.write_all(
                    &Message::Hello {
                        version: 1,
                        join: false,
                    }
                    .encode(),
                )
                .await
                .unwrap();
                conn.send_datagram(vec![0xff; 12].into()).unwrap();
                conn.send_datagram(
                    DatagramHeader {
                        number: 1 << 40,
                        reliable_before: 0,
                    }
                    .frame(b"x")
                    .into(),
                )
                .unwrap();
                conn.send_datagram(
                    DatagramHeader {
                        number: 0,
                        reliable_before: 0,
                    }
                    .frame(&[0x45, 1, 2])
                    .into(),
                )
                .unwrap();
                tokio::time::sleep(Duration::from_millis(200)).await;
                if send_bad_message {
                    send.write_all(&[0x7e, 1, 0]).await.unwrap();
                } else {
                    send.write_all(&Message::Bye { datagrams: 1 }.encode())
                        .await
                        .unwrap();
                    let _ = send.finish();
                }
                let _ = tokio::time::timeout(Duration::from_secs(5), conn.closed()).await;
                endpoint.close(0u32.into(), b"");
            })
        };
        run(true);
        let events = listener.events();
        let mut got = Vec::new();
        while let Ok(e) = events.recv_timeout(Duration::from_secs(10)) {
            let end = matches!(e, ListenEvent::CallEnded(_));
            got.push(e);
            if end {
                break;
            }
        }
        assert!(
            got.iter().any(|e| matches!(e, ListenEvent::Damaged(_))),
            "{got:?}"
        );
        // The junk packet in a good datagram goes to the decoder (which reports it).
        assert!(
            got.iter()
                .any(|e| matches!(e, ListenEvent::Packet { data, .. } if data == &[0x45, 1, 2])),
            "{got:?}"
        );
        match got.last() {
            Some(ListenEvent::CallEnded(s)) => {
                assert!(!s.clean);
                assert!(s.why.contains("unknown message type"), "{}", s.why);
                assert_eq!(s.reorder.refused, 1);
            }
            other => panic!("{other:?}"),
        }
        // The listener is still there: a well-behaved call ends clean.
        run(false);
        let mut last = None;
        while let Ok(e) = events.recv_timeout(Duration::from_secs(10)) {
            if let ListenEvent::CallEnded(s) = e {
                last = Some(s);
                break;
            }
        }
        assert!(last.is_some_and(|s| s.clean));
    }
}
