//! The reference texture (SPEC.md §4.2, codec 1 "JPEG planes"): the Y, U and V planes of
//! a 4:2:0 frame as three baseline grayscale JPEGs at their own sizes (no colour
//! conversion, no resampling: the chroma planes already are the 4:2:0 samples).
//!
//! To save the ≈ 300 bytes of tables a JPEG repeats, the U and V images are stored
//! without their quantisation (DQT) and Huffman (DHT) segments, which are identical to
//! the Y image's (the same quality gives the same luminance tables); the decoder puts
//! Y's back. APPn and COM segments (the JFIF marker) are dropped from all three.
//!
//! ```text
//! payload = quality (u8) | len_Y (varint) | Y jpeg | len_U (varint) | U jpeg' | len_V | V jpeg'
//! ```

use crate::bytes::{ByteReader, ByteWriter};
use crate::error::{ProtocolError, Result};
use candide::frame::chroma_size;
use candide::{Frame, Plane};
use image::codecs::jpeg::JpegEncoder;
use image::{ExtendedColorType, ImageFormat, ImageReader};
use std::io::Cursor;

/// Default JPEG quality. Measured on the first frames of the recorded sequences
/// (`examples/texture_sizes.rs`): carphone QCIF 2720 bytes (Y PSNR 32.1 dB), miss_am
/// QCIF 1695 bytes (38.1 dB), akiyo CIF 6234 bytes (36.3 dB): inside the 3 KB (QCIF)
/// and 8 KB (CIF) budgets with a margin for busier backgrounds (quality 35 gives 2984
/// bytes on carphone).
pub const DEFAULT_TEXTURE_QUALITY: u8 = 30;

const SOI: u8 = 0xD8;
const SOS: u8 = 0xDA;
const DQT: u8 = 0xDB;
const DHT: u8 = 0xC4;

/// One marker segment before SOS: its marker byte and its full bytes (FF xx len ...).
struct Segment<'a> {
    marker: u8,
    bytes: &'a [u8],
}

/// Splits a JPEG into SOI, the segments before SOS, and the rest (SOS and entropy data).
fn split_jpeg(jpeg: &[u8]) -> Result<(Vec<Segment<'_>>, &[u8])> {
    let bad = |why: &str| ProtocolError::Texture(format!("malformed JPEG: {why}"));
    if jpeg.get(..2) != Some(&[0xFF, SOI][..]) {
        return Err(bad("no SOI"));
    }
    let mut pos = 2usize;
    let mut segments = Vec::new();
    loop {
        let (Some(&ff), Some(&marker)) = (jpeg.get(pos), jpeg.get(pos + 1)) else {
            return Err(bad("ends before SOS"));
        };
        if ff != 0xFF {
            return Err(bad("expected a marker"));
        }
        if marker == SOS {
            let rest = jpeg.get(pos..).ok_or_else(|| bad("SOS"))?;
            return Ok((segments, rest));
        }
        let (Some(&hi), Some(&lo)) = (jpeg.get(pos + 2), jpeg.get(pos + 3)) else {
            return Err(bad("segment length"));
        };
        let len = u16::from_be_bytes([hi, lo]) as usize;
        let end = pos + 2 + len;
        let bytes = jpeg
            .get(pos..end)
            .ok_or_else(|| bad("segment runs past the end"))?;
        segments.push(Segment { marker, bytes });
        pos = end;
    }
}

fn is_table(marker: u8) -> bool {
    marker == DQT || marker == DHT
}

fn is_droppable(marker: u8) -> bool {
    (0xE0..=0xEF).contains(&marker) || marker == 0xFE
}

fn jpeg_plane(p: &Plane, quality: u8) -> Result<Vec<u8>> {
    let mut buf = Vec::new();
    JpegEncoder::new_with_quality(&mut buf, quality.clamp(1, 100))
        .encode(
            &p.data,
            p.width as u32,
            p.height as u32,
            ExtendedColorType::L8,
        )
        .map_err(|e| ProtocolError::Texture(e.to_string()))?;
    Ok(buf)
}

/// Rebuilds a JPEG from SOI, `tables` (may be empty), the kept segments and the rest.
fn assemble(tables: &[&[u8]], jpeg: &[u8], drop_tables: bool) -> Result<Vec<u8>> {
    let (segments, rest) = split_jpeg(jpeg)?;
    let mut out = vec![0xFF, SOI];
    for t in tables {
        out.extend_from_slice(t);
    }
    for s in segments {
        if is_droppable(s.marker) || (drop_tables && is_table(s.marker)) {
            continue;
        }
        out.extend_from_slice(s.bytes);
    }
    out.extend_from_slice(rest);
    Ok(out)
}

/// Codes a 4:2:0 frame as codec-1 texture data; `quality` 1..=100 (higher = larger).
pub fn encode_texture(frame: &Frame, quality: u8) -> Result<Vec<u8>> {
    if frame.width() == 0
        || frame.height() == 0
        || frame.width() > 65_535
        || frame.height() > 65_535
    {
        return Err(ProtocolError::Texture(format!(
            "cannot code a {}x{} frame",
            frame.width(),
            frame.height()
        )));
    }
    let quality = quality.clamp(1, 100);
    let y = assemble(&[], &jpeg_plane(&frame.y, quality)?, false)?;
    let (y_segments, _) = split_jpeg(&y)?;
    let y_tables: Vec<&[u8]> = y_segments
        .iter()
        .filter(|s| is_table(s.marker))
        .map(|s| s.bytes)
        .collect();
    let mut w = ByteWriter::new();
    w.u8(quality);
    w.varint(y.len() as u64);
    w.bytes(&y);
    for plane in [&frame.u, &frame.v] {
        let jpeg = jpeg_plane(plane, quality)?;
        let (segments, _) = split_jpeg(&jpeg)?;
        let tables: Vec<&[u8]> = segments
            .iter()
            .filter(|s| is_table(s.marker))
            .map(|s| s.bytes)
            .collect();
        // Tables equal to Y's are left out (the decoder restores them); in the unlikely
        // case they differ, they are kept and the decoder inserts nothing (flag below).
        let shared = tables == y_tables;
        let body = assemble(&[], &jpeg, shared)?;
        w.varint(body.len() as u64 + 1);
        w.u8(shared as u8);
        w.bytes(&body);
    }
    Ok(w.buf)
}

fn decode_plane(jpeg: &[u8], width: usize, height: usize) -> Result<Plane> {
    let mut reader = ImageReader::with_format(Cursor::new(jpeg), ImageFormat::Jpeg);
    let mut limits = image::Limits::default();
    // A hostile JPEG cannot make the decoder allocate more than this plane.
    limits.max_image_width = Some(width as u32);
    limits.max_image_height = Some(height as u32);
    limits.max_alloc = Some((width as u64 * height as u64 * 4).max(1 << 20));
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| ProtocolError::Texture(e.to_string()))?
        .into_luma8();
    if img.width() as usize != width || img.height() as usize != height {
        return Err(ProtocolError::Texture(format!(
            "plane is {}x{}, expected {width}x{height}",
            img.width(),
            img.height()
        )));
    }
    Plane::from_data(width, height, img.into_raw())
        .map_err(|e| ProtocolError::Texture(e.to_string()))
}

/// Decodes codec-1 texture data into a `width` × `height` 4:2:0 frame.
pub fn decode_texture(bytes: &[u8], width: usize, height: usize) -> Result<Frame> {
    if width == 0 || height == 0 || width > 65_535 || height > 65_535 {
        return Err(ProtocolError::Texture(format!("bad size {width}x{height}")));
    }
    let mut r = ByteReader::new(bytes);
    let _quality = r.u8("texture quality")?;
    let len_y = r.varint_max("texture Y length", bytes.len() as u64)? as usize;
    let y_jpeg = r.take(len_y, "texture Y")?;
    let y = decode_plane(y_jpeg, width, height)?;
    let (y_segments, _) = split_jpeg(y_jpeg)?;
    let y_tables: Vec<&[u8]> = y_segments
        .iter()
        .filter(|s| is_table(s.marker))
        .map(|s| s.bytes)
        .collect();
    let (cw, ch) = chroma_size(width, height);
    let mut chroma = Vec::with_capacity(2);
    for what in ["texture U", "texture V"] {
        let len = r.varint_max(what, bytes.len() as u64)? as usize;
        let body = r.take(len, what)?;
        let (&shared, jpeg) = body
            .split_first()
            .ok_or(ProtocolError::Truncated("texture chroma"))?;
        let full = if shared == 1 {
            assemble(&y_tables, jpeg, false)?
        } else {
            jpeg.to_vec()
        };
        chroma.push(decode_plane(&full, cw, ch)?);
    }
    let v = chroma.pop().ok_or(ProtocolError::Truncated("texture V"))?;
    let u = chroma.pop().ok_or(ProtocolError::Truncated("texture U"))?;
    Frame::from_planes(y, u, v).map_err(|e| ProtocolError::Texture(e.to_string()))
}
