//! Shared by the decoder's tests: the committed clip, a library encode, a library decode.
#![allow(dead_code)]

use candide::{Frame, Model};
use facecodec_decoder::{Decoder, Notice, Output};
use facecodec_encoder::calibration::Calibration;
use facecodec_encoder::{EncodeStats, Encoder, EncoderConfig};
use facecodec_video::{read_all, FileSource, FrameSource, RawOptions};

pub use facecodec_tests::fixture;

pub const CLIP: &str = "carphone_clip_qcif.y4m";
pub const CLIP_CALIBRATION: &str = "carphone_clip_qcif.calibration.json";
pub const CLIP_STREAM: &str = "carphone_clip_qcif.fcdc";
pub const CLIP_EXPECTED: &str = "carphone_clip_qcif.expected.json";
pub const CLIP_FRAMES: &str = "carphone_clip_qcif.decoded.y4m";

pub fn clip_frames() -> Vec<Frame> {
    read_all(fixture(CLIP)).unwrap().1
}

pub struct Encoded {
    pub bytes: Vec<u8>,
    pub stats: EncodeStats,
    /// What the encoder says the decoder will show, per frame.
    pub reconstructed: Vec<(u64, Vec<f32>)>,
    /// The pictures of the new references (patched frames), as the encoder drew them.
    pub reference_pictures: Vec<(u64, Frame)>,
    /// The packets, as the encoder gave them.
    pub packets: Vec<facecodec_encoder::EncodedPacket>,
}

/// The committed clip through the library encoder, with the committed calibration
/// (what `encode --calibration` does).
pub fn encode_clip(bitrate: f64) -> Encoded {
    encode_frames(&clip_frames(), bitrate, |_| {})
}

/// `frames` (the committed clip's size and rate, its calibration) through the library
/// encoder at `bitrate`, the configuration changed by `tweak` first.
pub fn encode_frames(
    frames: &[Frame],
    bitrate: f64,
    tweak: impl FnOnce(&mut EncoderConfig),
) -> Encoded {
    encode_frames_with(frames, bitrate, tweak, |_, _| {})
}

/// [`encode_frames`], with `before(encoder, n)` called before frame n is sent (a
/// receiver's Refresh request, a new rate).
pub fn encode_frames_with(
    frames: &[Frame],
    bitrate: f64,
    tweak: impl FnOnce(&mut EncoderConfig),
    mut before: impl FnMut(&mut Encoder, usize),
) -> Encoded {
    let model = Model::candide3();
    let calibration = Calibration::read(&fixture(CLIP_CALIBRATION), &model).unwrap();
    let source = FileSource::open(fixture(CLIP).to_str().unwrap(), RawOptions::default()).unwrap();
    let mut config = EncoderConfig::new(source.format());
    config.bitrate_bps = bitrate;
    config.frame_count = Some(frames.len() as u64);
    config.calibration = Some(calibration);
    tweak(&mut config);
    let mut encoder = Encoder::new(model, config).unwrap();
    encoder.keep_reconstructed(true);
    let mut packets = Vec::new();
    let mut reference_pictures = Vec::new();
    for (n, f) in frames.iter().enumerate() {
        before(&mut encoder, n);
        encoder.send_frame(f.clone()).unwrap();
        while let Some(p) = encoder.receive_packet() {
            packets.push(p);
        }
        reference_pictures.extend(encoder.take_reference_pictures());
    }
    let stats = encoder.flush().unwrap();
    while let Some(p) = encoder.receive_packet() {
        packets.push(p);
    }
    reference_pictures.extend(encoder.take_reference_pictures());
    let mut bytes = facecodec_protocol::signature().to_vec();
    for p in &packets {
        bytes.extend(&p.data);
    }
    Encoded {
        bytes,
        stats,
        reconstructed: encoder.take_reconstructed(),
        reference_pictures,
        packets,
    }
}

/// The committed clip forwards, backwards, forwards … (`frames` in all): a face that
/// comes back to its start-up pose, as long as asked, with no cut.
pub fn clip_back_and_forth(frames: usize) -> Vec<Frame> {
    let clip = clip_frames();
    let n = clip.len();
    (0..frames)
        .map(|k| {
            let period = 2 * (n - 1);
            let phase = k % period;
            clip[if phase < n { phase } else { period - phase }].clone()
        })
        .collect()
}

#[derive(Default)]
pub struct Decoded {
    pub frames: Vec<Frame>,
    pub indices: Vec<u64>,
    pub values: Vec<Vec<f32>>,
    pub origins: Vec<facecodec_decoder::Origin>,
    pub notices: Vec<Notice>,
    pub header: bool,
    /// A fatal error of the stream decoder (model mismatch, version).
    pub fatal: Option<String>,
}

/// Bytes through the library decoder, fed in chunks of `chunk` bytes.
pub fn decode_bytes(bytes: &[u8], chunk: usize) -> Decoded {
    decode(
        Decoder::new(Model::candide3()),
        bytes.chunks(chunk.max(1)),
        Decoder::send_bytes,
    )
}

/// Whole packets (datagrams) through the library decoder in packet mode.
pub fn decode_packets<'a>(packets: impl IntoIterator<Item = &'a [u8]>) -> Decoded {
    decode(
        Decoder::for_packets(Model::candide3()),
        packets,
        Decoder::send_packet,
    )
}

/// As [`decode_packets`], but the first `first` packets are decoded, then the rest are
/// sent and the input ended before any more output is pulled (a transport that hands
/// over a batch and then the call's end).
pub fn decode_packets_then_a_batch<'a>(
    packets: impl IntoIterator<Item = &'a [u8]>,
    first: usize,
) -> Decoded {
    let mut decoder = Decoder::for_packets(Model::candide3());
    let mut d = Decoded::default();
    for (k, p) in packets.into_iter().enumerate() {
        decoder.send_packet(p);
        if k < first {
            if let Err(e) = pump(&mut decoder, &mut d) {
                d.fatal = Some(e);
                return d;
            }
        }
    }
    decoder.end_of_input();
    if let Err(e) = pump(&mut decoder, &mut d) {
        d.fatal = Some(e);
    }
    d
}

fn decode<'a>(
    mut decoder: Decoder,
    inputs: impl IntoIterator<Item = &'a [u8]>,
    send: fn(&mut Decoder, &[u8]),
) -> Decoded {
    let mut d = Decoded::default();
    for input in inputs {
        send(&mut decoder, input);
        if let Err(e) = pump(&mut decoder, &mut d) {
            d.fatal = Some(e);
            return d;
        }
    }
    decoder.end_of_input();
    if let Err(e) = pump(&mut decoder, &mut d) {
        d.fatal = Some(e);
    }
    d
}

/// Everything the decoder has to give now; the first fatal error stops it.
fn pump(decoder: &mut Decoder, d: &mut Decoded) -> Result<(), String> {
    while let Some(o) = decoder.receive().map_err(|e| e.to_string())? {
        match o {
            Output::Header(_) => d.header = true,
            Output::Frame(f) => {
                d.indices.push(f.index);
                d.values.push(f.values);
                d.origins.push(f.origin);
                d.frames.push(f.frame);
            }
            Output::Notice(n) => d.notices.push(n),
        }
    }
    Ok(())
}

/// Stream offsets where the Header packet and the first ReferenceTexture packet end.
pub fn packet_ends(s: &[u8]) -> (usize, usize) {
    use facecodec_protocol::{Packet, StreamReader};
    let mut reader = StreamReader::new();
    let mut header_end = 0;
    for (k, b) in s.iter().enumerate() {
        reader.feed(std::slice::from_ref(b));
        while let Ok(Some(p)) = reader.poll() {
            match p {
                Packet::Header(_) => header_end = k + 1,
                Packet::ReferenceTexture(_) => return (header_end, k + 1),
                _ => {}
            }
        }
    }
    panic!("no texture in the stream");
}
