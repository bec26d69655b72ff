//! The mouth's interior colour (SPEC §4.9, version 1.4): a decoder draws the flat fill
//! of an open mouth in the colour the stream names from its frame on, and a decoder
//! that does not know the packet draws the default.

mod common;

use candide::Auv;
use common::*;
use facecodec_protocol::{
    kind, texture_codec, FrameControl, Header, Packet, PacketConfig, ParameterEncoder,
};

const COLOUR: [u8; 3] = [201, 90, 170];
const FRAMES: u64 = 30;

/// The clip's Header and textures, then 30 frames of the base state with the jaw
/// dropped (an open mouth the shut reference cannot texture), with `extra`
/// between the textures and the parameters.
fn open_mouth_stream(encoded: &Encoded, extra: Option<Packet>) -> Vec<u8> {
    let mut bytes = facecodec_protocol::signature().to_vec();
    let mut header: Option<Header> = None;
    for p in &encoded.packets {
        match &p.packet {
            Packet::Header(h) => header = Some((**h).clone()),
            // The start-up texture and its refinement, not the clip's patches.
            Packet::ReferenceTexture(t) if t.codec != texture_codec::RESIDUAL_PATCH => {}
            _ => continue,
        }
        bytes.extend(&p.data);
    }
    let header = header.expect("a header");
    let jaw = 6 + header
        .aus
        .iter()
        .position(|&u| u == Auv::JawDrop)
        .expect("the jaw among the units");
    let mut values = header.base.clone();
    values[jaw] = 1.0;
    let mut params = ParameterEncoder::new(&header, PacketConfig::frames(10)).unwrap();
    for n in 0..FRAMES {
        let control = if n == 0 {
            FrameControl::refresh(0)
        } else {
            FrameControl::code(0)
        };
        params.push(&values, control).unwrap();
    }
    params.finish().unwrap();
    if let Some(e) = extra {
        bytes.extend(e.to_bytes().unwrap());
    }
    for p in params.take_packets() {
        bytes.extend(p.to_bytes().unwrap());
    }
    bytes
}

#[test]
fn the_named_colour_fills_the_open_mouth_from_its_frame_on() {
    let encoded = encode_clip(1000.0);
    let plain = decode_bytes(&open_mouth_stream(&encoded, None), 4096);
    let from = 10;
    let coloured = decode_bytes(
        &open_mouth_stream(
            &encoded,
            Some(Packet::MouthInterior {
                frame_index: from,
                colour: COLOUR,
            }),
        ),
        4096,
    );
    assert!(coloured.fatal.is_none(), "{:?}", coloured.fatal);
    assert_eq!(plain.frames.len(), coloured.frames.len());
    let mut changed = 0;
    for (n, (a, b)) in plain.frames.iter().zip(&coloured.frames).enumerate() {
        if (n as u64) < from {
            assert!(a == b, "frame {n} changed before the packet's frame");
            continue;
        }
        for (i, (&pa, &pb)) in a.y.data.iter().zip(&b.y.data).enumerate() {
            if pa != pb {
                // Only the flat fill changes: the default's luma for the new one.
                assert_eq!(
                    (pa, pb),
                    (candide::MOUTH_INTERIOR_YUV[0], COLOUR[0]),
                    "frame {n}, pixel {i}"
                );
                changed += 1;
            }
        }
        for (k, (pa, pb)) in [(&a.u, &b.u), (&a.v, &b.v)].into_iter().enumerate() {
            for (&qa, &qb) in pa.data.iter().zip(&pb.data) {
                if qa != qb {
                    assert_eq!(
                        (qa, qb),
                        (candide::MOUTH_INTERIOR_YUV[1 + k], COLOUR[1 + k])
                    );
                }
            }
        }
    }
    // Every frame from the packet's on: 20 frames of an open mouth.
    assert!(
        changed >= 20 * 10,
        "{changed} pixels of an open mouth took the colour"
    );
    assert_eq!(plain.frames.len() as u64, FRAMES);
}

/// A 1.3 decoder does not know type 0x4B: it skips it (SPEC §2) and draws the default
/// colour. Modelled by renaming the packet to a type this decoder does not know.
#[test]
fn a_decoder_that_does_not_know_the_colour_draws_the_default() {
    let encoded = encode_clip(1000.0);
    let plain = decode_bytes(&open_mouth_stream(&encoded, None), 4096);
    let mut payload = Packet::MouthInterior {
        frame_index: 3,
        colour: COLOUR,
    }
    .to_bytes()
    .unwrap();
    payload.truncate(payload.len() - 2);
    let unknown = Packet::Unknown {
        kind: kind::MOUTH_INTERIOR + 4,
        payload: payload[2..].to_vec(),
    };
    let old = decode_bytes(&open_mouth_stream(&encoded, Some(unknown)), 4096);
    assert!(old.fatal.is_none(), "{:?}", old.fatal);
    assert!(old.frames == plain.frames);
    // What this decoder draws from the same packet, known.
    let new = decode_bytes(
        &open_mouth_stream(
            &encoded,
            Some(Packet::MouthInterior {
                frame_index: 3,
                colour: COLOUR,
            }),
        ),
        4096,
    );
    assert!(new.frames != plain.frames, "the colour changed nothing");
}

/// A Header of another stream starts over: the colour of the stream before is not
/// this one's.
#[test]
fn another_streams_header_brings_back_the_default() {
    let encoded = encode_clip(1000.0);
    let plain = decode_bytes(&open_mouth_stream(&encoded, None), 4096);
    let mut bytes = open_mouth_stream(
        &encoded,
        Some(Packet::MouthInterior {
            frame_index: 0,
            colour: COLOUR,
        }),
    );
    // Then the plain stream again under a header that differs in its frame count only:
    // a new session with the same geometry.
    let signature = facecodec_protocol::signature().len();
    let second = open_mouth_stream(&encoded, None).split_off(signature);
    let (mut h, header_len) = encoded
        .packets
        .iter()
        .find_map(|p| match &p.packet {
            Packet::Header(h) => Some(((**h).clone(), p.data.len())),
            _ => None,
        })
        .expect("a header");
    h.frame_count = None;
    bytes.extend(Packet::Header(Box::new(h)).to_bytes().unwrap());
    bytes.extend(&second[header_len..]);
    let d = decode_bytes(&bytes, 4096);
    assert!(d.fatal.is_none(), "{:?}", d.fatal);
    let frames = FRAMES as usize;
    assert_eq!(d.frames.len(), 2 * frames);
    assert!(
        d.frames[..frames] != plain.frames[..],
        "the first session's colour"
    );
    assert!(
        d.frames[frames..] == plain.frames[..],
        "the second session draws the default"
    );
}

/// akiyo (../shared): her mouth parts on lips and teeth far brighter than the default
/// cavity. The encoder measures and sends the colour; the decoder draws the encoder's
/// pictures exactly (the closed loop of the patches holds), and the colour is worth
/// face PSNR against the same stream drawn with the default (its packets dropped).
#[test]
#[ignore = "needs ../shared"]
fn akiyo_gets_her_mouth_colour_and_the_closed_loop_holds() {
    use candide::Model;
    use facecodec_encoder::{Encoder, EncoderConfig};
    use facecodec_quality::QualityMeter;
    use facecodec_video::read_all;
    let Some(path) = facecodec_tests::shared_sequence("akiyo_cif.y4m") else {
        panic!("../shared/data/sequences/akiyo_cif.y4m is missing (set FACECODEC_SHARED)");
    };
    let (format, frames) = read_all(&path).unwrap();
    let mut face = Vec::new();
    for texture_share in [0.6, 0.0] {
        let mut config = EncoderConfig::new(format);
        config.bitrate_bps = 1000.0;
        config.texture_updates.share = texture_share;
        config.frame_count = Some(frames.len() as u64);
        let mut encoder = Encoder::new(Model::candide3(), config).unwrap();
        encoder.keep_reconstructed(true);
        let (mut packets, mut pictures) = (Vec::new(), Vec::new());
        for f in &frames {
            encoder.send_frame(f.clone()).unwrap();
            while let Some(p) = encoder.receive_packet() {
                packets.push(p);
            }
            pictures.extend(encoder.take_reference_pictures());
        }
        let stats = encoder.flush().unwrap();
        while let Some(p) = encoder.receive_packet() {
            packets.push(p);
        }
        assert!(stats.mouth_interiors >= 1, "{stats:?}");
        assert_eq!(stats.window_violations, 0);
        assert_eq!(stats.window_10s_violations, 0);
        // The colour's packets are parameter packets (SPEC §6.1): every 2-s window of
        // them, by the slot each was emitted at, within the parameters' cap.
        let window = (2.0 * format.fps_f64()).round() as usize;
        let mut bits = vec![0u64; frames.len() + 1];
        for p in packets.iter().filter(|p| p.kind.is_parameter_stream()) {
            bits[(p.frame as usize).min(frames.len())] += p.data.len() as u64 * 8;
        }
        let largest = (0..bits.len())
            .map(|s| bits[s..(s + window).min(bits.len())].iter().sum::<u64>())
            .max()
            .unwrap_or(0);
        assert!(
            largest as f64 <= stats.window_limit_bits,
            "2-s window {largest} bits, cap {}",
            stats.window_limit_bits
        );
        let stream = |keep_mouth: bool| {
            let mut bytes = facecodec_protocol::signature().to_vec();
            for p in &packets {
                if keep_mouth || !matches!(p.packet, Packet::MouthInterior { .. }) {
                    bytes.extend(&p.data);
                }
            }
            bytes
        };
        let with = decode_bytes(&stream(true), 4096);
        assert_eq!(with.frames.len(), frames.len());
        for (n, picture) in &pictures {
            assert!(
                with.frames[*n as usize] == *picture,
                "frame {n}: the decoder's picture is not the encoder's"
            );
        }
        if texture_share > 0.0 {
            assert!(!pictures.is_empty(), "akiyo at 1000 bit/s gets patches");
            continue;
        }
        let without = decode_bytes(&stream(false), 4096);
        for d in [&with, &without] {
            let mut meter = QualityMeter::new(&format).unwrap();
            for (k, (a, b)) in d.frames.iter().zip(&frames).enumerate() {
                meter.add(k as u64, a, b).unwrap();
            }
            face.push(meter.summary().face_psnr_db.unwrap());
        }
    }
    eprintln!(
        "face PSNR with the mouth colour {:.2} dB, default {:.2}",
        face[0], face[1]
    );
    assert!(face[0] > face[1] + 0.5, "{face:?}");
    // Off (what calls do by default): no colour is sent.
    let mut config = EncoderConfig::new(format);
    config.mouth_colour = false;
    config.frame_count = Some(frames.len() as u64);
    let mut encoder = Encoder::new(Model::candide3(), config).unwrap();
    let mut sent = 0;
    for f in &frames {
        encoder.send_frame(f.clone()).unwrap();
        while let Some(p) = encoder.receive_packet() {
            sent += usize::from(matches!(p.packet, Packet::MouthInterior { .. }));
        }
    }
    let stats = encoder.flush().unwrap();
    while let Some(p) = encoder.receive_packet() {
        sent += usize::from(matches!(p.packet, Packet::MouthInterior { .. }));
    }
    assert_eq!((sent, stats.mouth_interiors), (0, 0));
}
