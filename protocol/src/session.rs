//! The whole receiving side in one sans-IO object: bytes in, header, texture, per-frame
//! parameters and damage reports out. It wraps [`StreamReader`], the header's model
//! check, [`decode_texture`] and [`ParameterDecoder`].

use crate::error::{ProtocolError, Result};
use crate::packet::{texture_codec, Header, Packet};
use crate::params::{DecoderEvent, ParameterDecoder};
use crate::stream::StreamReader;
use crate::texture::decode_texture;
use candide::{Frame, Model};

/// What [`StreamDecoder::feed`] reports, in stream order.
#[derive(Debug, Clone, PartialEq)]
pub enum StreamEvent {
    /// A (new) header: the decoder has checked the model and is ready for frames.
    Header(Box<Header>),
    /// A reference texture, decoded at the header's frame size.
    Texture { frame_index: u64, frame: Frame },
    /// A frame's parameters, a concealment, a recalibration, the end (see DecoderEvent).
    Parameters(DecoderEvent),
    /// Damage that was skipped (corrupt bytes, a texture that does not decode, a
    /// parameter packet before any header): not fatal.
    Damaged(ProtocolError),
    /// A packet this decoder does not act on (NewReference, RegionPatch, unknown types).
    Other(Packet),
}

#[derive(Debug, Clone)]
pub struct StreamDecoder {
    fingerprint: u64,
    reader: StreamReader,
    header: Option<Header>,
    params: Option<ParameterDecoder>,
    failed: bool,
}

impl StreamDecoder {
    /// A decoder for streams made with `model` (its fingerprint must match the header's).
    pub fn new(model: &Model) -> StreamDecoder {
        StreamDecoder::with_reader(model, StreamReader::new())
    }

    /// With a custom reader (limits, or no signature for datagram dumps).
    pub fn with_reader(model: &Model, reader: StreamReader) -> StreamDecoder {
        StreamDecoder {
            fingerprint: model.fingerprint(),
            reader,
            header: None,
            params: None,
            failed: false,
        }
    }

    pub fn header(&self) -> Option<&Header> {
        self.header.as_ref()
    }

    /// Feeds bytes; returns what they completed. `Err` only for what stops decoding for
    /// good: a stream for another model, or an unknown major version.
    pub fn feed(&mut self, bytes: &[u8]) -> Result<Vec<StreamEvent>> {
        self.reader.feed(bytes);
        self.pump()
    }

    /// End of input: the rest is parsed or reported, pending skipped frames hold.
    pub fn finish(&mut self) -> Result<Vec<StreamEvent>> {
        self.reader.finish();
        let mut out = self.pump()?;
        if let Some(p) = &mut self.params {
            out.extend(p.finish().into_iter().map(StreamEvent::Parameters));
        }
        Ok(out)
    }

    fn pump(&mut self) -> Result<Vec<StreamEvent>> {
        let mut out = Vec::new();
        if self.failed {
            return Ok(out);
        }
        loop {
            match self.reader.poll() {
                Ok(Some(packet)) => self.packet(packet, &mut out)?,
                Ok(None) => return Ok(out),
                Err(e @ ProtocolError::UnsupportedVersion { .. }) => {
                    self.failed = true;
                    return Err(e);
                }
                Err(e) => out.push(StreamEvent::Damaged(e)),
            }
        }
    }

    fn packet(&mut self, packet: Packet, out: &mut Vec<StreamEvent>) -> Result<()> {
        match packet {
            Packet::Header(h) => {
                if h.model_fingerprint != self.fingerprint {
                    self.failed = true;
                    return Err(ProtocolError::ModelMismatch {
                        stream: h.model_fingerprint,
                        local: self.fingerprint,
                    });
                }
                // A repeated identical header (for late joiners) changes nothing.
                if self.header.as_ref() != Some(&*h) {
                    self.params = Some(ParameterDecoder::with_fingerprint(&h, self.fingerprint)?);
                    self.header = Some((*h).clone());
                    out.push(StreamEvent::Header(h));
                }
            }
            Packet::ReferenceTexture(t) => {
                let Some(h) = &self.header else {
                    out.push(StreamEvent::Damaged(ProtocolError::NoHeader(
                        "ReferenceTexture",
                    )));
                    return Ok(());
                };
                if t.codec != texture_codec::JPEG_PLANES {
                    out.push(StreamEvent::Damaged(ProtocolError::Texture(format!(
                        "unknown texture codec {}",
                        t.codec
                    ))));
                    return Ok(());
                }
                match decode_texture(&t.data, h.width as usize, h.height as usize) {
                    Ok(frame) => out.push(StreamEvent::Texture {
                        frame_index: t.frame_index,
                        frame,
                    }),
                    Err(e) => out.push(StreamEvent::Damaged(e)),
                }
            }
            p @ (Packet::Parameters(_)
            | Packet::Refresh(_)
            | Packet::Recalibration(_)
            | Packet::End { .. }) => match &mut self.params {
                Some(d) => out.extend(d.push_packet(&p).into_iter().map(StreamEvent::Parameters)),
                None => out.push(StreamEvent::Damaged(ProtocolError::NoHeader("parameter"))),
            },
            other => out.push(StreamEvent::Other(other)),
        }
        Ok(())
    }
}
