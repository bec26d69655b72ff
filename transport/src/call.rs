//! The sender's side of a call, sans-IO: what a receiver that connects needs first (the
//! Header, the current texture and calibration), the numbering of one connection's
//! datagrams and stream packets, when a loss calls for a Refresh, and the target rate
//! following the path.

use crate::wire::{DatagramHeader, Message, TRANSPORT_VERSION};
use facecodec_protocol::{read_varint, texture_codec};
use std::time::Duration;

/// The codec byte of a ReferenceTexture packet: the first of its payload.
fn texture_codec_of(packet: &[u8]) -> Option<u8> {
    let (_, length_bytes) = read_varint(packet.get(1..)?)?;
    packet.get(1 + length_bytes).copied()
}

const HEADER: u8 = 0x01;
const TEXTURE: u8 = 0x02;
const RECALIBRATION: u8 = 0x03;
const MOUTH_INTERIOR: u8 = facecodec_protocol::kind::MOUTH_INTERIOR;
const REFRESH: u8 = 0x44;

/// How a packet travels on the current connection.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Route {
    Datagram(Vec<u8>),
    Stream(Vec<u8>),
}

/// Packets made before the first connection are kept this long (by when the first
/// was made): a receiver that answers within it gets the whole stream from frame 0, as
/// from a file; later, it joins the call under way.
pub const OFFLINE_BACKLOG: Duration = Duration::from_secs(1);

/// How long a requested Refresh is waited for before another may be asked (the encoder
/// sends one within a packet interval when it can).
pub const REFRESH_ANSWER: Duration = Duration::from_secs(2);

#[derive(Debug, Default)]
pub struct CallState {
    /// The stream packets a newcomer needs, in the order they were made.
    replay: Vec<Vec<u8>>,
    /// Everything made before the first connection, while it spans at most
    /// [`OFFLINE_BACKLOG`]: (packet, reliable).
    backlog: Vec<(Vec<u8>, bool)>,
    backlog_since: Option<Duration>,
    /// Datagram packets were dropped for want of a connection, or a connection came
    /// before: the next receiver joins a call under way.
    made_datagrams: bool,
    connections: u64,
    datagrams: u64,
    reliable: u64,
    /// Number of the last Refresh datagram sent on this connection.
    last_refresh: Option<u64>,
    /// When a Refresh was asked of the encoder that has not gone out yet.
    refresh_pending: Option<Duration>,
    /// Datagram packets made while no connection could take them.
    pub unsent_datagrams: u64,
}

impl CallState {
    pub fn new() -> CallState {
        CallState::default()
    }

    /// A packet from the encoder at `now` (any clock), before any connection or between
    /// two: kept for the first receiver if it comes soon ([`OFFLINE_BACKLOG`]) and for
    /// the replay a newcomer needs; a datagram packet is dropped (counted) otherwise.
    pub fn offline(&mut self, packet: &[u8], reliable: bool, now: Duration) {
        if reliable {
            self.remember(packet);
        }
        if self.connections == 0 && !self.made_datagrams {
            let since = *self.backlog_since.get_or_insert(now);
            if now.saturating_sub(since) <= OFFLINE_BACKLOG {
                self.backlog.push((packet.to_vec(), reliable));
                return;
            }
            // Too late for the start: the backlog's datagrams are lost.
            self.made_datagrams = true;
            self.unsent_datagrams += self.backlog.iter().filter(|(_, r)| !r).count() as u64;
            self.backlog.clear();
        }
        if !reliable {
            self.made_datagrams = true;
            self.unsent_datagrams += 1;
        }
    }

    /// After [`CallState::connected`] without a join: the packets made before it, to
    /// send first, in order (through [`CallState::route`]).
    pub fn take_backlog(&mut self) -> Vec<(Vec<u8>, bool)> {
        std::mem::take(&mut self.backlog)
    }

    fn remember(&mut self, packet: &[u8]) {
        let kind = packet.first().copied().unwrap_or(0);
        // A texture patch (codec 3) is drawn on its frame's picture, which a newcomer
        // never shows: the whole texture before it is what it needs (SPEC §4.2).
        if kind == TEXTURE && texture_codec_of(packet) == Some(texture_codec::RESIDUAL_PATCH) {
            return;
        }
        // A refinement (codec 4) belongs to the whole texture before it: both replay.
        let refinement =
            kind == TEXTURE && texture_codec_of(packet) == Some(texture_codec::RESIDUAL_REFINEMENT);
        match kind {
            HEADER => self.replay.clear(),
            TEXTURE if refinement => {}
            // The last mouth colour is in force for a newcomer too (SPEC §4.9).
            TEXTURE | RECALIBRATION | MOUTH_INTERIOR => {
                self.replay.retain(|p| p.first() != Some(&kind))
            }
            _ => return,
        }
        self.replay.push(packet.to_vec());
    }

    /// A new connection: its numbering starts at 0, and it opens with these messages
    /// (Hello, then the replay). The bool: the receiver joins a call under way and the
    /// encoder must send a Refresh now.
    pub fn connected(&mut self) -> (Vec<Message>, bool) {
        self.datagrams = 0;
        self.reliable = 0;
        self.last_refresh = None;
        // A second connection is a receiver whose state is unknown (restarted): it
        // joins, whatever was lost.
        let join = self.made_datagrams || self.connections > 0;
        self.connections += 1;
        let mut m = vec![Message::Hello {
            version: TRANSPORT_VERSION,
            join,
        }];
        if !join {
            // The backlog (the whole stream so far) follows instead of the replay.
            return (m, false);
        }
        self.backlog.clear();
        for p in &self.replay {
            m.push(Message::Packet {
                datagrams_before: 0,
                packet: p.clone(),
            });
            self.reliable += 1;
        }
        self.refresh_pending = None;
        (m, join)
    }

    /// How the next packet goes on the connection (`max_datagram`: the connection's
    /// current limit; a larger packet goes on the stream).
    pub fn route(&mut self, packet: &[u8], reliable: bool, max_datagram: usize) -> Route {
        let header = DatagramHeader {
            number: self.datagrams,
            reliable_before: self.reliable,
        };
        let fits = packet.len() + DatagramHeader::overhead(header.number, header.reliable_before)
            <= max_datagram;
        if packet.first() == Some(&REFRESH) {
            // A Refresh covers every loss before it, whichever way it goes.
            self.last_refresh = Some(self.datagrams);
            self.refresh_pending = None;
        }
        if reliable || !fits {
            self.remember(packet);
            self.reliable += 1;
            if !reliable {
                self.made_datagrams = true;
            }
            return Route::Stream(
                Message::Packet {
                    datagrams_before: self.datagrams,
                    packet: packet.to_vec(),
                }
                .encode(),
            );
        }
        self.made_datagrams = true;
        self.datagrams += 1;
        Route::Datagram(header.frame(packet))
    }

    /// Datagrams sent on this connection.
    pub fn datagrams(&self) -> u64 {
        self.datagrams
    }

    pub fn bye(&self) -> Message {
        Message::Bye {
            datagrams: self.datagrams,
        }
    }

    /// The receiver gave up datagrams `first..first + count` (at `now`): whether the
    /// encoder must send a Refresh (not when one went out after them, or is on its way).
    pub fn lost(&mut self, first: u64, count: u64, now: Duration) -> bool {
        let last_lost = first.saturating_add(count.saturating_sub(1));
        let covered = self.last_refresh.is_some_and(|r| r > last_lost);
        self.wants_refresh(!covered, now)
    }

    /// QUIC declared a packet of ours lost (it could not say which): a Refresh unless
    /// one is on its way.
    pub fn quic_loss(&mut self, now: Duration) -> bool {
        self.wants_refresh(true, now)
    }

    /// A joining receiver needs a Refresh at once.
    pub fn joined(&mut self, now: Duration) -> bool {
        self.wants_refresh(true, now)
    }

    fn wants_refresh(&mut self, needed: bool, now: Duration) -> bool {
        // A request the encoder did not answer (no stream yet) does not block the next.
        let pending = self
            .refresh_pending
            .is_some_and(|t| now.saturating_sub(t) < REFRESH_ANSWER);
        if !needed || pending {
            return false;
        }
        self.refresh_pending = Some(now);
        true
    }
}

/// The target rate following the path (SPEC §7.5): a path that cannot carry the rate
/// queues it, and the round trip grows; then the target goes down (at most every 2 s,
/// never under `floor`), and back up towards the user's after 10 s without queueing.
/// Random loss alone is not taken as a sign of a full path (the codec conceals it and
/// the Refresh repairs it; lowering the rate would not help).
#[derive(Debug, Clone)]
pub struct RateFollower {
    user: f64,
    floor: f64,
    current: f64,
    min_rtt: Option<Duration>,
    /// Since when the round trip has been inflated.
    queued_since: Option<Duration>,
    /// Since when it has not been (the climb back counts from here).
    calm_since: Duration,
    last_change: Duration,
}

/// A round trip this much over the least seen (and at least twice it) means a queue.
pub const QUEUE_DELAY: Duration = Duration::from_millis(150);

impl RateFollower {
    pub fn new(user_bps: f64, floor_bps: f64) -> RateFollower {
        RateFollower {
            user: user_bps,
            floor: floor_bps.min(user_bps),
            current: user_bps,
            min_rtt: None,
            queued_since: None,
            calm_since: Duration::ZERO,
            last_change: Duration::ZERO,
        }
    }

    pub fn target(&self) -> f64 {
        self.current
    }

    /// A round-trip sample at `now`: a new target when it changes.
    pub fn sample(&mut self, rtt: Duration, now: Duration) -> Option<f64> {
        let min = *self.min_rtt.get_or_insert(rtt);
        let min = min.min(rtt);
        self.min_rtt = Some(min);
        let queued = rtt > min + QUEUE_DELAY && rtt > 2 * min;
        if queued {
            let since = *self.queued_since.get_or_insert(now);
            if now.saturating_sub(since) >= Duration::from_secs(1)
                && now.saturating_sub(self.last_change) >= Duration::from_secs(2)
                && self.current > self.floor
            {
                return self.change((self.current * 0.7).max(self.floor), now);
            }
        } else {
            if self.queued_since.take().is_some() {
                self.calm_since = now;
            }
            let calm = now.saturating_sub(self.calm_since.max(self.last_change));
            if calm >= Duration::from_secs(10) && self.current < self.user {
                return self.change((self.current * 1.25).min(self.user), now);
            }
        }
        None
    }

    fn change(&mut self, to: f64, now: Duration) -> Option<f64> {
        let to = to.round();
        self.last_change = now;
        ((to - self.current).abs() > 0.5).then(|| {
            self.current = to;
            to
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn packet(kind: u8, tag: u8) -> Vec<u8> {
        vec![kind, 1, tag, 0, 0]
    }

    #[test]
    fn a_newcomer_gets_the_header_the_current_texture_and_calibration() {
        let mut c = CallState::new();
        let s = Duration::from_secs;
        c.offline(&packet(HEADER, 0), true, s(0));
        c.offline(&packet(TEXTURE, 0), true, s(0));
        c.offline(&packet(0x45, 0), false, s(2));
        c.offline(&packet(RECALIBRATION, 1), true, s(3));
        c.offline(&packet(RECALIBRATION, 2), true, s(4));
        // The last mouth colour (SPEC §4.9) is the one in force.
        c.offline(&packet(MOUTH_INTERIOR, 1), true, s(4));
        c.offline(&packet(MOUTH_INTERIOR, 2), true, s(4));
        // A texture's refinement (codec 4) belongs to it: it goes with it, and a new
        // texture drops both.
        let refinement_of = |texture: u8| {
            vec![
                TEXTURE,
                2,
                texture_codec::RESIDUAL_REFINEMENT,
                texture,
                0,
                0,
            ]
        };
        c.offline(&packet(TEXTURE, 0), true, s(4));
        c.offline(&refinement_of(0), true, s(4));
        c.offline(&packet(TEXTURE, 2), true, s(4));
        let refinement = refinement_of(2);
        c.offline(&refinement, true, s(4));
        // A patch after it is no texture a newcomer can draw from.
        c.offline(&packet(TEXTURE, texture_codec::RESIDUAL_PATCH), true, s(5));
        let (messages, join) = c.connected();
        assert!(join);
        assert!(c.take_backlog().is_empty());
        let replayed: Vec<Vec<u8>> = messages
            .iter()
            .filter_map(|m| match m {
                Message::Packet { packet, .. } => Some(packet.clone()),
                _ => None,
            })
            .collect();
        assert_eq!(
            replayed,
            vec![
                packet(HEADER, 0),
                packet(RECALIBRATION, 2),
                packet(MOUTH_INTERIOR, 2),
                packet(TEXTURE, 2),
                refinement
            ]
        );
        assert_eq!(c.unsent_datagrams, 1);
    }

    #[test]
    fn a_receiver_there_within_a_second_gets_the_whole_stream() {
        let mut c = CallState::new();
        let ms = Duration::from_millis;
        c.offline(&packet(HEADER, 0), true, ms(0));
        c.offline(&packet(0x45, 1), false, ms(500));
        let (messages, join) = c.connected();
        assert!(!join);
        assert_eq!(messages.len(), 1, "only the Hello: the backlog follows");
        assert_eq!(
            c.take_backlog(),
            vec![(packet(HEADER, 0), true), (packet(0x45, 1), false)]
        );
        assert_eq!(c.unsent_datagrams, 0);
        // A second connection (a restarted receiver) joins.
        let (_, join) = c.connected();
        assert!(join);
    }

    #[test]
    fn datagrams_are_numbered_after_the_stream_packets_they_follow() {
        let mut c = CallState::new();
        c.connected();
        assert!(matches!(
            c.route(&packet(HEADER, 0), true, 1200),
            Route::Stream(_)
        ));
        let Route::Datagram(d) = c.route(&packet(0x45, 0), false, 1200) else {
            panic!("a small Parameters packet is a datagram")
        };
        let (h, rest) = DatagramHeader::parse(&d).unwrap();
        assert_eq!((h.number, h.reliable_before), (0, 1));
        assert_eq!(rest, &packet(0x45, 0)[..]);
        // Too large for the datagram limit: on the stream.
        assert!(matches!(c.route(&[0x45; 100], false, 50), Route::Stream(_)));
    }

    #[test]
    fn one_refresh_answers_each_loss() {
        let mut c = CallState::new();
        c.connected();
        for _ in 0..3 {
            c.route(&packet(0x45, 0), false, 1200);
        }
        let t = Duration::from_millis;
        assert!(c.lost(1, 1, t(0)));
        // Asked already, not yet sent: no second request.
        assert!(!c.quic_loss(t(100)));
        c.route(&packet(REFRESH, 0), false, 1200); // number 3
        assert!(!c.lost(2, 1, t(200)), "the Refresh came after it");
        assert!(c.lost(3, 1, t(300)), "the Refresh itself was lost");
        // Unanswered (the encoder had no stream yet): asked again after a while.
        assert!(!c.quic_loss(t(1000)));
        assert!(c.quic_loss(t(2400)));
        // A Refresh too large for a datagram goes on the stream and still counts.
        assert!(matches!(
            c.route(&[REFRESH; 100], false, 50),
            Route::Stream(_)
        ));
        assert!(!c.lost(3, 1, t(2500)));
        assert!(c.quic_loss(t(2600)));
    }

    #[test]
    fn the_rate_follows_a_queue_and_comes_back() {
        let mut f = RateFollower::new(1000.0, 300.0);
        let s = Duration::from_secs;
        let ms = Duration::from_millis;
        assert_eq!(f.sample(ms(20), s(0)), None);
        // Random loss or jitter under the queueing threshold: nothing.
        assert_eq!(f.sample(ms(100), s(1)), None);
        // A queue for over a second: down.
        assert_eq!(f.sample(ms(400), s(3)), None);
        assert_eq!(f.sample(ms(400), s(4)), Some(700.0));
        assert_eq!(f.sample(ms(400), s(5)), None);
        assert_eq!(f.sample(ms(400), s(6)), Some(490.0));
        assert_eq!(f.sample(ms(400), s(8)), Some(343.0));
        assert_eq!(f.sample(ms(400), s(10)), Some(300.0));
        assert_eq!(f.sample(ms(400), s(13)), None);
        // The queue drains; 10 s later the rate climbs back.
        assert_eq!(f.sample(ms(20), s(15)), None);
        // Ten seconds without a queue, counted from when it drained.
        assert_eq!(f.sample(ms(20), s(21)), None);
        assert_eq!(f.sample(ms(20), s(25)), Some(375.0));
        assert_eq!(f.target(), 375.0);
    }
}
