//! The transport's own framing (SPEC §7), sans-IO: the datagram header and the messages
//! of the media stream, in both directions. Stream packets inside are SPEC §3 packets,
//! untouched.

use crate::TransportError;
use facecodec_protocol::{push_varint, read_varint};

/// Largest message body on the media stream from the sender: a texture packet's
/// payload limit (SPEC §3.2) and its framing.
pub const MAX_SENDER_MESSAGE: usize = (4 << 20) + 64;
/// Largest message body from the receiver (a loss report is a few bytes).
pub const MAX_RECEIVER_MESSAGE: usize = 64;

/// The transport's version, in the Hello and in the ALPN (`facecodec/1`).
pub const TRANSPORT_VERSION: u8 = 1;
pub const ALPN: &[u8] = b"facecodec/1";

/// A message on the media stream (the bidirectional stream the sender opens).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Message {
    /// Sender → receiver, first: `join` when the call is already under way (the
    /// receiver starts output at the Refresh that follows, not at frame 0).
    Hello { version: u8, join: bool },
    /// Sender → receiver: a stream packet that must arrive (Header, textures,
    /// Recalibration, anything too large for a datagram), sent after
    /// `datagrams_before` datagrams of this connection.
    Packet {
        datagrams_before: u64,
        packet: Vec<u8>,
    },
    /// Sender → receiver, last: `datagrams` were sent on this connection in all.
    Bye { datagrams: u64 },
    /// Receiver → sender: datagrams `first .. first + count` never came.
    Lost { first: u64, count: u64 },
}

const HELLO: u8 = 0x01;
const PACKET: u8 = 0x02;
const BYE: u8 = 0x03;
const LOST: u8 = 0x10;

impl Message {
    pub fn encode(&self) -> Vec<u8> {
        let mut body = Vec::new();
        let kind = match self {
            Message::Hello { version, join } => {
                body.push(*version);
                body.push(u8::from(*join));
                HELLO
            }
            Message::Packet {
                datagrams_before,
                packet,
            } => {
                push_varint(&mut body, *datagrams_before);
                body.extend_from_slice(packet);
                PACKET
            }
            Message::Bye { datagrams } => {
                push_varint(&mut body, *datagrams);
                BYE
            }
            Message::Lost { first, count } => {
                push_varint(&mut body, *first);
                push_varint(&mut body, *count);
                LOST
            }
        };
        let mut out = Vec::with_capacity(body.len() + 5);
        out.push(kind);
        push_varint(&mut out, body.len() as u64);
        out.extend_from_slice(&body);
        out
    }

    fn decode(kind: u8, body: &[u8]) -> Result<Message, TransportError> {
        let bad = |what: &str| TransportError::Malformed(format!("{what} message"));
        Ok(match kind {
            HELLO => match body {
                [version, join, ..] if *join <= 1 => Message::Hello {
                    version: *version,
                    join: *join == 1,
                },
                _ => return Err(bad("Hello")),
            },
            PACKET => {
                let (datagrams_before, n) = read_varint(body).ok_or_else(|| bad("Packet"))?;
                Message::Packet {
                    datagrams_before,
                    packet: body[n..].to_vec(),
                }
            }
            BYE => Message::Bye {
                datagrams: read_varint(body).ok_or_else(|| bad("Bye"))?.0,
            },
            LOST => {
                let (first, n) = read_varint(body).ok_or_else(|| bad("Lost"))?;
                let (count, _) = read_varint(&body[n..]).ok_or_else(|| bad("Lost"))?;
                Message::Lost { first, count }
            }
            other => {
                return Err(TransportError::Malformed(format!(
                    "unknown message type 0x{other:02x}"
                )))
            }
        })
    }
}

/// Splits the bytes of one direction of the media stream into messages.
#[derive(Debug)]
pub struct MessageReader {
    buf: Vec<u8>,
    max_body: usize,
}

impl MessageReader {
    /// `max_body`: [`MAX_SENDER_MESSAGE`] or [`MAX_RECEIVER_MESSAGE`]; a longer message
    /// is a limit error before any of it is buffered.
    pub fn new(max_body: usize) -> MessageReader {
        MessageReader {
            buf: Vec::new(),
            max_body,
        }
    }

    pub fn feed(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes received but not yet a whole message (a stream that ends here is cut).
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    /// The next whole message, None until one is complete.
    pub fn poll(&mut self) -> Result<Option<Message>, TransportError> {
        let Some(&kind) = self.buf.first() else {
            return Ok(None);
        };
        let rest = &self.buf[1..];
        let (len, n) = match read_varint(rest) {
            Some(v) => v,
            None if rest.len() >= 10 => {
                return Err(TransportError::Malformed("message length".into()))
            }
            None => return Ok(None),
        };
        if len > self.max_body as u64 {
            return Err(TransportError::Limit {
                what: "media stream message",
                value: len,
                limit: self.max_body as u64,
            });
        }
        let start = 1 + n;
        let end = start + len as usize;
        if self.buf.len() < end {
            return Ok(None);
        }
        let message = Message::decode(kind, &self.buf[start..end])?;
        self.buf.drain(..end);
        Ok(Some(message))
    }
}

/// A datagram's header: its number on the connection and how many stream packets
/// were sent before it (it is delivered after them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DatagramHeader {
    pub number: u64,
    pub reliable_before: u64,
}

impl DatagramHeader {
    /// Header then packet: the datagram's bytes.
    pub fn frame(&self, packet: &[u8]) -> Vec<u8> {
        let mut out = Vec::with_capacity(packet.len() + 6);
        push_varint(&mut out, self.number);
        push_varint(&mut out, self.reliable_before);
        out.extend_from_slice(packet);
        out
    }

    /// The header and the packet bytes after it.
    pub fn parse(datagram: &[u8]) -> Result<(DatagramHeader, &[u8]), TransportError> {
        let bad = || TransportError::Malformed("datagram header".into());
        let (number, a) = read_varint(datagram).ok_or_else(bad)?;
        let (reliable_before, b) = read_varint(&datagram[a..]).ok_or_else(bad)?;
        Ok((
            DatagramHeader {
                number,
                reliable_before,
            },
            &datagram[a + b..],
        ))
    }

    /// Bytes the header adds at most for these numbers.
    pub fn overhead(number: u64, reliable_before: u64) -> usize {
        let mut v = Vec::new();
        push_varint(&mut v, number);
        push_varint(&mut v, reliable_before);
        v.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_round_trip_in_any_chunks() {
        let messages = vec![
            Message::Hello {
                version: 1,
                join: true,
            },
            Message::Packet {
                datagrams_before: 300,
                packet: vec![7; 1000],
            },
            Message::Bye { datagrams: 12 },
            Message::Lost { first: 5, count: 2 },
        ];
        let bytes: Vec<u8> = messages.iter().flat_map(Message::encode).collect();
        for chunk in [1, 3, 64, bytes.len()] {
            let mut r = MessageReader::new(MAX_SENDER_MESSAGE);
            let mut got = Vec::new();
            for c in bytes.chunks(chunk) {
                r.feed(c);
                while let Some(m) = r.poll().unwrap() {
                    got.push(m);
                }
            }
            assert_eq!(got, messages, "chunks of {chunk}");
            assert_eq!(r.pending(), 0);
        }
    }

    #[test]
    fn hostile_messages_are_errors_not_allocations() {
        let mut r = MessageReader::new(MAX_RECEIVER_MESSAGE);
        r.feed(&[LOST, 0xff, 0xff, 0xff, 0x7f]);
        assert!(matches!(r.poll(), Err(TransportError::Limit { .. })));
        let mut r = MessageReader::new(MAX_SENDER_MESSAGE);
        r.feed(&[0x7e, 1, 0]);
        assert!(matches!(r.poll(), Err(TransportError::Malformed(_))));
        let mut r = MessageReader::new(MAX_SENDER_MESSAGE);
        r.feed(&[HELLO, 2, 1, 9]);
        assert!(matches!(r.poll(), Err(TransportError::Malformed(_))));
        let mut r = MessageReader::new(MAX_SENDER_MESSAGE);
        r.feed(&[
            PACKET, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff,
        ]);
        assert!(r.poll().is_err());
    }

    #[test]
    fn datagram_header_round_trips() {
        let h = DatagramHeader {
            number: 70_000,
            reliable_before: 3,
        };
        let d = h.frame(b"packet");
        assert_eq!(d.len(), 6 + DatagramHeader::overhead(70_000, 3));
        let (back, rest) = DatagramHeader::parse(&d).unwrap();
        assert_eq!((back, rest), (h, &b"packet"[..]));
        assert!(DatagramHeader::parse(&[0x80]).is_err());
        assert!(DatagramHeader::parse(&[]).is_err());
    }
}
