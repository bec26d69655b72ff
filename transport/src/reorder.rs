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
/// A datagram numbered this far past the next expected one is refused (hostile), and a
/// count this far ahead (a stream packet's `datagrams_before`, the goodbye's) is a
/// protocol violation.
pub const MAX_AHEAD: u64 = 1 << 16;
/// Bytes of stream packets waiting for their datagrams at most (a texture is ≤ 4 MiB).
pub const MAX_STREAM_BYTES: usize = 16 << 20;
/// How long a datagram may wait for the stream packets it follows: they come on a
/// reliable stream, so a longer wait is a sender that lies about them.
pub const MAX_BLOCKED: Duration = Duration::from_secs(10);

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
    /// Stream packets waiting: (datagrams sent before it, bytes, arrival).
    stream: VecDeque<(u64, Vec<u8>, Duration)>,
    stream_bytes: usize,
    /// Datagrams waiting, by number: (stream packets before it, bytes, arrival).
    held: BTreeMap<u64, (u64, Vec<u8>, Duration)>,
    /// The sender's count of datagrams, once it said goodbye, and when.
    total: Option<(u64, Duration)>,
    /// What the sender did that breaks SPEC §7 (the call should end).
    violation: Option<String>,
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
            stream_bytes: 0,
            held: BTreeMap::new(),
            total: None,
            violation: None,
            out: VecDeque::new(),
            stats: ReorderStats::default(),
        }
    }

    pub fn stats(&self) -> &ReorderStats {
        &self.stats
    }

    /// Set when the sender broke SPEC §7 (counts that contradict each other, limits):
    /// the receiver ends the call with this reason.
    pub fn violation(&self) -> Option<&str> {
        self.violation.as_deref()
    }

    fn violate(&mut self, why: String) {
        self.violation.get_or_insert(why);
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
        self.held
            .insert(number, (reliable_before, packet.to_vec(), now));
        if self.held.len() > MAX_HELD {
            self.give_up_gap();
            self.advance(now);
            if self.held.len() > MAX_HELD {
                // The next datagram is there but waits for stream packets that do not
                // come while more and more datagrams pile up behind it.
                self.violate(format!(
                    "over {MAX_HELD} datagrams held waiting for stream packets"
                ));
                self.held.clear();
            }
        }
        self.advance(now);
    }

    /// A stream packet (stream order is the sender's order).
    pub fn stream_packet(&mut self, datagrams_before: u64, packet: Vec<u8>, now: Duration) {
        if datagrams_before > self.next.saturating_add(MAX_AHEAD) {
            return self.violate(format!(
                "a stream packet said to follow {datagrams_before} datagrams, {} are known",
                self.next
            ));
        }
        self.stats.stream_packets += 1;
        self.stream_bytes += packet.len();
        if self.stream_bytes > MAX_STREAM_BYTES {
            return self.violate(format!(
                "over {MAX_STREAM_BYTES} bytes of stream packets waiting for datagrams"
            ));
        }
        self.stream.push_back((datagrams_before, packet, now));
        self.advance(now);
    }

    /// The sender sent `datagrams` in all: the missing ones are given up after the
    /// window, and then [`Reassembly::is_complete`].
    pub fn goodbye(&mut self, datagrams: u64, now: Duration) {
        if datagrams > self.next.saturating_add(MAX_AHEAD) {
            return self.violate(format!(
                "a goodbye after {datagrams} datagrams, {} are known",
                self.next
            ));
        }
        self.total = Some((datagrams, now));
        self.advance(now);
    }

    /// Everything the sender said it sent is delivered or given up.
    pub fn is_complete(&self) -> bool {
        self.total.is_some_and(|(t, _)| self.next >= t)
            && self.stream.is_empty()
            && self.out.is_empty()
    }

    /// When to call [`Reassembly::poll`] again at the latest (a gap's deadline, or a
    /// blocked datagram's limit).
    pub fn deadline(&self) -> Option<Duration> {
        match self.held.get(&self.next) {
            Some((_, _, arrived)) => Some(*arrived + MAX_BLOCKED),
            None => self.gap().map(|(_, since)| since + self.window),
        }
    }

    /// The next delivery, if any is ready at `now`.
    pub fn poll(&mut self, now: Duration) -> Option<Delivery> {
        if self.out.is_empty() {
            self.advance(now);
        }
        self.out.pop_front()
    }

    /// The missing run of datagrams from `next`, if something shows they were sent:
    /// (where it ends, since when it is known). Each gap is timed from its own earliest
    /// evidence (a later datagram, a later stream packet, the goodbye), so gaps that
    /// follow one another are given up within one window each, not one after another.
    fn gap(&self) -> Option<(u64, Duration)> {
        if self.held.contains_key(&self.next) {
            return None;
        }
        let until = self
            .held
            .keys()
            .next()
            .copied()
            .into_iter()
            .chain(self.stream.front().map(|(b, _, _)| *b))
            .chain(self.total.map(|(t, _)| t))
            .min()
            .filter(|&u| u > self.next)?;
        let since = self
            .held
            .values()
            .map(|(_, _, t)| *t)
            .chain(
                self.stream
                    .iter()
                    .filter(|(b, _, _)| *b > self.next)
                    .map(|(_, _, t)| *t),
            )
            .chain(self.total.filter(|(t, _)| *t > self.next).map(|(_, at)| at))
            .min()?;
        Some((until, since))
    }

    fn advance(&mut self, now: Duration) {
        loop {
            if self.violation.is_some() {
                return;
            }
            // A stream packet goes once the datagrams sent before it are done.
            if let Some((before, _, _)) = self.stream.front() {
                if *before <= self.next {
                    if let Some((_, p, _)) = self.stream.pop_front() {
                        self.stream_bytes -= p.len();
                        self.released += 1;
                        self.out.push_back(Delivery::Packet(p));
                    }
                    continue;
                }
            }
            if let Some((reliable_before, _, arrived)) = self.held.get(&self.next) {
                if *reliable_before > self.released {
                    // Its stream packets are on their way (the stream is reliable) unless
                    // the first waiting one itself waits for this datagram: a sender
                    // whose counts contradict each other.
                    if self.stream.front().is_some_and(|(b, _, _)| *b > self.next) {
                        return self.violate(format!(
                            "datagram {} and the stream packet after it each wait for the other",
                            self.next
                        ));
                    }
                    if now.saturating_sub(*arrived) > MAX_BLOCKED {
                        return self.violate(format!(
                            "datagram {} waited over {} s for stream packets that did not come",
                            self.next,
                            MAX_BLOCKED.as_secs()
                        ));
                    }
                    return;
                }
                if let Some((_, p, _)) = self.held.remove(&self.next) {
                    self.out.push_back(Delivery::Packet(p));
                }
                self.next += 1;
                continue;
            }
            // The next datagram is missing: given up a window after its absence showed.
            let Some((until, since)) = self.gap() else {
                return;
            };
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
    fn each_gap_is_timed_from_its_own_evidence() {
        let mut r = Reassembly::new(Duration::from_millis(60));
        r.datagram(0, 0, &[0], ms(0));
        r.datagram(2, 0, &[2], ms(10));
        r.datagram(4, 0, &[4], ms(20));
        assert_eq!(drain(&mut r, ms(69)), vec![p(0)]);
        // Datagram 1 was known missing from 10 ms, 3 from 20 ms: both given up by 80 ms.
        assert_eq!(
            drain(&mut r, ms(80)),
            vec![
                Delivery::Lost { first: 1, count: 1 },
                p(2),
                Delivery::Lost { first: 3, count: 1 },
                p(4)
            ]
        );
    }

    #[test]
    fn contradicting_or_hostile_counts_are_violations() {
        // A datagram that waits for a stream packet that waits for it.
        let mut r = Reassembly::new(W);
        r.datagram(0, 1, &[0], ms(0));
        r.stream_packet(1, vec![9], ms(1));
        assert_eq!(drain(&mut r, ms(2)), vec![]);
        assert!(r.violation().is_some());
        // A stream packet after an absurd number of datagrams; a goodbye likewise.
        let mut r = Reassembly::new(W);
        r.stream_packet(u64::MAX, vec![9], ms(0));
        assert!(r.violation().is_some());
        let mut r = Reassembly::new(W);
        r.goodbye(u64::MAX, ms(0));
        assert!(r.violation().is_some());
        // A datagram blocked for ever on stream packets that never come.
        let mut r = Reassembly::new(W);
        r.datagram(0, 1, &[0], ms(0));
        assert_eq!(r.deadline(), Some(MAX_BLOCKED));
        assert_eq!(drain(&mut r, MAX_BLOCKED + ms(1)), vec![]);
        assert!(r.violation().is_some());
        // Blocked datagrams piling up behind it: bounded.
        let mut r = Reassembly::new(W);
        for n in 0..=(MAX_HELD as u64) {
            r.datagram(n, 1, &[0], ms(0));
        }
        assert!(r.violation().is_some());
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
