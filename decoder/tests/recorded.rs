//! Recorded-file test: the committed stream of the committed clip must decode to the
//! committed parameters (checksum) and frames (Y, U, V PSNR ≥ 60 dB against the stored
//! decoded frames 0, 15 and 29).
//!
//! Regenerate deliberately, when the format or the encoder changes on purpose:
//!
//! ```sh
//! FACECODEC_REGENERATE=1 cargo test -p facecodec-decoder --test recorded
//! ```
//!
//! which re-encodes `tests/fixtures/carphone_clip_qcif.y4m` at 1000 bit/s with its committed
//! calibration (library encoder, same as `encode --calibration`) and rewrites
//! `carphone_clip_qcif.fcdc`, `.expected.json` and `.decoded.y4m`.

mod common;

use candide::quality::psnr;
use common::*;
use facecodec_decoder::parameter_checksum;
use facecodec_video::{read_all, FrameSink, Y4mSink};
use serde::{Deserialize, Serialize};

const STORED: [usize; 3] = [0, 15, 29];

#[derive(Debug, Serialize, Deserialize)]
struct Expected {
    frames: usize,
    parameter_checksum: String,
    stored_frames: Vec<usize>,
    stream_bytes: usize,
    bitrate_bps: f64,
}

fn regenerate() {
    let encoded = encode_clip(1000.0);
    let decoded = decode_bytes(&encoded.bytes, 1 << 16);
    assert_eq!(decoded.frames.len(), 30);
    std::fs::write(fixture(CLIP_STREAM), &encoded.bytes).unwrap();
    let expected = Expected {
        frames: decoded.frames.len(),
        parameter_checksum: format!(
            "{:016x}",
            parameter_checksum(decoded.values.iter().map(Vec::as_slice))
        ),
        stored_frames: STORED.to_vec(),
        stream_bytes: encoded.bytes.len(),
        bitrate_bps: 1000.0,
    };
    std::fs::write(
        fixture(CLIP_EXPECTED),
        serde_json::to_string_pretty(&expected).unwrap() + "\n",
    )
    .unwrap();
    let (format, _) = read_all(fixture(CLIP)).unwrap();
    let file = std::fs::File::create(fixture(CLIP_FRAMES)).unwrap();
    let mut sink = Y4mSink::new(std::io::BufWriter::new(file), &format).unwrap();
    for (n, &k) in STORED.iter().enumerate() {
        sink.write_frame(n as u64, &decoded.frames[k]).unwrap();
    }
    sink.flush().unwrap();
    eprintln!("regenerated {CLIP_STREAM}, {CLIP_EXPECTED}, {CLIP_FRAMES}");
}

#[test]
fn committed_stream_decodes_to_the_committed_parameters_and_frames() {
    if std::env::var_os("FACECODEC_REGENERATE").is_some() {
        regenerate();
    }
    let bytes = std::fs::read(fixture(CLIP_STREAM)).unwrap();
    let expected: Expected =
        serde_json::from_str(&std::fs::read_to_string(fixture(CLIP_EXPECTED)).unwrap()).unwrap();
    assert_eq!(bytes.len(), expected.stream_bytes);
    // Any chunking gives the same result (the decoder is incremental).
    for chunk in [1, 7, 1 << 16] {
        let d = decode_bytes(&bytes, chunk);
        assert!(d.fatal.is_none(), "{:?}", d.fatal);
        // A clean stream: nothing to say but its texture patch's new reference.
        assert!(
            d.notices
                .iter()
                .all(|n| matches!(n, facecodec_decoder::Notice::Patched { .. })),
            "clean stream, notices {:?}",
            d.notices
        );
        assert_eq!(d.frames.len(), expected.frames);
        assert_eq!(d.indices, (0..expected.frames as u64).collect::<Vec<_>>());
        let sum = format!(
            "{:016x}",
            parameter_checksum(d.values.iter().map(Vec::as_slice))
        );
        assert_eq!(sum, expected.parameter_checksum, "chunk {chunk}");
        let (_, stored) = read_all(fixture(CLIP_FRAMES)).unwrap();
        assert_eq!(stored.len(), expected.stored_frames.len());
        for (s, &k) in stored.iter().zip(&expected.stored_frames) {
            let f = &d.frames[k];
            for (a, b) in [(&f.y, &s.y), (&f.u, &s.u), (&f.v, &s.v)] {
                let p = psnr(&a.data, &b.data);
                assert!(
                    p >= 60.0,
                    "frame {k}: PSNR {p:.2} dB against the stored frame"
                );
            }
        }
    }
}

/// The clip's stream as the 1.4 encoder wrote it, and frames 0, 15 and 29 as the 1.4
/// decoder drew them (committed before stream 1.5); the same of 1.5 (before 1.6) and
/// of 1.6 (before 1.7).
const CLIP_STREAM_1_4: &str = "carphone_clip_qcif.v1_4.fcdc";
const CLIP_FRAMES_1_4: &str = "carphone_clip_qcif.v1_4.decoded.y4m";
const CLIP_STREAM_1_5: &str = "carphone_clip_qcif.v1_5.fcdc";
const CLIP_FRAMES_1_5: &str = "carphone_clip_qcif.v1_5.decoded.y4m";
const CLIP_STREAM_1_6: &str = "carphone_clip_qcif.v1_6.fcdc";
const CLIP_FRAMES_1_6: &str = "carphone_clip_qcif.v1_6.decoded.y4m";

/// The stream `stream` of minor version `minor` is drawn exactly as its own decoder drew
/// it (`frames`), and relabelled as the next minor version it is drawn otherwise: the
/// version is what keeps an old stream exact.
fn drawn_exactly_as_its_decoder_drew_it(stream: &str, frames: &str, minor: u8) {
    let bytes = std::fs::read(fixture(stream)).unwrap();
    assert_eq!(&bytes[4..6], &[1, minor], "a 1.{minor} stream");
    let d = decode_bytes(&bytes, 1 << 16);
    assert!(d.fatal.is_none(), "{:?}", d.fatal);
    assert_eq!(d.frames.len(), 30);
    let (_, stored) = read_all(fixture(frames)).unwrap();
    assert_eq!(stored.len(), STORED.len());
    for (s, &k) in stored.iter().zip(&STORED) {
        assert!(
            d.frames[k] == *s,
            "frame {k} differs from the 1.{minor} decoder's"
        );
    }
    let d = decode_bytes(&relabelled(&bytes, minor + 1), 1 << 16);
    assert!(d.fatal.is_none(), "{:?}", d.fatal);
    assert!(
        stored.iter().zip(&STORED).any(|(s, &k)| d.frames[k] != *s),
        "the 1.{} rules draw this clip as 1.{minor} did",
        minor + 1
    );
}

/// The clip's stream labelled minor version `minor` (the signature and the Header).
fn relabelled(bytes: &[u8], minor: u8) -> Vec<u8> {
    let mut relabelled = bytes.to_vec();
    relabelled[5] = minor;
    // The Header: type 0x01, a 2-byte length (251 bytes), major, minor, ..., CRC-32.
    assert_eq!(&relabelled[6..9], &[0x01, 0xfb, 0x01]);
    let end = 9 + 251;
    relabelled[10] = minor;
    let check = facecodec_protocol::crc32(&relabelled[6..end]).to_le_bytes();
    relabelled[end..end + 4].copy_from_slice(&check);
    relabelled
}

/// 1.5's closing lids change its patched frames.
#[test]
fn a_version_1_4_stream_is_drawn_exactly_as_the_1_4_decoder_drew_it() {
    drawn_exactly_as_its_decoder_drew_it(CLIP_STREAM_1_4, CLIP_FRAMES_1_4, 4);
}

/// 1.6's deblocking changes its patched frames (the patch at frame 4: its limit, 14, leaves
/// room for jumps to smooth).
#[test]
fn a_version_1_5_stream_is_drawn_exactly_as_the_1_5_decoder_drew_it() {
    drawn_exactly_as_its_decoder_drew_it(CLIP_STREAM_1_5, CLIP_FRAMES_1_5, 5);
}

/// 1.7 adds the adaptive predictor as a new value of the Header's α (9): a 1.6 stream's
/// α of 4/8 keeps its meaning, so the stream is drawn exactly as the 1.6 decoder drew it,
/// and relabelled 1.7 it is drawn the same (no rule of 1.7 applies to it).
#[test]
fn a_version_1_6_stream_is_drawn_exactly_as_the_1_6_decoder_drew_it() {
    let bytes = std::fs::read(fixture(CLIP_STREAM_1_6)).unwrap();
    assert_eq!(&bytes[4..6], &[1, 6], "a 1.6 stream");
    let (_, stored) = read_all(fixture(CLIP_FRAMES_1_6)).unwrap();
    assert_eq!(stored.len(), STORED.len());
    let relabelled = relabelled(&bytes, 7);
    for (label, stream) in [("1.6", &bytes), ("relabelled 1.7", &relabelled)] {
        let d = decode_bytes(stream, 1 << 16);
        assert!(d.fatal.is_none(), "{label}: {:?}", d.fatal);
        assert_eq!(d.frames.len(), 30);
        for (s, &k) in stored.iter().zip(&STORED) {
            assert!(
                d.frames[k] == *s,
                "{label}: frame {k} differs from the 1.6 decoder's"
            );
        }
    }
}

/// The committed stream is a 1.7 one with the adaptive predictor (the encoder's default).
#[test]
fn the_committed_stream_uses_the_adaptive_predictor() {
    let bytes = std::fs::read(fixture("carphone_clip_qcif.fcdc")).unwrap();
    assert_eq!(&bytes[4..6], &[1, 7]);
    let mut reader = facecodec_protocol::StreamReader::new();
    reader.feed(&bytes);
    reader.finish();
    let header = reader
        .drain()
        .into_iter()
        .find_map(|p| match p {
            Ok(facecodec_protocol::Packet::Header(h)) => Some(h),
            _ => None,
        })
        .expect("the stream's Header");
    assert!(header.adapts_prediction());
    assert_eq!(
        header.quant.predictor_alpha8,
        facecodec_protocol::ADAPTIVE_PREDICTOR
    );
}
