//! A UDP relay for call tests, on loopback: it stands between a sender and a receiver
//! and drops datagrams at random (or in bursts, or all of them for a blackout), delays
//! and reorders them, deterministically from a seed. It runs on its own thread and
//! stops when dropped.

use std::collections::BinaryHeap;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What the path does to the datagrams.
#[derive(Debug, Clone, PartialEq)]
pub struct PathConfig {
    /// Probability that a datagram is dropped.
    pub loss: f64,
    /// Probability that a loss starts a burst, and the burst's length (datagrams
    /// dropped in a row, the first included).
    pub burst: Option<(f64, u32)>,
    /// One-way delay of every datagram.
    pub delay: Duration,
    /// Probability that a datagram is held back by `reorder_delay` more (so later ones
    /// overtake it).
    pub reorder: f64,
    pub reorder_delay: Duration,
    /// Everything dropped from `start` after the first datagram, for `length`.
    pub blackout: Option<(Duration, Duration)>,
    /// Losses (random and bursts) in both directions; else only sender → receiver.
    pub both_directions: bool,
    /// A bottleneck sender → receiver from `start` after the first datagram on: bits per
    /// second of UDP payload, with an unbounded queue before it (a path that cannot
    /// carry the rate: the queue, and with it the round trip, grows).
    pub bottleneck: Option<(Duration, f64)>,
    /// Datagrams (both ways together) let through untouched before losses start: a
    /// test about repair rather than about a handshake that takes several tries.
    pub pass_first: u64,
    pub seed: u64,
}

impl Default for PathConfig {
    fn default() -> Self {
        PathConfig {
            loss: 0.0,
            burst: None,
            delay: Duration::from_millis(5),
            reorder: 0.0,
            reorder_delay: Duration::from_millis(30),
            blackout: None,
            both_directions: true,
            pass_first: 0,
            bottleneck: None,
            seed: 1,
        }
    }
}

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RelayStats {
    pub forward_datagrams: u64,
    pub forward_bytes: u64,
    pub forward_dropped: u64,
    pub backward_datagrams: u64,
    pub backward_bytes: u64,
    pub backward_dropped: u64,
    pub reordered: u64,
}

/// The relay: senders connect to [`Relay::addr`]; it forwards to the receiver.
pub struct Relay {
    pub addr: SocketAddr,
    stats: Arc<Mutex<RelayStats>>,
    blackout_ends: Arc<Mutex<Option<Instant>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// A small deterministic generator (xorshift64*): the same seed, the same losses.
struct Rng(u64);

impl Rng {
    fn unit(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
}

struct Pending {
    due: Instant,
    order: u64,
    forward: bool,
    data: Vec<u8>,
}

impl PartialEq for Pending {
    fn eq(&self, o: &Self) -> bool {
        (self.due, self.order) == (o.due, o.order)
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Pending {
    // The earliest first out of the (max-)heap.
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        (o.due, o.order).cmp(&(self.due, self.order))
    }
}

impl Relay {
    /// A relay on 127.0.0.1 (or ::1, like `to`) in front of the receiver at `to`.
    pub fn start(to: SocketAddr, config: PathConfig) -> std::io::Result<Relay> {
        let local = if to.is_ipv4() {
            "127.0.0.1:0"
        } else {
            "[::1]:0"
        };
        let front = UdpSocket::bind(local)?;
        let back = UdpSocket::bind(local)?;
        back.connect(to)?;
        front.set_nonblocking(true)?;
        back.set_nonblocking(true)?;
        let addr = front.local_addr()?;
        let stats = Arc::new(Mutex::new(RelayStats::default()));
        let blackout_ends = Arc::new(Mutex::new(None));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (stats, blackout_ends, stop) = (stats.clone(), blackout_ends.clone(), stop.clone());
            std::thread::Builder::new()
                .name("relay".into())
                .spawn(move || run(front, back, config, stats, blackout_ends, stop))?
        };
        Ok(Relay {
            addr,
            stats,
            blackout_ends,
            stop,
            thread: Some(thread),
        })
    }

    pub fn stats(&self) -> RelayStats {
        self.stats.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// When the blackout ends (once the first datagram has set its start).
    pub fn blackout_ends(&self) -> Option<Instant> {
        self.blackout_ends.lock().ok().and_then(|b| *b)
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn run(
    front: UdpSocket,
    back: UdpSocket,
    config: PathConfig,
    stats: Arc<Mutex<RelayStats>>,
    blackout_ends: Arc<Mutex<Option<Instant>>>,
    stop: Arc<AtomicBool>,
) {
    let mut rng = Rng(config.seed.max(1));
    let mut sender: Option<SocketAddr> = None;
    let mut queue = BinaryHeap::new();
    let mut order = 0u64;
    let mut first: Option<Instant> = None;
    let mut burst_left = [0u32; 2];
    let mut seen = 0u64;
    // When the bottleneck's link is free again.
    let mut link_free: Option<Instant> = None;
    let mut buf = vec![0u8; 65536];
    while !stop.load(Ordering::Relaxed) {
        let mut busy = false;
        for forward in [true, false] {
            let got = if forward {
                front.recv_from(&mut buf).map(|(n, from)| {
                    sender = Some(from);
                    n
                })
            } else {
                back.recv(&mut buf)
            };
            let Ok(n) = got else { continue };
            busy = true;
            let now = Instant::now();
            let start = *first.get_or_insert(now);
            let in_blackout = config.blackout.is_some_and(|(from, length)| {
                if let Ok(mut b) = blackout_ends.lock() {
                    b.get_or_insert(start + from + length);
                }
                now >= start + from && now < start + from + length
            });
            seen += 1;
            let lossy = (forward || config.both_directions) && seen > config.pass_first;
            let dir = usize::from(!forward);
            let mut drop = in_blackout;
            if !drop && lossy {
                if burst_left[dir] > 0 {
                    burst_left[dir] -= 1;
                    drop = true;
                } else if rng.unit() < config.loss {
                    drop = true;
                    if let Some((p, length)) = config.burst {
                        if rng.unit() < p {
                            burst_left[dir] = length.saturating_sub(1);
                        }
                    }
                }
            }
            if let Ok(mut s) = stats.lock() {
                match (forward, drop) {
                    (true, true) => s.forward_dropped += 1,
                    (true, false) => {
                        s.forward_datagrams += 1;
                        s.forward_bytes += n as u64;
                    }
                    (false, true) => s.backward_dropped += 1,
                    (false, false) => {
                        s.backward_datagrams += 1;
                        s.backward_bytes += n as u64;
                    }
                }
            }
            if drop {
                continue;
            }
            let mut due = now + config.delay;
            if let (true, Some((from, bps))) = (forward, config.bottleneck) {
                if now >= start + from {
                    let begin = link_free.map_or(now, |f| f.max(now));
                    let end = begin + Duration::from_secs_f64(n as f64 * 8.0 / bps);
                    link_free = Some(end);
                    due = end + config.delay;
                }
            }
            if config.reorder > 0.0 && rng.unit() < config.reorder {
                due += config.reorder_delay;
                if let Ok(mut s) = stats.lock() {
                    s.reordered += 1;
                }
            }
            order += 1;
            queue.push(Pending {
                due,
                order,
                forward,
                data: buf[..n].to_vec(),
            });
        }
        let now = Instant::now();
        while queue.peek().is_some_and(|p: &Pending| p.due <= now) {
            let Some(p) = queue.pop() else { break };
            if p.forward {
                let _ = back.send(&p.data);
            } else if let Some(to) = sender {
                let _ = front.send_to(&p.data, to);
            }
        }
        if !busy {
            std::thread::sleep(Duration::from_micros(500));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_forwards_both_ways_and_drops_what_it_is_told() {
        let receiver = UdpSocket::bind("127.0.0.1:0").unwrap();
        receiver
            .set_read_timeout(Some(Duration::from_millis(500)))
            .unwrap();
        let relay = Relay::start(
            receiver.local_addr().unwrap(),
            PathConfig {
                loss: 0.5,
                both_directions: false,
                delay: Duration::from_millis(1),
                ..PathConfig::default()
            },
        )
        .unwrap();
        let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
        sender
            .set_read_timeout(Some(Duration::from_millis(500)))
            .unwrap();
        let mut got = 0;
        let mut buf = [0u8; 16];
        for i in 0..200u8 {
            sender.send_to(&[i], relay.addr).unwrap();
        }
        while let Ok((n, from)) = receiver.recv_from(&mut buf) {
            assert_eq!(n, 1);
            got += 1;
            receiver.send_to(&buf[..1], from).unwrap();
        }
        let s = relay.stats();
        assert_eq!(s.forward_datagrams + s.forward_dropped, 200);
        assert_eq!(got, s.forward_datagrams);
        assert!(
            (60..140).contains(&got),
            "{got} of 200 through at 50 % loss"
        );
        // The answers come back, none lost (the loss is one way).
        let mut back = 0;
        while sender.recv_from(&mut buf).is_ok() {
            back += 1;
        }
        assert_eq!(back, got);
    }
}
