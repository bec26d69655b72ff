//! Shared by the decoder's tests: the committed clip, a library encode, a library decode.
#![allow(dead_code)]

use candide::{Frame, Model};
use facecodec_decoder::{Decoder, Notice, Output};
use facecodec_encoder::calibration::Calibration;
use facecodec_encoder::pipeline::{EncodeSession, EncodeSettings, EncodeStats, SessionSetup};
use facecodec_encoder::source::{FrameSource, RawOptions};
use facecodec_protocol::StreamDecoder;

pub use facecodec_tests::fixture;

pub const CLIP: &str = "carphone_clip_qcif.y4m";
pub const CLIP_CALIBRATION: &str = "carphone_clip_qcif.calibration.json";
pub const CLIP_STREAM: &str = "carphone_clip_qcif.fcdc";
pub const CLIP_EXPECTED: &str = "carphone_clip_qcif.expected.json";
pub const CLIP_FRAMES: &str = "carphone_clip_qcif.decoded.y4m";

pub fn clip_frames() -> Vec<Frame> {
    let s = FrameSource::open(fixture(CLIP).to_str().unwrap(), RawOptions::default()).unwrap();
    s.map(|f| f.unwrap()).collect()
}

pub struct Encoded {
    pub bytes: Vec<u8>,
    pub stats: EncodeStats,
    /// What the encoder says the decoder will show, per frame.
    pub reconstructed: Vec<(u64, Vec<f32>)>,
}

/// The committed clip through the library encoder, with the committed calibration.
pub fn encode_clip(bitrate: f64) -> Encoded {
    let model = Model::candide3();
    let calibration = Calibration::read(&fixture(CLIP_CALIBRATION), &model).unwrap();
    let mut source =
        FrameSource::open(fixture(CLIP).to_str().unwrap(), RawOptions::default()).unwrap();
    let (mut session, mut bytes) = EncodeSession::new(
        SessionSetup {
            model,
            format: source.format(),
            camera: calibration.camera,
            calibration: calibration.state,
            frame_count: source.frame_count(),
        },
        EncodeSettings {
            bitrate_bps: bitrate,
            ..EncodeSettings::default()
        },
    )
    .unwrap();
    session.keep_reconstructed(true);
    while let Some(f) = source.next_frame().unwrap() {
        bytes.extend(session.push_frame(&f).unwrap().bytes);
    }
    let (tail, stats) = session.finish().unwrap();
    bytes.extend(tail);
    Encoded {
        bytes,
        stats,
        reconstructed: session.take_reconstructed(),
    }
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

/// Bytes through StreamDecoder + Decoder, fed in chunks of `chunk` bytes.
pub fn decode_bytes(bytes: &[u8], chunk: usize) -> Decoded {
    let model = Model::candide3();
    let mut stream = StreamDecoder::new(&model);
    let mut decoder = Decoder::new(model);
    let mut d = Decoded::default();
    for c in bytes.chunks(chunk.max(1)) {
        let pushed = match stream.feed(c) {
            Ok(events) => push(&mut decoder, events, &mut d),
            Err(e) => Err(e.to_string()),
        };
        if let Err(e) = pushed {
            d.fatal = Some(e);
            return d;
        }
    }
    match stream.finish() {
        Ok(events) => {
            if let Err(e) = push(&mut decoder, events, &mut d) {
                d.fatal = Some(e);
                return d;
            }
        }
        // A stream cut inside a packet: what was decoded still counts.
        Err(e) => d.fatal = Some(e.to_string()),
    }
    take(decoder.finish(), &mut d);
    d
}

/// Stream events through the decoder; the first fatal error stops it.
fn push(
    decoder: &mut Decoder,
    events: Vec<facecodec_protocol::StreamEvent>,
    d: &mut Decoded,
) -> Result<(), String> {
    for e in events {
        take(decoder.push(e).map_err(|e| e.to_string())?, d);
    }
    Ok(())
}

fn take(outs: Vec<Output>, d: &mut Decoded) {
    for o in outs {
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
}
