//! The receiver's reassembly, sans-IO (time is passed in): datagrams and stream
//! packets of one connection put back into the order they were sent (SPEC §7.3). A
//! datagram is held until the stream packets sent before it have come (Parameters
//! never overtake the Recalibration they follow); a missing datagram is waited for
//! at most the reorder window, then given up as lost and reported.

use std::collections::{BTreeMap, VecDeque};
use std::time::Duration;

/// Datagrams held at most (beyond it the oldest gap is given up at once): with a few
/// datagrams a second this is minutes of reordering, and bounds a hostile sender.
pub const MAX_HELD: usize = 256;
/// A datagram numbered this far past the next expected one is refused (hostile).
pub const MAX_AHEAD: u64 = 1 << 16;

/// What comes out, in the sender's order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Delivery {
    /// A stream packet (SPEC §3 bytes), for the decoder.
    Packet(Vec<u8>),
    /// Datagrams `first .. first + count` were given up (report them to the sender).
    Lost { first: u64, count: u64 },
}

#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct ReorderStats {
    pub datagrams: u64,
    pub stream_packets: u64,
    pub lost: u64,
    /// Came after they were given up, or twice.
    pub late: u64,
    /// Numbered implausibly far ahead.
    pub refused: u64,
    /// Delivered after a later-numbered one had arrived.
    pub reordered: u64,
}

#[derive(Debug)]
pub struct Reassembly {
    window: Duration,
    /// Next datagram number to deliver (or give up).
    next: u64,
    /// Stream packets delivered so far.
    released: u64,
    /// Stream packets waiting: (datagrams sent before it, bytes).
    stream: VecDeque<(u64, Vec<u8>)>,
    /// Datagrams waiting, by number: (stream packets before it, bytes).
    held: BTreeMap<u64, (u64, Vec<u8>)>,
    /// Since when the next datagram is known to be missing (a later one came).
    gap_since: Option<Duration>,
    /// The sender's count of datagrams, once it said goodbye.
    total: Option<u64>,
    out: VecDeque<Delivery>,
    stats: ReorderStats,
}

impl Reassembly {
    pub fn new(window: Duration) -> Reassembly {
        Reassembly {
            window,
            next: 0,
            released: 0,
            stream: VecDeque::new(),
            held: BTreeMap::new(),
            gap_since: None,
            total: None,
            out: VecDeque::new(),
            stats: ReorderStats::default(),
        }
    }

    pub fn stats(&self) -> &ReorderStats {
        &self.stats
    }

    /// A datagram (its header parsed) at time `now`.
    pub fn datagram(&mut self, number: u64, reliable_before: u64, packet: &[u8], now: Duration) {
        if number < self.next || self.held.contains_key(&number) {
            self.stats.late += 1;
            return;
        }
        if number - self.next > MAX_AHEAD {
            self.stats.refused += 1;
            return;
        }
        if self
            .held
            .keys()
            .next_back()
            .is_some_and(|&last| last > number)
        {
            self.stats.reordered += 1;
        }
        self.stats.datagrams += 1;
        self.held.insert(number, (reliable_before, packet.to_vec()));
        if self.held.len() > MAX_HELD {
            self.give_up_gap();
        }
        self.advance(now);
    }

    /// A stream packet (stream order is the sender's order).
    pub fn stream_packet(&mut self, datagrams_before: u64, packet: Vec<u8>, now: Duration) {
        self.stats.stream_packets += 1;
        self.stream.push_back((datagrams_before, packet));
        self.advance(now);
    }

    /// The sender sent `datagrams` in all: the missing ones are given up after the
    /// window, and then [`Reassembly::is_complete`].
    pub fn goodbye(&mut self, datagrams: u64, now: Duration) {
        self.total = Some(datagrams);
        self.advance(now);
    }

    /// Everything the sender said it sent is delivered or given up.
    pub fn is_complete(&self) -> bool {
        self.total.is_some_and(|t| self.next >= t) && self.stream.is_empty() && self.out.is_empty()
    }

    /// When to call [`Reassembly::poll`] again at the latest (a gap's deadline).
    pub fn deadline(&self) -> Option<Duration> {
        self.gap_since.map(|t| t + self.window)
    }

    /// The next delivery, if any is ready at `now`.
    pub fn poll(&mut self, now: Duration) -> Option<Delivery> {
        if self.out.is_empty() {
            self.advance(now);
        }
        self.out.pop_front()
    }

    fn advance(&mut self, now: Duration) {
        loop {
            // A stream packet goes once the datagrams sent before it are done.
            if let Some((before, _)) = self.stream.front() {
                if *before <= self.next {
                    if let Some((_, p)) = self.stream.pop_front() {
                        self.released += 1;
                        self.out.push_back(Delivery::Packet(p));
                    }
                    continue;
                }
            }
            if let Some((reliable_before, _)) = self.held.get(&self.next) {
                if *reliable_before > self.released {
                    // Its stream packets are on their way (the stream is reliable).
                    self.gap_since = None;
                    return;
                }
                if let Some((_, p)) = self.held.remove(&self.next) {
                    self.out.push_back(Delivery::Packet(p));
                }
                self.next += 1;
                self.gap_since = None;
                continue;
            }
            // The next datagram is missing: known to be, once a later one (or a stream
            // packet sent after it, or the goodbye) says it was sent.
            let known_until = self
                .held
                .keys()
                .next()
                .copied()
                .into_iter()
                .chain(self.stream.front().map(|(b, _)| *b))
                .chain(self.total)
                .min();
            let Some(until) = known_until.filter(|&u| u > self.next) else {
                self.gap_since = None;
                return;
            };
            let since = *self.gap_since.get_or_insert(now);
            if now < since + self.window {
                return;
            }
            self.lose(until);
        }
    }

    fn give_up_gap(&mut self) {
        if let Some(&first_held) = self.held.keys().next() {
            if first_held > self.next {
                self.lose(first_held);
            }
        }
    }

    fn lose(&mut self, until: u64) {
        let count = until - self.next;
        self.stats.lost += count;
        self.out.push_back(Delivery::Lost {
            first: self.next,
            count,
        });
        self.next = until;
        self.gap_since = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: Duration = Duration::from_millis(100);

    fn ms(t: u64) -> Duration {
        Duration::from_millis(t)
    }

    fn drain(r: &mut Reassembly, now: Duration) -> Vec<Delivery> {
        std::iter::from_fn(|| r.poll(now)).collect()
    }

    fn p(b: u8) -> Delivery {
        Delivery::Packet(vec![b])
    }

    #[test]
    fn in_order_datagrams_pass_at_once() {
        let mut r = Reassembly::new(W);
        r.stream_packet(0, vec![100], ms(0));
        for n in 0..3 {
            r.datagram(n, 1, &[n as u8], ms(n * 10));
        }
        assert_eq!(drain(&mut r, ms(30)), vec![p(100), p(0), p(1), p(2)]);
        assert_eq!(r.stats().reordered, 0);
    }

    #[test]
    fn a_late_datagram_is_put_back_in_order() {
        let mut r = Reassembly::new(W);
        r.datagram(0, 0, &[0], ms(0));
        r.datagram(2, 0, &[2], ms(10));
        assert_eq!(drain(&mut r, ms(10)), vec![p(0)]);
        r.datagram(1, 0, &[1], ms(50));
        assert_eq!(drain(&mut r, ms(50)), vec![p(1), p(2)]);
        assert_eq!(r.stats().lost, 0);
        assert_eq!(r.stats().reordered, 1);
    }

    #[test]
    fn a_missing_datagram_is_given_up_after_the_window() {
        let mut r = Reassembly::new(W);
        r.datagram(0, 0, &[0], ms(0));
        r.datagram(3, 0, &[3], ms(20));
        assert_eq!(drain(&mut r, ms(20)), vec![p(0)]);
        assert_eq!(r.deadline(), Some(ms(120)));
        assert_eq!(drain(&mut r, ms(119)), vec![]);
        assert_eq!(
            drain(&mut r, ms(120)),
            vec![Delivery::Lost { first: 1, count: 2 }, p(3)]
        );
        // Too late now: dropped, counted.
        r.datagram(1, 0, &[1], ms(130));
        assert_eq!(drain(&mut r, ms(130)), vec![]);
        assert_eq!(r.stats().late, 1);
    }

    #[test]
    fn parameters_wait_for_the_recalibration_sent_before_them() {
        let mut r = Reassembly::new(W);
        r.datagram(0, 0, &[0], ms(0));
        // Datagram 1 was sent after the second stream packet, which is delayed.
        r.datagram(1, 1, &[1], ms(10));
        assert_eq!(drain(&mut r, ms(500)), vec![p(0)]);
        r.stream_packet(1, vec![200], ms(600));
        assert_eq!(drain(&mut r, ms(600)), vec![p(200), p(1)]);
        assert_eq!(r.stats().lost, 0);
    }

    #[test]
    fn the_goodbye_gives_up_the_tail_and_completes() {
        let mut r = Reassembly::new(W);
        r.datagram(0, 0, &[0], ms(0));
        r.goodbye(2, ms(10));
        assert_eq!(drain(&mut r, ms(10)), vec![p(0)]);
        assert!(!r.is_complete());
        assert_eq!(
            drain(&mut r, ms(110)),
            vec![Delivery::Lost { first: 1, count: 1 }]
        );
        assert!(r.is_complete());
    }

    #[test]
    fn hostile_numbers_are_bounded() {
        let mut r = Reassembly::new(W);
        r.datagram(u64::MAX, 0, &[9], ms(0));
        assert_eq!(r.stats().refused, 1);
        for n in 1..=(MAX_HELD as u64 + 1) {
            r.datagram(n, 0, &[1], ms(0));
        }
        // Holding more than MAX_HELD gives the gap up without waiting.
        let got = drain(&mut r, ms(0));
        assert_eq!(got[0], Delivery::Lost { first: 0, count: 1 });
        assert_eq!(got.len(), MAX_HELD + 2);
    }
}
