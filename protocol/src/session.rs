//! The whole receiving side in one sans-IO object: bytes in, header, texture, per-frame
//! parameters and damage reports out. It wraps [`StreamReader`], the header's model
//! check, [`decode_texture`] and [`ParameterDecoder`].

use crate::error::{ProtocolError, Result};
use crate::packet::{texture_codec, Header, Packet};
use crate::params::{DecoderEvent, ParameterDecoder};
use crate::patch::{decode_patch, TexturePatch};
use crate::stream::StreamReader;
use crate::texture::decode_texture;
use candide::{Frame, Model};
use std::collections::VecDeque;

/// What [`StreamDecoder::feed`] reports, in stream order.
#[derive(Debug, Clone, PartialEq)]
pub enum StreamEvent {
    /// A (new) header: the decoder has checked the model and is ready for frames.
    Header(Box<Header>),
    /// A reference texture, decoded at the header's frame size. `at_frame`: taken at
    /// the decoded state of frame `frame_index` (codec 2), not at the base state.
    Texture {
        frame_index: u64,
        frame: Frame,
        at_frame: bool,
    },
    /// A texture patch (codec 3): frame `frame_index`'s picture plus the patch becomes
    /// the reference, taken at that frame's decoded state.
    Patch {
        frame_index: u64,
        patch: TexturePatch,
    },
    /// A refinement of the whole texture of frame `frame_index` (codec 4): the patch is
    /// added to that texture itself.
    Refinement {
        frame_index: u64,
        patch: TexturePatch,
    },
    /// A frame's parameters, a concealment, a recalibration, the end (see DecoderEvent).
    Parameters(DecoderEvent),
    /// Damage that was skipped (corrupt bytes, a texture that does not decode, a
    /// parameter packet before any header): not fatal.
    Damaged(ProtocolError),
    /// The encoder lost the face (`lost`) or tracks it again from this frame on.
    Tracking { frame_index: u64, lost: bool },
    /// From this frame on the frames are drawn from reference `reference` (SPEC §4.8).
    /// `restart`: reference 1 is dropped first, and a decoder out of step (it skipped a
    /// patch) is in step again.
    UseReference {
        frame_index: u64,
        reference: u8,
        restart: bool,
    },
    /// From this frame on, an open mouth's untextured interior is drawn in `colour`
    /// (Y, U, V; SPEC §4.9).
    MouthInterior { frame_index: u64, colour: [u8; 3] },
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
    /// Events of the packet being delivered, not yet polled.
    pending: VecDeque<StreamEvent>,
    finished: bool,
    joining: bool,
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
            pending: VecDeque::new(),
            finished: false,
            joining: false,
        }
    }

    /// The stream is picked up under way ([`ParameterDecoder::join`]): call before the
    /// packets of the join (the Header may come again, and is then the same).
    pub fn join(&mut self) {
        self.joining = true;
        if let Some(p) = &mut self.params {
            p.join();
        }
    }

    pub fn header(&self) -> Option<&Header> {
        self.header.as_ref()
    }

    /// Feeds bytes; returns what they completed. `Err` only for what stops decoding for
    /// good: a stream for another model, or an unknown major version.
    pub fn feed(&mut self, bytes: &[u8]) -> Result<Vec<StreamEvent>> {
        self.push_bytes(bytes);
        self.drain()
    }

    /// End of input: the rest is parsed or reported, pending skipped frames hold.
    pub fn finish(&mut self) -> Result<Vec<StreamEvent>> {
        self.end_of_input();
        self.drain()
    }

    fn drain(&mut self) -> Result<Vec<StreamEvent>> {
        let mut out = Vec::new();
        while let Some(e) = self.poll()? {
            out.push(e);
        }
        Ok(out)
    }

    /// Buffers bytes without parsing them: [`StreamDecoder::poll`] parses one packet at a
    /// time, so memory holds the input and one packet's events, never a whole stream's.
    pub fn push_bytes(&mut self, bytes: &[u8]) {
        self.reader.feed(bytes);
    }

    /// One whole packet that arrived on its own (a datagram, already framed and
    /// checked by [`crate::decode_packet`]): its events come from `poll`, before any
    /// later bytes' events.
    pub fn push_packet(&mut self, packet: Packet) -> Result<()> {
        if self.failed {
            return Ok(());
        }
        let mut out = Vec::new();
        self.packet(packet, &mut out)?;
        self.pending.extend(out);
        Ok(())
    }

    /// No more bytes will come (then `poll` delivers the rest and the end).
    pub fn end_of_input(&mut self) {
        self.reader.finish();
    }

    /// The next event of the bytes pushed so far; Ok(None): more bytes are needed (or,
    /// after `end_of_input`, the stream is over). `Err` only for what stops decoding for
    /// good, as in [`StreamDecoder::feed`].
    pub fn poll(&mut self) -> Result<Option<StreamEvent>> {
        loop {
            if let Some(e) = self.pending.pop_front() {
                return Ok(Some(e));
            }
            if self.failed {
                return Ok(None);
            }
            let mut out = Vec::new();
            match self.reader.poll() {
                Ok(Some(packet)) => self.packet(packet, &mut out)?,
                Ok(None) => {
                    if self.reader.is_finished() && !self.finished {
                        self.finished = true;
                        if let Some(p) = &mut self.params {
                            out.extend(p.finish().into_iter().map(StreamEvent::Parameters));
                        }
                        if out.is_empty() {
                            return Ok(None);
                        }
                    } else {
                        return Ok(None);
                    }
                }
                Err(e @ ProtocolError::UnsupportedVersion { .. }) => {
                    self.failed = true;
                    return Err(e);
                }
                Err(e) => out.push(StreamEvent::Damaged(e)),
            }
            self.pending.extend(out);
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
                    let mut params = ParameterDecoder::with_fingerprint(&h, self.fingerprint)?;
                    if self.joining {
                        params.join();
                    }
                    self.params = Some(params);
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
                if t.codec == texture_codec::RESIDUAL_PATCH
                    || t.codec == texture_codec::RESIDUAL_REFINEMENT
                {
                    let frame_index = t.frame_index;
                    match decode_patch(
                        &t.data,
                        h.width as usize,
                        h.height as usize,
                        h.deblocks_patches(),
                    ) {
                        Ok(patch) if t.codec == texture_codec::RESIDUAL_PATCH => {
                            out.push(StreamEvent::Patch { frame_index, patch })
                        }
                        Ok(patch) => out.push(StreamEvent::Refinement { frame_index, patch }),
                        Err(e) => out.push(StreamEvent::Damaged(e)),
                    }
                    return Ok(());
                }
                let at_frame = t.codec == texture_codec::JPEG_PLANES_AT_FRAME;
                if t.codec != texture_codec::JPEG_PLANES && !at_frame {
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
                        at_frame,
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
            Packet::Tracking { frame_index, lost } => {
                out.push(StreamEvent::Tracking { frame_index, lost })
            }
            Packet::UseReference {
                frame_index,
                reference,
                restart,
            } => out.push(StreamEvent::UseReference {
                frame_index,
                reference,
                restart,
            }),
            Packet::MouthInterior {
                frame_index,
                colour,
            } => out.push(StreamEvent::MouthInterior {
                frame_index,
                colour,
            }),
            other => out.push(StreamEvent::Other(other)),
        }
        Ok(())
    }
}
