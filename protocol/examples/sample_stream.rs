//! Writes a small complete stream (Header, ReferenceTexture of a flat frame, 3 s of
//! rate-controlled parameters at 600 bit/s, End) to the path given, e.g. as a fuzzing
//! seed or a decoder test input.
//!
//! `cargo run -p facecodec-protocol --example sample_stream -- out.fcdc`

use candide::{Auv, Frame, Model};
use facecodec_protocol::trajectories::smooth;
use facecodec_protocol::*;

fn main() -> Result<()> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "sample.fcdc".to_string());
    let model = Model::candide3();
    let header = Header::new(&model, 64, 48, (30, 1), &Auv::TRACKED);
    let mut writer = StreamWriter::new();
    let mut bytes = Vec::new();
    writer.write_into(&Packet::Header(Box::new(header.clone())), &mut bytes)?;
    let texture = encode_texture(
        &Frame::filled(64, 48, 120, 110, 140),
        DEFAULT_TEXTURE_QUALITY,
    )?;
    writer.write_into(
        &Packet::ReferenceTexture(ReferenceTexture {
            codec: texture_codec::JPEG_PLANES,
            frame_index: 0,
            data: texture,
        }),
        &mut bytes,
    )?;
    let mut enc = ParameterEncoder::new(&header, PacketConfig::for_rate(600.0, 30.0))?;
    let mut rc = RateController::new(RateConfig::new(600.0, 30.0));
    for x in smooth(90, 30.0, 8, 1) {
        rc.encode(&mut enc, &x)?;
    }
    rc.finish(&mut enc)?;
    for p in enc.take_packets() {
        writer.write_into(&p, &mut bytes)?;
    }
    std::fs::write(&path, &bytes).map_err(|e| ProtocolError::BadInput(e.to_string()))?;
    println!("{path}: {} bytes", bytes.len());
    Ok(())
}
