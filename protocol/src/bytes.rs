//! Byte-level primitives of SPEC.md §1: LEB128 varints, little-endian fixed fields, the two
//! integrity checks (CRC-32/ISO-HDLC and CRC-16/CCITT-FALSE), and a bounds-checked reader
//! that turns every short read into an error instead of a panic.

use crate::error::{ProtocolError, Result};

/// Appends fields to a payload.
#[derive(Debug, Default, Clone)]
pub(crate) struct ByteWriter {
    pub(crate) buf: Vec<u8>,
}

impl ByteWriter {
    pub(crate) fn new() -> ByteWriter {
        ByteWriter::default()
    }

    pub(crate) fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    pub(crate) fn u64_le(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub(crate) fn f32(&mut self, v: f32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub(crate) fn f64(&mut self, v: f64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub(crate) fn varint(&mut self, v: u64) {
        write_varint(&mut self.buf, v);
    }

    /// Zig-zag signed varint (0, -1, 1, -2, ... → 0, 1, 2, 3, ...).
    pub(crate) fn svarint(&mut self, v: i64) {
        self.varint(((v << 1) ^ (v >> 63)) as u64);
    }

    pub(crate) fn bytes(&mut self, b: &[u8]) {
        self.buf.extend_from_slice(b);
    }
}

/// LEB128: 7 bits per byte, least significant group first, top bit = "more follows".
pub(crate) fn write_varint(out: &mut Vec<u8>, mut v: u64) {
    loop {
        let byte = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(byte);
            return;
        }
        out.push(byte | 0x80);
    }
}

/// Outcome of parsing a varint from a possibly incomplete buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum VarintParse {
    /// Value and number of bytes used.
    Done(u64, usize),
    /// The buffer ends before the last byte of the varint.
    NeedMore,
}

/// Parses a varint of at most `max_bytes` bytes; a longer one (or one whose value does not
/// fit 64 bits) is an error, so a run of 0xff bytes cannot make the reader loop or overflow.
pub(crate) fn parse_varint(
    buf: &[u8],
    max_bytes: usize,
    what: &'static str,
) -> Result<VarintParse> {
    let mut value: u64 = 0;
    for (i, &b) in buf.iter().enumerate() {
        if i >= max_bytes || i >= 10 {
            return Err(ProtocolError::Varint(what));
        }
        let group = (b & 0x7f) as u64;
        let shift = 7 * i as u32;
        if shift == 63 && group > 1 {
            return Err(ProtocolError::Varint(what));
        }
        value |= group << shift;
        if b & 0x80 == 0 {
            // A non-minimal encoding (trailing zero groups) is refused: one value, one
            // spelling, so that re-encoding a parsed packet gives the same bytes.
            if i > 0 && b == 0 {
                return Err(ProtocolError::Varint(what));
            }
            return Ok(VarintParse::Done(value, i + 1));
        }
    }
    if buf.len() >= max_bytes {
        return Err(ProtocolError::Varint(what));
    }
    Ok(VarintParse::NeedMore)
}

/// Reads fields from a complete payload; every read is bounds-checked.
#[derive(Debug, Clone)]
pub(crate) struct ByteReader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> ByteReader<'a> {
    pub(crate) fn new(buf: &'a [u8]) -> ByteReader<'a> {
        ByteReader { buf, pos: 0 }
    }

    pub(crate) fn rest(&mut self) -> &'a [u8] {
        let out = self.buf.get(self.pos..).unwrap_or(&[]);
        self.pos = self.buf.len();
        out
    }

    pub(crate) fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8]> {
        let end = self
            .pos
            .checked_add(n)
            .ok_or(ProtocolError::Truncated(what))?;
        let out = self
            .buf
            .get(self.pos..end)
            .ok_or(ProtocolError::Truncated(what))?;
        self.pos = end;
        Ok(out)
    }

    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N]> {
        let s = self.take(N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    pub(crate) fn u8(&mut self, what: &'static str) -> Result<u8> {
        Ok(self.array::<1>(what)?[0])
    }

    pub(crate) fn u64_le(&mut self, what: &'static str) -> Result<u64> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }

    /// A finite f32 (NaN and infinities are refused: no field of the stream needs them).
    pub(crate) fn f32(&mut self, what: &'static str) -> Result<f32> {
        let v = f32::from_le_bytes(self.array(what)?);
        if !v.is_finite() {
            return Err(ProtocolError::invalid(what, format!("{v} is not finite")));
        }
        Ok(v)
    }

    /// A finite f64.
    pub(crate) fn f64(&mut self, what: &'static str) -> Result<f64> {
        let v = f64::from_le_bytes(self.array(what)?);
        if !v.is_finite() {
            return Err(ProtocolError::invalid(what, format!("{v} is not finite")));
        }
        Ok(v)
    }

    pub(crate) fn varint(&mut self, what: &'static str) -> Result<u64> {
        let rest = self.buf.get(self.pos..).unwrap_or(&[]);
        match parse_varint(rest, 10, what)? {
            VarintParse::Done(v, n) => {
                self.pos += n;
                Ok(v)
            }
            VarintParse::NeedMore => Err(ProtocolError::Truncated(what)),
        }
    }

    /// A varint that must not exceed `limit` (a [`ProtocolError::Limit`] otherwise).
    pub(crate) fn varint_max(&mut self, what: &'static str, limit: u64) -> Result<u64> {
        let v = self.varint(what)?;
        if v > limit {
            return Err(ProtocolError::limit(what, v, limit));
        }
        Ok(v)
    }

    pub(crate) fn svarint(&mut self, what: &'static str) -> Result<i64> {
        let u = self.varint(what)?;
        Ok(((u >> 1) as i64) ^ -((u & 1) as i64))
    }
}

/// CRC-32/ISO-HDLC (the zlib/PNG/Ethernet CRC: reflected 0x04C11DB7, init and xor-out
/// 0xFFFFFFFF); check value of "123456789" is 0xCBF43926.
pub fn crc32(data: &[u8]) -> u32 {
    crc32fast::hash(data)
}

/// CRC-16/CCITT-FALSE (polynomial 0x1021, init 0xFFFF, not reflected, no xor-out); check
/// value of "123456789" is 0x29B1. Used on the short periodic packets (SPEC.md §3), where
/// 16 bits of CRC save 16 % of the packet overhead at 300 bit/s.
pub fn crc16(data: &[u8]) -> u16 {
    let mut crc: u16 = 0xffff;
    for &b in data {
        crc ^= (b as u16) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// A varint (§1) at the start of `buf`: (value, bytes used); None when `buf` ends
/// inside it or it is malformed (over 10 bytes, over 64 bits, non-minimal). For the
/// framings around the stream (the QUIC transport's, SPEC §7).
pub fn read_varint(buf: &[u8]) -> Option<(u64, usize)> {
    match parse_varint(buf, 10, "varint") {
        Ok(VarintParse::Done(v, n)) => Some((v, n)),
        _ => None,
    }
}

/// Appends `v` as a varint (§1).
pub fn push_varint(out: &mut Vec<u8>, v: u64) {
    write_varint(out, v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_check_values() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn varint_round_trip_and_limits() {
        for v in [
            0u64,
            1,
            127,
            128,
            300,
            16_383,
            16_384,
            u32::MAX as u64,
            u64::MAX,
        ] {
            let mut b = Vec::new();
            write_varint(&mut b, v);
            assert_eq!(parse_varint(&b, 10, "t"), Ok(VarintParse::Done(v, b.len())));
            if b.len() > 1 {
                assert_eq!(
                    parse_varint(&b[..b.len() - 1], 10, "t"),
                    Ok(VarintParse::NeedMore)
                );
            }
        }
        // Too long for a 4-byte field, non-minimal, and overflowing 64 bits.
        assert!(parse_varint(&[0x80, 0x80, 0x80, 0x80, 0x01], 4, "t").is_err());
        assert!(parse_varint(&[0x80, 0x00], 4, "t").is_err());
        assert!(parse_varint(&[0xff; 10], 10, "t").is_err());
        let mut r = ByteReader::new(&[0x81]);
        assert_eq!(r.varint("x"), Err(ProtocolError::Truncated("x")));
    }

    #[test]
    fn zigzag() {
        for v in [0i64, -1, 1, -2, 1000, -1000, i64::MAX, i64::MIN] {
            let mut w = ByteWriter::new();
            w.svarint(v);
            assert_eq!(ByteReader::new(&w.buf).svarint("z"), Ok(v));
        }
    }
}
