//! A two-way call over one connection: each side sends its stream (as [`CallSender`]
//! does) and receives the other's (as [`Listener`] does), on the same QUIC connection:
//! one media stream opened by each side, datagrams both ways. One side listens (the
//! QUIC server, allowing the other's fingerprint), the other connects (pinning the
//! listener's).
//!
//! [`CallSender`]: crate::CallSender
//! [`Listener`]: crate::Listener

use crate::call::{CallState, RateFollower};
use crate::listen::{inbound, refusal_or_failure, HANDSHAKE_WAIT};
use crate::quic::{client_config, endpoint_config, server_config};
use crate::send::{resolve, seen_fingerprint, serve, Attempt, Outgoing, Served};
use crate::verify::Seen;
use crate::{
    CallSummary, Fingerprint, Identity, ListenEvent, SendReport, SenderEvent, TransportError,
    WireCounts,
};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// How long the other side's stream may go on after ours has ended (its user hangs
/// up when told ours ended).
pub const END_WAIT: Duration = Duration::from_secs(10);

/// Which side of the handshake this peer is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Role {
    /// Wait on this address for the other peer (whose fingerprint must be allowed).
    Listen(SocketAddr),
    /// Connect to HOST:PORT (whose fingerprint must be the expected one).
    Connect(String),
}

#[derive(Debug, Clone)]
pub struct PeerOptions {
    pub role: Role,
    pub identity: Identity,
    /// Listen: the fingerprints allowed in; connect: exactly the one expected.
    pub peers: Vec<Fingerprint>,
    pub connect_timeout: Duration,
    pub bitrate_bps: f64,
    pub min_bitrate_bps: f64,
    pub reorder_window: Duration,
}

/// One peer of a two-way call, on its own thread.
pub struct CallPeer {
    /// The address listened on (the listening side).
    pub local_addr: Option<SocketAddr>,
    packets: mpsc::UnboundedSender<Outgoing>,
    sender_events: crossbeam_channel::Receiver<SenderEvent>,
    incoming: crossbeam_channel::Receiver<ListenEvent>,
    thread: JoinHandle<Result<(SendReport, Option<CallSummary>), TransportError>>,
}

impl CallPeer {
    /// Binds (listening: a port in use is an error now) or resolves (connecting), and
    /// starts. `now`: the clock that stamps arrivals.
    pub fn start(options: PeerOptions, now: fn() -> Duration) -> Result<CallPeer, TransportError> {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| TransportError::Io(format!("cannot start the network runtime: {e}")))?;
        let seen: Seen = Arc::new(Mutex::new(None));
        let (endpoint, local_addr, remote) = match &options.role {
            Role::Listen(addr) => {
                let bind_err = |why: String| TransportError::Bind {
                    addr: addr.to_string(),
                    why,
                };
                let socket = std::net::UdpSocket::bind(addr).map_err(|e| {
                    bind_err(if e.kind() == std::io::ErrorKind::AddrInUse {
                        "the port is in use; choose another, or 0 for any free one".into()
                    } else {
                        e.to_string()
                    })
                })?;
                let local = socket.local_addr().map_err(|e| bind_err(e.to_string()))?;
                let server =
                    server_config(&options.identity, options.peers.clone(), seen.clone(), true)?;
                let _guard = runtime.enter();
                let rt = quinn::default_runtime()
                    .ok_or_else(|| TransportError::Io("no async runtime".into()))?;
                let e = quinn::Endpoint::new(endpoint_config(), Some(server), socket, rt)
                    .map_err(|e| bind_err(e.to_string()))?;
                (Some(e), Some(local), None)
            }
            // The connecting side makes an endpoint per attempt (`Attempt`).
            Role::Connect(host) => (None, None, Some((resolve(host)?, host.clone()))),
        };
        let (packets, outgoing) = mpsc::unbounded_channel();
        let (sender_tx, sender_events) = crossbeam_channel::unbounded();
        let (incoming_tx, incoming) = crossbeam_channel::unbounded();
        let thread = std::thread::Builder::new()
            .name("call".into())
            .spawn(move || {
                let result = runtime.block_on(run(
                    endpoint,
                    remote,
                    options,
                    seen,
                    outgoing,
                    sender_tx.clone(),
                    incoming_tx,
                    now,
                ));
                if let Err(e) = &result {
                    let _ = sender_tx.send(SenderEvent::Stopped { why: e.to_string() });
                }
                result
            })
            .map_err(|e| TransportError::Io(format!("cannot start the network thread: {e}")))?;
        Ok(CallPeer {
            local_addr,
            packets,
            sender_events,
            incoming,
            thread,
        })
    }

    /// What our encoder should hear (as from a [`crate::CallSender`]).
    pub fn sender_events(&self) -> crossbeam_channel::Receiver<SenderEvent> {
        self.sender_events.clone()
    }

    /// The other side's stream, and refused peers (as from a [`crate::Listener`]).
    pub fn incoming(&self) -> crossbeam_channel::Receiver<ListenEvent> {
        self.incoming.clone()
    }

    /// Queues one of our packets; false once the call has stopped.
    pub fn send(&self, data: Vec<u8>, reliable: bool) -> bool {
        self.packets
            .send(Outgoing::Packet { data, reliable })
            .is_ok()
    }

    /// Our stream ends (after the packets queued): the other side is told by our Bye.
    /// Its stream still comes in until it ends too (`incoming` says CallEnded).
    pub fn end_stream(&self) {
        let _ = self.packets.send(Outgoing::End);
    }

    /// Ends our stream (if not yet) and waits for the call to close: both streams
    /// ended, or the other side's given [`END_WAIT`] more after ours.
    pub fn finish(self) -> Result<(SendReport, Option<CallSummary>), TransportError> {
        self.end_stream();
        self.thread
            .join()
            .unwrap_or_else(|_| Err(TransportError::Io("the network thread panicked".into())))
    }
}

#[allow(clippy::too_many_arguments)]
async fn run(
    listening: Option<quinn::Endpoint>,
    remote: Option<(SocketAddr, String)>,
    options: PeerOptions,
    seen: Seen,
    mut outgoing: mpsc::UnboundedReceiver<Outgoing>,
    sender_events: crossbeam_channel::Sender<SenderEvent>,
    incoming: crossbeam_channel::Sender<ListenEvent>,
    now: fn() -> Duration,
) -> Result<(SendReport, Option<CallSummary>), TransportError> {
    let start = Instant::now();
    let mut call = CallState::new();
    let ours = options.identity.fingerprint();
    let (endpoint, conn) = match (&remote, listening) {
        (Some((addr, text)), _) => {
            let expected = options
                .peers
                .first()
                .copied()
                .ok_or_else(|| TransportError::Io("no peer fingerprint to expect".into()))?;
            let client = client_config(&options.identity, expected, seen.clone(), true)?;
            let attempt = Attempt {
                client: &client,
                addr: *addr,
                addr_text: text,
                seen: &seen,
                expected,
                ours,
                deadline: Some(start + options.connect_timeout),
                connect_timeout: options.connect_timeout,
                start,
            };
            match attempt.run(&mut call, &mut outgoing).await? {
                Some(pair) => pair,
                None => {
                    return Err(TransportError::EndedBeforeConnect {
                        addr: text.clone(),
                        seconds: start.elapsed().as_secs_f64(),
                    })
                }
            }
        }
        (None, None) => {
            return Err(TransportError::Io(
                "neither listening nor connecting".into(),
            ))
        }
        (None, Some(endpoint)) => loop {
            // The first allowed peer that connects; refused ones are reported.
            let accepted = tokio::select! {
                i = endpoint.accept() => i,
                m = outgoing.recv() => {
                    match m {
                        Some(Outgoing::Packet { data, reliable }) => {
                            call.offline(&data, reliable, start.elapsed());
                            continue;
                        }
                        Some(Outgoing::End) | None => {
                            return Err(TransportError::EndedBeforeConnect {
                                addr: endpoint
                                    .local_addr()
                                    .map_or_else(|_| "this side".into(), |a| a.to_string()),
                                seconds: start.elapsed().as_secs_f64(),
                            })
                        }
                    }
                }
            };
            let Some(incoming_conn) = accepted else {
                return Err(TransportError::Io("the endpoint closed".into()));
            };
            let from = incoming_conn.remote_address();
            match tokio::time::timeout(HANDSHAKE_WAIT, incoming_conn).await {
                Ok(Ok(c)) => break (endpoint, c),
                Ok(Err(e)) => {
                    let _ = incoming.send(refusal_or_failure(from, &e, &seen, &options.peers));
                }
                Err(_) => {
                    let _ = incoming.send(ListenEvent::AttemptFailed {
                        from,
                        why: format!("no handshake within {} s", HANDSHAKE_WAIT.as_secs()),
                    });
                }
            }
        },
    };
    let peer = match &remote {
        Some(_) => seen_fingerprint(&seen).unwrap_or(ours),
        None => conn
            .peer_identity()
            .and_then(|i| {
                i.downcast::<Vec<quinn::rustls::pki_types::CertificateDer<'static>>>()
                    .ok()
            })
            .and_then(|certs| certs.first().map(|c| Fingerprint::of(c)))
            .ok_or_else(|| TransportError::Io("the peer has no certificate".into()))?,
    };
    let mut report = SendReport {
        connections: 1,
        connect_seconds: Some(start.elapsed().as_secs_f64()),
        ..SendReport::default()
    };
    let mut follower = RateFollower::new(options.bitrate_bps, options.min_bitrate_bps);
    let mut mark = None;
    let closed = WireCounts::default();
    let send_event = |e: SenderEvent| {
        let _ = sender_events.send(e);
    };
    let (sent, received) = {
        let outbound = serve(
            &conn,
            &mut call,
            &mut outgoing,
            &mut follower,
            &mut report,
            &mut mark,
            &closed,
            &send_event,
            peer,
            ours,
        );
        let inbound = async {
            let s = inbound(&conn, peer, options.reorder_window, &incoming, now, false).await;
            let _ = incoming.send(ListenEvent::CallEnded(s.clone()));
            s
        };
        tokio::pin!(outbound, inbound);
        let (mut sent, mut received) = (None, None);
        while sent.is_none() || received.is_none() {
            tokio::select! {
                s = &mut outbound, if sent.is_none() => sent = Some(s),
                r = &mut inbound, if received.is_none() => received = Some(r),
                // Our side has ended; the other's gets a while to end too.
                _ = tokio::time::sleep(END_WAIT), if sent.is_some() => break,
            }
        }
        (sent.unwrap_or(Ok(Served::Ended)), received)
    };
    report.wire = WireCounts::of(&conn.stats());
    report.quic_lost_packets = conn.stats().path.lost_packets;
    report.unsent_datagrams = call.unsent_datagrams;
    conn.close(0u32.into(), b"end of call");
    let _ = tokio::time::timeout(Duration::from_secs(1), endpoint.wait_idle()).await;
    if let Served::Dropped(why) = sent? {
        send_event(SenderEvent::Disconnected { why });
    }
    Ok((report, received))
}
