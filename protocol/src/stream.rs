//! Sans-IO stream framing (SPEC.md §2-3): `StreamWriter` turns packets into bytes for a
//! file or pipe; `StreamReader` takes byte chunks of any size and gives packets back,
//! skipping damaged bytes by scanning for the next offset where a packet with a valid
//! type, an acceptable length and a matching check starts.

use crate::error::{ProtocolError, Result};
use crate::packet::{frame_packet, Framed, Limits, Packet, MAGIC, VERSION_MAJOR, VERSION_MINOR};

/// Length of the stream signature: magic, major, minor.
pub const SIGNATURE_LEN: usize = 6;

/// The signature that starts a file or pipe stream (SPEC.md §2).
pub fn signature() -> [u8; SIGNATURE_LEN] {
    let [a, b, c, d] = MAGIC;
    [a, b, c, d, VERSION_MAJOR, VERSION_MINOR]
}

/// Packets → bytes. The first call also emits the signature.
#[derive(Debug, Default, Clone)]
pub struct StreamWriter {
    started: bool,
    bytes_written: u64,
}

impl StreamWriter {
    pub fn new() -> StreamWriter {
        StreamWriter::default()
    }

    /// Appends the bytes of `packet` (preceded by the signature the first time) to `out`;
    /// returns how many bytes were appended.
    pub fn write_into(&mut self, packet: &Packet, out: &mut Vec<u8>) -> Result<usize> {
        let bytes = packet.to_bytes()?;
        let before = out.len();
        if !self.started {
            out.extend_from_slice(&signature());
            self.started = true;
        }
        out.extend_from_slice(&bytes);
        let n = out.len() - before;
        self.bytes_written += n as u64;
        Ok(n)
    }

    /// The bytes of `packet` (preceded by the signature the first time).
    pub fn write(&mut self, packet: &Packet) -> Result<Vec<u8>> {
        let mut out = Vec::new();
        self.write_into(packet, &mut out)?;
        Ok(out)
    }

    pub fn bytes_written(&self) -> u64 {
        self.bytes_written
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    Signature,
    Packets,
    /// A major version this reader does not know: nothing after it is interpreted.
    Stopped,
}

/// A pending resynchronisation: where the damage started and why.
#[derive(Debug, Clone)]
struct Skip {
    offset: u64,
    skipped: u64,
    cause: ProtocolError,
}

/// Bytes → packets, incrementally. Feed chunks with [`feed`](Self::feed), call
/// [`finish`](Self::finish) at the end of input, and pull with [`poll`](Self::poll):
///
/// - `Ok(Some(packet))`: the next packet;
/// - `Ok(None)`: more bytes are needed (or, after `finish`, the stream is over);
/// - `Err(e)`: damage was found and skipped (`ProtocolError::Corrupt`), or the signature
///   was wrong; the reader has already moved on, so calling `poll` again continues.
#[derive(Debug, Clone)]
pub struct StreamReader {
    buf: Vec<u8>,
    /// Index in `buf` of the first unconsumed byte.
    pos: usize,
    /// Stream offset of `buf[0]`.
    base: u64,
    state: State,
    eof: bool,
    limits: Limits,
    skip: Option<Skip>,
    packets: u64,
    /// Look-ahead state while the packet at `pos` waits for bytes: offsets (relative to
    /// `pos`) that also need more bytes, with the pending length they wait for, sorted by
    /// offset; and how far offsets were examined.
    candidates: Vec<(usize, usize)>,
    scanned: usize,
    /// The earliest offset (relative to `pos`) where the look-ahead found a whole intact
    /// packet, whatever follows it: where reading resumes once a chain shows the waiting
    /// packet false, so a good packet between two damaged places is kept.
    single: Option<usize>,
}

/// Most look-ahead offsets kept waiting for bytes at once.
const MAX_CANDIDATES: usize = 4096;
/// How far past a waiting packet the look-ahead searches (it bounds the work on a large
/// legitimate texture packet arriving slowly; the packets after a damaged length are
/// normally within a few hundred bytes).
const LOOK_AHEAD_WINDOW: usize = 64 * 1024;

impl Default for StreamReader {
    fn default() -> Self {
        StreamReader::new()
    }
}

impl StreamReader {
    /// A reader for a stream that starts with the signature (files, pipes).
    pub fn new() -> StreamReader {
        StreamReader::with_limits(Limits::default())
    }

    pub fn with_limits(limits: Limits) -> StreamReader {
        StreamReader {
            buf: Vec::new(),
            pos: 0,
            base: 0,
            state: State::Signature,
            eof: false,
            limits,
            skip: None,
            packets: 0,
            candidates: Vec::new(),
            scanned: 0,
            single: None,
        }
    }

    /// Other limits (before the first bytes are fed).
    pub fn set_limits(&mut self, limits: Limits) {
        self.limits = limits;
    }

    /// A reader for bare packets without the signature (e.g. concatenated datagrams).
    pub fn without_signature() -> StreamReader {
        let mut r = StreamReader::new();
        r.state = State::Packets;
        r
    }

    pub fn feed(&mut self, chunk: &[u8]) {
        if self.state == State::Stopped || self.eof {
            return;
        }
        // Drop consumed bytes before growing, so the buffer stays at most one pending
        // packet (bounded by the limits) plus one chunk.
        if self.pos > 0 && self.pos * 2 >= self.buf.len() {
            self.buf.drain(..self.pos);
            self.base += self.pos as u64;
            self.pos = 0;
        }
        self.buf.extend_from_slice(chunk);
    }

    /// No more bytes will come: what is left is parsed or reported as truncated.
    pub fn finish(&mut self) {
        self.eof = true;
    }

    /// Whether [`StreamReader::finish`] was called.
    pub fn is_finished(&self) -> bool {
        self.eof
    }

    /// Number of packets returned so far.
    pub fn packets_read(&self) -> u64 {
        self.packets
    }

    /// Stream offset of the next unconsumed byte.
    pub fn offset(&self) -> u64 {
        self.base + self.pos as u64
    }

    fn pending(&self) -> &[u8] {
        self.buf.get(self.pos..).unwrap_or(&[])
    }

    fn skip_byte(&mut self, cause: ProtocolError) {
        let offset = self.offset();
        match &mut self.skip {
            Some(s) => s.skipped += 1,
            None => {
                self.skip = Some(Skip {
                    offset,
                    skipped: 1,
                    cause,
                })
            }
        }
        self.pos = (self.pos + 1).min(self.buf.len());
        self.shift_look_ahead(1);
    }

    /// `pos` moved `n` bytes on: the look-ahead's findings stay true of the same bytes
    /// (an offset that failed with all its bytes present fails for good), so they are
    /// kept, re-based; offsets at or before the new `pos` are dropped.
    fn shift_look_ahead(&mut self, n: usize) {
        self.candidates.retain(|&(c, _)| c > n);
        for (c, ready) in &mut self.candidates {
            *c -= n;
            *ready = ready.saturating_sub(n);
        }
        self.scanned = self.scanned.saturating_sub(n);
        self.single = self
            .single
            .and_then(|s| s.checked_sub(n))
            .filter(|&s| s > 0);
    }

    /// Skips the bytes up to index `found` (relative to the first unconsumed byte).
    fn skip_to(&mut self, found: usize, cause: ProtocolError) {
        let offset = self.offset();
        let n = found.min(self.pending().len()) as u64;
        match &mut self.skip {
            Some(s) => s.skipped += n,
            None => {
                self.skip = Some(Skip {
                    offset,
                    skipped: n,
                    cause,
                })
            }
        }
        self.pos = (self.pos + n as usize).min(self.buf.len());
        self.shift_look_ahead(n as usize);
    }

    /// Whether a valid packet starts at `at` (relative to `pos`) and is followed by
    /// another: `Ok(true)` yes, `Ok(false)` no, `Err(n)` not enough bytes to tell until
    /// the pending bytes reach index `n`. An intact first packet is noted in `single`.
    fn chain_at(&mut self, at: usize) -> Result<bool, usize> {
        let rest = self.pending().get(at..).unwrap_or(&[]);
        let used = match frame_packet(rest, &self.limits) {
            Err(_) => return Ok(false),
            Ok(Framed::NeedMore { needed }) => return Err(at + needed),
            // An intact packet with a payload this reader cannot parse still ends where
            // its length says: a boundary as good as a parsed one.
            Ok(Framed::Packet(_, used) | Framed::Malformed(_, used)) => used,
        };
        let second = frame_packet(rest.get(used..).unwrap_or(&[]), &self.limits);
        if self.single.is_none_or(|s| at < s) {
            self.single = Some(at);
        }
        match second {
            Err(_) => Ok(false),
            Ok(Framed::NeedMore { needed }) => Err(at + used + needed),
            Ok(Framed::Packet(..) | Framed::Malformed(..)) => Ok(true),
        }
    }

    /// The earliest offset after `pos` where two valid packets follow each other. Each
    /// offset is examined once, unless it needed more bytes: then it is kept in
    /// `candidates` (at most `MAX_CANDIDATES`) with the length it waits for and examined
    /// again only when that many bytes are there, so the work stays about linear in the
    /// bytes buffered.
    fn look_ahead(&mut self) -> Option<usize> {
        let available = self.pending().len();
        let mut found = None;
        let mut i = 0;
        while i < self.candidates.len() {
            let (c, ready) = self.candidates[i];
            if ready > available {
                i += 1;
                continue;
            }
            match self.chain_at(c) {
                Ok(true) => {
                    found = Some(c);
                    break;
                }
                Ok(false) => {
                    self.candidates.remove(i);
                }
                Err(ready) => {
                    self.candidates[i] = (c, ready);
                    i += 1;
                }
            }
        }
        if found.is_some() {
            return found;
        }
        let end = available.min(LOOK_AHEAD_WINDOW);
        let mut at = self.scanned.max(1);
        while at < end {
            match self.chain_at(at) {
                Ok(true) => return Some(at),
                Ok(false) => {}
                Err(ready) => {
                    if self.candidates.len() >= MAX_CANDIDATES {
                        break;
                    }
                    self.candidates.push((at, ready));
                }
            }
            at += 1;
        }
        self.scanned = at;
        None
    }

    fn take_skip(&mut self) -> Option<ProtocolError> {
        self.skip.take().map(|s| ProtocolError::Corrupt {
            offset: s.offset,
            skipped: s.skipped,
            cause: Box::new(s.cause),
        })
    }

    pub fn poll(&mut self) -> Result<Option<Packet>> {
        if self.state == State::Signature {
            let pending = self.pending();
            if pending.len() < crate::stream::SIGNATURE_LEN {
                if !self.eof {
                    return Ok(None);
                }
                let available = pending.len();
                self.state = State::Stopped;
                self.pos = self.buf.len();
                if available == 0 {
                    return Ok(None);
                }
                return Err(ProtocolError::UnexpectedEof {
                    available,
                    needed: SIGNATURE_LEN,
                });
            }
            let mut magic = [0u8; 4];
            magic.copy_from_slice(pending.get(..4).unwrap_or(&[0; 4]));
            let major = pending.get(4).copied().unwrap_or(0);
            let minor = pending.get(5).copied().unwrap_or(0);
            if magic != MAGIC {
                // Not our signature: look for packets anyway (a cut stream, or bare packets),
                // after telling the caller.
                self.state = State::Packets;
                return Err(ProtocolError::BadMagic(magic));
            }
            if major != VERSION_MAJOR {
                self.state = State::Stopped;
                self.pos = self.buf.len();
                return Err(ProtocolError::UnsupportedVersion {
                    major,
                    minor,
                    supported: VERSION_MAJOR,
                });
            }
            self.pos += SIGNATURE_LEN;
            self.state = State::Packets;
        }
        if self.state == State::Stopped {
            return Ok(None);
        }
        loop {
            if self.pending().is_empty() {
                return match (self.eof, self.skip.is_some()) {
                    (true, true) => Err(self
                        .take_skip()
                        .unwrap_or(ProtocolError::Truncated("stream"))),
                    _ => Ok(None),
                };
            }
            match frame_packet(self.pending(), &self.limits) {
                Ok(Framed::Packet(packet, used)) => {
                    // Report the damage before the packet that ended it; the packet is
                    // framed again on the next call.
                    if let Some(e) = self.take_skip() {
                        return Err(e);
                    }
                    self.pos += used;
                    self.packets += 1;
                    self.shift_look_ahead(used);
                    return Ok(Some(packet));
                }
                Ok(Framed::Malformed(cause, used)) => {
                    if let Some(e) = self.take_skip() {
                        return Err(e);
                    }
                    // Exactly this packet's bytes are passed over: the next packet is
                    // read as it is (a byte-wise search from here could fall into a
                    // false length and skip good packets with it).
                    let offset = self.offset();
                    self.pos += used;
                    self.shift_look_ahead(used);
                    return Err(ProtocolError::Corrupt {
                        offset,
                        skipped: used as u64,
                        cause: Box::new(cause),
                    });
                }
                Ok(Framed::NeedMore { needed }) => {
                    if !self.eof {
                        // A damaged length can make a candidate claim kilobytes that will
                        // never be a packet; on a live stream waiting for them would stall
                        // the decoder. Look ahead for two valid packets in a row.
                        match self.look_ahead() {
                            Some(found) => {
                                // The chain shows the waiting packet false: reading
                                // resumes at the earliest intact packet before it.
                                let found = self.single.map_or(found, |s| s.min(found));
                                self.skip_to(
                                    found,
                                    ProtocolError::invalid(
                                        "packet length",
                                        format!("claims {needed} bytes, overlapping later valid packets"),
                                    ),
                                );
                                continue;
                            }
                            None => return Ok(None),
                        }
                    }
                    // The input ends inside this candidate: it is not a packet, but a
                    // later offset may still start one (a damaged length may hide it).
                    let available = self.pending().len();
                    self.skip_byte(ProtocolError::UnexpectedEof { available, needed });
                }
                Err(e) => self.skip_byte(e),
            }
        }
    }

    /// Everything `poll` gives until it needs more input, errors included, in order.
    pub fn drain(&mut self) -> Vec<Result<Packet>> {
        let mut out = Vec::new();
        loop {
            match self.poll() {
                Ok(Some(p)) => out.push(Ok(p)),
                Ok(None) => return out,
                Err(e) => out.push(Err(e)),
            }
        }
    }
}
