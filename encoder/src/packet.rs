//! Typed packets out of the encoder, with what a transport needs to know of each.

use facecodec_protocol::Packet;

/// What kind of packet (SPEC §3.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PacketKind {
    Header,
    ReferenceTexture,
    Recalibration,
    Refresh,
    Parameters,
    End,
    /// The face lost, or tracked again (version 1.1).
    Tracking,
    /// Which reference the frames are drawn from (version 1.2).
    UseReference,
    /// The colour of an open mouth's interior (version 1.4).
    MouthInterior,
}

impl PacketKind {
    pub fn of(packet: &Packet) -> Option<PacketKind> {
        Some(match packet {
            Packet::Header(_) => PacketKind::Header,
            Packet::ReferenceTexture(_) => PacketKind::ReferenceTexture,
            Packet::Recalibration(_) => PacketKind::Recalibration,
            Packet::Refresh(_) => PacketKind::Refresh,
            Packet::Parameters(_) => PacketKind::Parameters,
            Packet::End { .. } => PacketKind::End,
            Packet::Tracking { .. } => PacketKind::Tracking,
            Packet::UseReference { .. } => PacketKind::UseReference,
            Packet::MouthInterior { .. } => PacketKind::MouthInterior,
            _ => return None,
        })
    }

    /// Packets the decoder cannot do without (the stream's geometry and texture): they
    /// travel on a reliable channel. The others (Refresh, Parameters, End) may be lost:
    /// the decoder conceals the frames they carried and resumes at the next Refresh.
    pub fn must_arrive(self) -> bool {
        matches!(
            self,
            PacketKind::Header
                | PacketKind::ReferenceTexture
                | PacketKind::Recalibration
                | PacketKind::UseReference
                | PacketKind::MouthInterior
        )
    }

    /// Counted in the parameter stream of the rate rule (SPEC §6).
    pub fn is_parameter_stream(self) -> bool {
        matches!(
            self,
            PacketKind::Refresh
                | PacketKind::Parameters
                | PacketKind::End
                | PacketKind::Recalibration
                | PacketKind::Tracking
                | PacketKind::MouthInterior
        )
    }
}

/// One packet of the stream, whole.
#[derive(Debug, Clone, PartialEq)]
pub struct EncodedPacket {
    pub kind: PacketKind,
    /// The packet.
    pub packet: Packet,
    /// Its bytes as framed on the wire (SPEC §3: type, length, payload, check). A file
    /// or pipe stream is the signature (`facecodec_protocol::signature()`)
    /// followed by these, in order; a datagram carries exactly one.
    pub data: Vec<u8>,
    /// The frame slot it was completed at (the 2-s windows of the rate rule count it
    /// there; a live sender sends it at that slot's time).
    pub frame: u64,
    /// Must reach the decoder: a reliable channel carries it. True for the Header, the
    /// textures and Recalibration, and for any packet larger than the maximum packet
    /// size (a texture usually is).
    pub reliable: bool,
}
