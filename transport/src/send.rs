//! The sending edge of a call: a thread running QUIC (quinn on a one-thread tokio
//! runtime) that takes the encoder's packets, connects to the receiver (retrying until
//! the connect timeout, then again whenever the connection drops), and reports what
//! the encoder must do (a Refresh after a loss, a packet size, a rate).

use crate::call::{CallState, RateFollower, Route};
use crate::quic::{client_config, endpoint_config, is_tls_refusal};
use crate::verify::Seen;
use crate::wire::{Message, MessageReader, MAX_RECEIVER_MESSAGE};
use crate::{Fingerprint, Identity, TransportError, WireCounts};
use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// One connection attempt lasts this long before a new one starts (QUIC resends its
/// first packet within it, so a receiver that appears is found within about 0.3 s).
const ATTEMPT: Duration = Duration::from_millis(1000);
/// How often the connection's figures are looked at (loss, packet size, round trip).
const TICK: Duration = Duration::from_millis(20);
/// How long the end of a call waits for the receiver to confirm it has everything.
const GOODBYE_WAIT: Duration = Duration::from_secs(3);

#[derive(Debug, Clone)]
pub struct SendOptions {
    /// HOST:PORT of the receiver (`decode --listen`).
    pub addr: String,
    pub identity: Identity,
    /// The receiver's fingerprint: any other certificate is refused.
    pub peer: Fingerprint,
    /// How long to keep trying before the first connection (later drops are retried
    /// for as long as the call goes on).
    pub connect_timeout: Duration,
    /// The target rate asked for, and the lowest the path may push it to.
    pub bitrate_bps: f64,
    pub min_bitrate_bps: f64,
}

/// What the encoder should hear.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum SenderEvent {
    Connected {
        addr: SocketAddr,
        peer: Fingerprint,
        /// The receiver joined a call under way.
        join: bool,
    },
    /// Send a Refresh now (a loss, or a receiver that joined: `join`).
    RefreshWanted { why: &'static str, join: bool },
    /// The largest packet a datagram can carry now.
    MaxPacketBytes(usize),
    /// The path cannot carry the rate (or can again): the new target.
    Bitrate(f64),
    /// The connection dropped; the sender is reconnecting.
    Disconnected { why: String },
    /// The sender stopped for good (a refusal, the connect timeout):
    /// [`CallSender::finish`] returns the error.
    Stopped { why: String },
}

/// What a call's sending side did.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct SendReport {
    pub connections: u64,
    /// Seconds from the start to the first connection.
    pub connect_seconds: Option<f64>,
    pub datagrams: u64,
    pub stream_packets: u64,
    /// Datagram packets made while no receiver was connected.
    pub unsent_datagrams: u64,
    /// Refreshes asked for after losses (or a join).
    pub refresh_requests: u64,
    /// Packets QUIC declared lost.
    pub quic_lost_packets: u64,
    /// UDP traffic of the whole call (all connections): what the network carried.
    pub wire: WireCounts,
    /// The same from the first connection's established handshake on, and its
    /// duration: the steady rate of a call, without the handshake.
    pub wire_after_handshake: WireCounts,
    pub seconds_after_handshake: f64,
    /// Bytes of stream packets handed to the transport after the handshake (the
    /// payload that the wire rate is measured against) and datagram payloads.
    pub payload_bytes_after_handshake: u64,
    /// The target rate as the path made it (seconds since the connection began, bit/s).
    pub rate_changes: Vec<(f64, f64)>,
}

pub(crate) enum Outgoing {
    Packet { data: Vec<u8>, reliable: bool },
    End,
}

/// The sending side of a call, on its own thread.
pub struct CallSender {
    packets: mpsc::UnboundedSender<Outgoing>,
    events: crossbeam_channel::Receiver<SenderEvent>,
    thread: JoinHandle<Result<SendReport, TransportError>>,
}

impl CallSender {
    /// Resolves the address (an unknown host is an error now) and starts connecting.
    pub fn start(options: SendOptions) -> Result<CallSender, TransportError> {
        let addr = resolve(&options.addr)?;
        let (packets, incoming) = mpsc::unbounded_channel();
        let (events_tx, events) = crossbeam_channel::unbounded();
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| TransportError::Io(format!("cannot start the network runtime: {e}")))?;
        let thread = std::thread::Builder::new()
            .name("send".into())
            .spawn(move || {
                let result = runtime.block_on(run(options, addr, incoming, events_tx.clone()));
                if let Err(e) = &result {
                    let _ = events_tx.send(SenderEvent::Stopped { why: e.to_string() });
                }
                result
            })
            .map_err(|e| TransportError::Io(format!("cannot start the network thread: {e}")))?;
        Ok(CallSender {
            packets,
            events,
            thread,
        })
    }

    /// The events (poll with `try_recv` between frames).
    pub fn events(&self) -> crossbeam_channel::Receiver<SenderEvent> {
        self.events.clone()
    }

    /// Queues a packet (`reliable`: it must arrive). False once the sender has stopped
    /// ([`CallSender::finish`] says why).
    pub fn send(&self, data: Vec<u8>, reliable: bool) -> bool {
        self.packets
            .send(Outgoing::Packet { data, reliable })
            .is_ok()
    }

    /// Whether the sender stopped (a refusal, the connect timeout).
    pub fn has_stopped(&self) -> bool {
        self.thread.is_finished()
    }

    /// The end of the stream: everything queued is sent, the receiver told, and the
    /// connection closed once it has it all (a few seconds at most).
    pub fn finish(self) -> Result<SendReport, TransportError> {
        let _ = self.packets.send(Outgoing::End);
        self.thread
            .join()
            .unwrap_or_else(|_| Err(TransportError::Io("the network thread panicked".into())))
    }
}

/// A client endpoint on a new UDP port, of the family of `to`.
pub(crate) fn client_endpoint(to: SocketAddr) -> Result<quinn::Endpoint, TransportError> {
    let bind: SocketAddr = if to.is_ipv4() {
        (std::net::Ipv4Addr::UNSPECIFIED, 0).into()
    } else {
        (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
    };
    let socket = std::net::UdpSocket::bind(bind)
        .map_err(|e| TransportError::Io(format!("cannot open a UDP socket: {e}")))?;
    let runtime =
        quinn::default_runtime().ok_or_else(|| TransportError::Io("no async runtime".into()))?;
    quinn::Endpoint::new(endpoint_config(), None, socket, runtime)
        .map_err(|e| TransportError::Io(format!("cannot start QUIC: {e}")))
}

pub(crate) fn resolve(addr: &str) -> Result<SocketAddr, TransportError> {
    let err = |why: String| TransportError::Address {
        addr: addr.to_string(),
        why,
    };
    let mut found = addr
        .to_socket_addrs()
        .map_err(|e| err(format!("not a HOST:PORT that resolves ({e})")))?;
    found
        .next()
        .ok_or_else(|| err("the name resolves to no address".into()))
}

pub(crate) fn seen_fingerprint(seen: &Seen) -> Option<Fingerprint> {
    seen.lock().ok().and_then(|s| *s)
}

async fn run(
    options: SendOptions,
    addr: SocketAddr,
    mut incoming: mpsc::UnboundedReceiver<Outgoing>,
    events: crossbeam_channel::Sender<SenderEvent>,
) -> Result<SendReport, TransportError> {
    let seen: Seen = Arc::new(Mutex::new(None));
    let client = client_config(&options.identity, options.peer, seen.clone(), true)?;
    let addr_text = options.addr.clone();
    let start = Instant::now();
    let mut call = CallState::new();
    let mut report = SendReport::default();
    let mut closed_wire = WireCounts::default();
    let mut follower = RateFollower::new(options.bitrate_bps, options.min_bitrate_bps);
    let mut handshake_mark: Option<(Instant, WireCounts)> = None;
    let send_event = |e: SenderEvent| {
        let _ = events.send(e);
    };
    loop {
        // Connect, retrying; the encoder's packets meanwhile feed the replay.
        let deadline = (report.connections == 0).then(|| start + options.connect_timeout);
        let attempt = Attempt {
            client: &client,
            addr,
            addr_text: &addr_text,
            seen: &seen,
            expected: options.peer,
            ours: options.identity.fingerprint(),
            deadline,
            connect_timeout: options.connect_timeout,
            start,
        };
        let Some((endpoint, conn)) = attempt.run(&mut call, &mut incoming).await? else {
            report.unsent_datagrams = call.unsent_datagrams;
            report.wire = closed_wire;
            if report.connections == 0 {
                return Err(TransportError::EndedBeforeConnect {
                    addr: addr_text,
                    seconds: start.elapsed().as_secs_f64(),
                });
            }
            return Ok(report);
        };
        report.connections += 1;
        report
            .connect_seconds
            .get_or_insert(start.elapsed().as_secs_f64());
        let peer = seen_fingerprint(&seen).unwrap_or(options.peer);
        match serve(
            &conn,
            &mut call,
            &mut incoming,
            &mut follower,
            &mut report,
            &mut handshake_mark,
            &closed_wire,
            &send_event,
            peer,
            options.identity.fingerprint(),
        )
        .await
        {
            Ok(Served::Ended) => {
                conn.close(0u32.into(), b"end of call");
                closed_wire.add(&WireCounts::of(&conn.stats()));
                report.wire = closed_wire;
                report.quic_lost_packets += conn.stats().path.lost_packets;
                report.unsent_datagrams = call.unsent_datagrams;
                endpoint.close(0u32.into(), b"bye");
                let _ = tokio::time::timeout(Duration::from_secs(1), endpoint.wait_idle()).await;
                return Ok(report);
            }
            Ok(Served::Dropped(why)) => {
                closed_wire.add(&WireCounts::of(&conn.stats()));
                report.quic_lost_packets += conn.stats().path.lost_packets;
                send_event(SenderEvent::Disconnected { why });
            }
            Err(e) => return Err(e),
        }
    }
}

pub(crate) enum Served {
    Ended,
    Dropped(String),
}

/// Connecting to a listener, retrying until it answers or the deadline passes; the
/// encoder's packets meanwhile go to the call's backlog and replay.
pub(crate) struct Attempt<'a> {
    pub client: &'a quinn::ClientConfig,
    pub addr: SocketAddr,
    pub addr_text: &'a str,
    pub seen: &'a Seen,
    pub expected: Fingerprint,
    pub ours: Fingerprint,
    pub deadline: Option<Instant>,
    pub connect_timeout: Duration,
    pub start: Instant,
}

impl Attempt<'_> {
    /// The connection (and its endpoint, to keep while it lasts), or None when the
    /// encoder ended first. Each attempt has an endpoint (a UDP port) of its own: the
    /// listener routes by address (zero-length connection IDs), so an abandoned
    /// attempt it half-opened cannot capture the next one. An attempt the listener has
    /// answered is carried through, however long the handshake takes.
    pub(crate) async fn run(
        &self,
        call: &mut CallState,
        incoming: &mut mpsc::UnboundedReceiver<Outgoing>,
    ) -> Result<Option<(quinn::Endpoint, quinn::Connection)>, TransportError> {
        loop {
            if self.deadline.is_some_and(|d| Instant::now() >= d) {
                return Err(TransportError::ConnectTimeout {
                    addr: self.addr_text.to_string(),
                    seconds: self.connect_timeout.as_secs_f64(),
                });
            }
            let endpoint = client_endpoint(self.addr)?;
            let mut connecting = endpoint
                .connect_with(self.client.clone(), self.addr, "facecodec")
                .map_err(|e| TransportError::Connection {
                    addr: self.addr_text.to_string(),
                    why: e.to_string(),
                })?;
            // First the listener's answer (its handshake data), within ATTEMPT.
            let heard = tokio::time::timeout(ATTEMPT, connecting.handshake_data());
            let Some(answered) = self.meanwhile(heard, call, incoming).await else {
                return Ok(None);
            };
            match answered {
                Err(_) => continue, // nobody there yet: a new attempt, a new port
                Ok(Err(e)) => {
                    self.failed(&e).await?;
                    continue;
                }
                Ok(Ok(_)) => {}
            }
            // Then the rest of the handshake.
            let done = tokio::time::timeout(crate::quic::IDLE_TIMEOUT, connecting);
            let Some(result) = self.meanwhile(done, call, incoming).await else {
                return Ok(None);
            };
            match result {
                Ok(Ok(conn)) => return Ok(Some((endpoint, conn))),
                Ok(Err(e)) => self.failed(&e).await?,
                Err(_) => {}
            }
        }
    }

    /// Drives `step` while the encoder's packets go to the backlog and replay; None
    /// when the encoder ended first.
    async fn meanwhile<F: std::future::Future>(
        &self,
        step: F,
        call: &mut CallState,
        incoming: &mut mpsc::UnboundedReceiver<Outgoing>,
    ) -> Option<F::Output> {
        tokio::pin!(step);
        loop {
            tokio::select! {
                result = &mut step => return Some(result),
                message = incoming.recv() => match message {
                    Some(Outgoing::Packet { data, reliable }) => {
                        call.offline(&data, reliable, self.start.elapsed())
                    }
                    Some(Outgoing::End) | None => return None,
                },
            }
        }
    }

    /// A failed attempt: a refusal ends the connecting (no retry); anything else is
    /// tried again shortly.
    async fn failed(&self, e: &quinn::ConnectionError) -> Result<(), TransportError> {
        if let Some(refusal) = self.refusal(e) {
            return Err(refusal);
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
        Ok(())
    }

    /// The refusal a failed handshake means, if it was one (no retry then).
    fn refusal(&self, e: &quinn::ConnectionError) -> Option<TransportError> {
        if !is_tls_refusal(e) {
            return None;
        }
        match seen_fingerprint(self.seen) {
            Some(got) if got != self.expected => Some(TransportError::WrongPeer {
                addr: self.addr_text.to_string(),
                got,
                expected: self.expected,
            }),
            _ => Some(TransportError::NotAllowed {
                addr: self.addr_text.to_string(),
                ours: self.ours,
            }),
        }
    }
}

#[allow(clippy::too_many_arguments)]
pub(crate) async fn serve(
    conn: &quinn::Connection,
    call: &mut CallState,
    incoming: &mut mpsc::UnboundedReceiver<Outgoing>,
    follower: &mut RateFollower,
    report: &mut SendReport,
    handshake_mark: &mut Option<(Instant, WireCounts)>,
    closed_wire: &WireCounts,
    send_event: &impl Fn(SenderEvent),
    peer: Fingerprint,
    ours: Fingerprint,
) -> Result<Served, TransportError> {
    let addr = conn.remote_address();
    let dropped = |e: &dyn std::fmt::Display| Served::Dropped(e.to_string());
    // TLS 1.3: the listener checks our certificate after our side of the handshake is
    // done, so "connected" waits for its confirmation (HANDSHAKE_DONE), and a refusal
    // shows as a close: either way, at once.
    let refused = || {
        conn.close_reason()
            .filter(is_tls_refusal)
            .map(|_| TransportError::NotAllowed {
                addr: addr.to_string(),
                ours,
            })
    };
    let confirmed = async {
        // (A listening side, in a two-way call, sends the HANDSHAKE_DONE instead.)
        let done =
            |s: quinn::ConnectionStats| s.frame_rx.handshake_done + s.frame_tx.handshake_done;
        while done(conn.stats()) == 0 && conn.close_reason().is_none() {
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
    };
    let _ = tokio::time::timeout(crate::quic::IDLE_TIMEOUT, confirmed).await;
    if let Some(e) = refused() {
        return Err(e);
    }
    let (mut send, mut recv) = match conn.open_bi().await {
        Ok(s) => s,
        Err(e) => return refused().map_or(Ok(dropped(&e)), Err),
    };
    let (hello, join) = call.connected();
    report.stream_packets += hello
        .iter()
        .filter(|m| matches!(m, Message::Packet { .. }))
        .count() as u64;
    for m in hello {
        if let Err(e) = send.write_all(&m.encode()).await {
            return refused().map_or(Ok(dropped(&e)), Err);
        }
    }
    send_event(SenderEvent::Connected { addr, peer, join });
    // A receiver there from the start gets what was made before it answered.
    for (data, reliable) in call.take_backlog() {
        report.payload_bytes_after_handshake += data.len() as u64;
        let limit = conn.max_datagram_size().unwrap_or(0);
        match call.route(&data, reliable, limit) {
            Route::Stream(bytes) => {
                report.stream_packets += 1;
                if let Err(e) = send.write_all(&bytes).await {
                    return refused().map_or(Ok(dropped(&e)), Err);
                }
            }
            Route::Datagram(bytes) => {
                report.datagrams += 1;
                if let Err(e) = conn.send_datagram(bytes.into()) {
                    return refused().map_or(Ok(dropped(&e)), Err);
                }
            }
        }
    }
    if join && call.joined(Duration::ZERO) {
        report.refresh_requests += 1;
        send_event(SenderEvent::RefreshWanted {
            why: "a receiver joined the call",
            join: true,
        });
    }
    if handshake_mark.is_none() {
        let mut w = *closed_wire;
        w.add(&WireCounts::of(&conn.stats()));
        *handshake_mark = Some((Instant::now(), w));
    }
    let mut max_packet = 0usize;
    let mut lost_seen = conn.stats().path.lost_packets;
    let mut feedback = MessageReader::new(MAX_RECEIVER_MESSAGE);
    let mut buf = vec![0u8; 512];
    let mut tick = tokio::time::interval(TICK);
    let started = Instant::now();
    loop {
        tokio::select! {
            message = incoming.recv() => match message {
                Some(Outgoing::Packet { data, reliable }) => {
                    let limit = conn.max_datagram_size().unwrap_or(0);
                    report.payload_bytes_after_handshake += data.len() as u64;
                    match call.route(&data, reliable, limit) {
                        Route::Stream(bytes) => {
                            report.stream_packets += 1;
                            if let Err(e) = send.write_all(&bytes).await {
                                return refused().map_or(Ok(dropped(&e)), Err);
                            }
                        }
                        Route::Datagram(bytes) => {
                            report.datagrams += 1;
                            if let Err(e) = conn.send_datagram(bytes.into()) {
                                return refused().map_or(Ok(dropped(&e)), Err);
                            }
                        }
                    }
                }
                Some(Outgoing::End) | None => {
                    let _ = send.write_all(&call.bye().encode()).await;
                    let _ = send.finish();
                    // The receiver ends its side of the stream once it has everything
                    // (or gave up the rest); a one-way receiver then closes.
                    let _ = tokio::time::timeout(GOODBYE_WAIT, async {
                        while let Ok(Some(_)) = recv.read(&mut buf).await {}
                    })
                    .await;
                    finish_report(report, handshake_mark, closed_wire, conn);
                    return Ok(Served::Ended);
                }
            },
            read = recv.read(&mut buf) => match read {
                Ok(Some(n)) => {
                    feedback.feed(&buf[..n]);
                    while let Some(m) = feedback.poll()? {
                        if let Message::Lost { first, count } = m {
                            if call.lost(first, count, started.elapsed()) {
                                report.refresh_requests += 1;
                                send_event(SenderEvent::RefreshWanted { why: "the receiver lost a packet", join: false });
                            }
                        }
                    }
                }
                Ok(None) => {
                    // The receiver closed its side: it wants nothing more. Wait for the
                    // connection to end.
                    let e = conn.closed().await;
                    return refused().map_or(Ok(dropped(&e)), Err);
                }
                Err(e) => return refused().map_or(Ok(dropped(&e)), Err),
            },
            _ = tick.tick() => {
                let stats = conn.stats();
                if stats.path.lost_packets > lost_seen {
                    lost_seen = stats.path.lost_packets;
                    if call.quic_loss(started.elapsed()) {
                        report.refresh_requests += 1;
                        send_event(SenderEvent::RefreshWanted { why: "a packet was lost", join: false });
                    }
                }
                let limit = conn.max_datagram_size().unwrap_or(0);
                // The encoder's packets leave room for our datagram header (≤ 10 bytes
                // for a call of any length).
                let packet_limit = limit.saturating_sub(10);
                if packet_limit != max_packet && packet_limit > 0 {
                    max_packet = packet_limit;
                    send_event(SenderEvent::MaxPacketBytes(packet_limit));
                }
                if let Some(b) = follower.sample(stats.path.rtt, started.elapsed()) {
                    report.rate_changes.push((started.elapsed().as_secs_f64(), b));
                    send_event(SenderEvent::Bitrate(b));
                }
            }
            e = conn.closed() => {
                if is_tls_refusal(&e) {
                    // TLS 1.3: the receiver checks our certificate after we finished
                    // our side of the handshake, so its refusal comes as a close.
                    return Err(TransportError::NotAllowed {
                        addr: addr.to_string(),
                        ours,
                    });
                }
                return refused().map_or(Ok(dropped(&e)), Err);
            }
        }
    }
}

fn finish_report(
    report: &mut SendReport,
    handshake_mark: &Option<(Instant, WireCounts)>,
    closed_wire: &WireCounts,
    conn: &quinn::Connection,
) {
    let mut total = *closed_wire;
    total.add(&WireCounts::of(&conn.stats()));
    if let Some((at, mark)) = handshake_mark {
        report.wire_after_handshake = total.minus(mark);
        report.seconds_after_handshake = at.elapsed().as_secs_f64();
    }
}
