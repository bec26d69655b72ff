//! Framing and the resynchronising reader: round trips, truncation at every offset, bit
//! flips, hostile lengths, signature and version, datagrams.

use candide::{Auv, Frame, Model};
use facecodec_protocol::trajectories::{smooth, SplitMix};
use facecodec_protocol::*;
use facecodec_protocol::{kind, Limits};

fn header(model: &Model) -> Header {
    let mut h = Header::new(model, 176, 144, (30, 1), &Auv::TRACKED);
    h.frame_count = Some(60);
    h.shape = (0..h.shape.len()).map(|i| i as f32 * 0.01).collect();
    h.base = (0..h.parameter_count()).map(|i| i as f32 * 0.1).collect();
    h
}

/// Every packet type, as an encoder would send them: header, texture, parameters with a
/// refresh and a recalibration, reserved types, End.
fn sample_packets(model: &Model) -> Vec<Packet> {
    let h = header(model);
    let mut packets = vec![Packet::Header(Box::new(h.clone()))];
    let frame = Frame::filled(176, 144, 120, 100, 140);
    packets.push(Packet::ReferenceTexture(ReferenceTexture {
        codec: texture_codec::JPEG_PLANES,
        frame_index: 0,
        data: encode_texture(&frame, 50).unwrap(),
    }));
    // Its face's refinement (codec 4, version 1.3).
    let finer = Frame::filled(176, 144, 124, 98, 141);
    let refinement = TexturePatch::between(&finer, &frame, 40, 30, 64, 80).unwrap();
    packets.push(Packet::ReferenceTexture(ReferenceTexture {
        codec: texture_codec::RESIDUAL_REFINEMENT,
        frame_index: 0,
        data: encode_patch(&refinement, 6).unwrap(),
    }));
    let mut enc = ParameterEncoder::new(&h, PacketConfig::frames(10)).unwrap();
    let traj = smooth(60, 30.0, 8, 3);
    for (n, x) in traj.iter().enumerate() {
        let control = match n {
            20 => FrameControl::refresh(12),
            _ if n % 3 == 1 => FrameControl::skip(),
            _ => FrameControl::code(10),
        };
        if n == 40 {
            enc.recalibrate(1.1, &h.shape, x, false).unwrap();
        }
        enc.push(x, control).unwrap();
    }
    enc.finish().unwrap();
    let mut params = enc.take_packets();
    let end = params.pop().unwrap();
    packets.append(&mut params);
    packets.push(Packet::Tracking {
        frame_index: 45,
        lost: true,
    });
    packets.push(Packet::Tracking {
        frame_index: 55,
        lost: false,
    });
    packets.push(Packet::UseReference {
        frame_index: 58,
        reference: 1,
        restart: false,
    });
    packets.push(Packet::UseReference {
        frame_index: 59,
        reference: 0,
        restart: true,
    });
    packets.push(Packet::NewReference(vec![1, 2, 3]));
    packets.push(Packet::RegionPatch(vec![]));
    packets.push(Packet::Unknown {
        kind: 0x30,
        payload: vec![9; 5],
    });
    packets.push(end);
    packets
}

fn write_all(packets: &[Packet]) -> Vec<u8> {
    let mut w = StreamWriter::new();
    let mut out = Vec::new();
    for p in packets {
        w.write_into(p, &mut out).unwrap();
    }
    assert_eq!(w.bytes_written(), out.len() as u64);
    out
}

fn read_all(bytes: &[u8], chunk: usize) -> Vec<Result<Packet>> {
    let mut r = StreamReader::new();
    let mut out = Vec::new();
    for c in bytes.chunks(chunk.max(1)) {
        r.feed(c);
        out.extend(r.drain());
    }
    r.finish();
    out.extend(r.drain());
    out
}

#[test]
fn round_trip_every_packet_type_any_chunking() {
    let model = Model::candide3();
    let packets = sample_packets(&model);
    let kinds: std::collections::BTreeSet<u8> = packets.iter().map(|p| p.kind()).collect();
    for k in [
        kind::HEADER,
        kind::REFERENCE_TEXTURE,
        kind::RECALIBRATION,
        kind::REFRESH,
        kind::PARAMETERS,
        kind::END,
        kind::TRACKING,
        kind::NEW_REFERENCE,
        kind::REGION_PATCH,
    ] {
        assert!(kinds.contains(&k), "sample lacks type {k:#x}");
    }
    let bytes = write_all(&packets);
    assert_eq!(&bytes[..4], b"FCDC");
    for chunk in [1, 2, 3, 7, 64, bytes.len()] {
        let got: Vec<Packet> = read_all(&bytes, chunk)
            .into_iter()
            .map(|r| r.unwrap())
            .collect();
        assert_eq!(got, packets, "chunk size {chunk}");
    }
    // Each packet alone is a valid datagram.
    for p in &packets {
        assert_eq!(&decode_packet(&p.to_bytes().unwrap()).unwrap(), p);
    }
}

#[test]
fn header_fields_survive_and_model_is_checked() {
    let model = Model::candide3();
    let mut h = header(&model);
    h.pixel_aspect = (12, 11);
    h.chroma_siting = candide::ChromaSiting::TopLeft;
    h.fps = (30000, 1001);
    h.frame_count = None;
    h.quant.predictor_alpha8 = 0;
    let p = Packet::Header(Box::new(h.clone()));
    let Packet::Header(back) = decode_packet(&p.to_bytes().unwrap()).unwrap() else {
        panic!("not a header");
    };
    assert_eq!(*back, h);
    assert_eq!(back.parameter_count(), 14);
    assert!(back.check_model(&model).is_ok());
    let mut other = h.clone();
    other.model_fingerprint ^= 1;
    let err = other.check_model(&model).unwrap_err();
    assert!(matches!(err, ProtocolError::ModelMismatch { .. }));
    assert!(err.to_string().contains("same Candide model"), "{err}");
    assert!(ParameterDecoder::new(&other, &model).is_err());
}

#[test]
fn truncation_at_every_offset_never_panics_and_keeps_a_prefix() {
    let model = Model::candide3();
    let packets = sample_packets(&model);
    let bytes = write_all(&packets);
    // Packet boundaries: after the signature and after each packet.
    let mut boundaries = vec![SIGNATURE_LEN];
    for p in &packets {
        let last = *boundaries.last().unwrap();
        boundaries.push(last + p.to_bytes().unwrap().len());
    }
    assert_eq!(*boundaries.last().unwrap(), bytes.len());
    for cut in 0..bytes.len() {
        let results = read_all(&bytes[..cut], 5);
        let good: Vec<&Packet> = results.iter().filter_map(|r| r.as_ref().ok()).collect();
        // Exactly the packets wholly inside the prefix come out, in order.
        let complete = boundaries
            .iter()
            .filter(|&&b| b <= cut)
            .count()
            .saturating_sub(1);
        assert_eq!(good.len(), complete, "cut at {cut}");
        for (g, p) in good.iter().zip(&packets) {
            assert_eq!(*g, p, "cut at {cut}");
        }
        // A cut inside the signature or a packet is reported.
        let at_boundary = cut == 0 || boundaries.contains(&cut);
        assert_eq!(
            results.iter().any(|r| r.is_err()),
            !at_boundary,
            "cut at {cut}: {results:?}"
        );
    }
}

#[test]
fn bit_flips_are_detected_and_the_reader_resyncs() {
    let model = Model::candide3();
    let packets = sample_packets(&model);
    let bytes = write_all(&packets);
    let mut rng = SplitMix::new(99);
    let mut total_recovered = 0usize;
    for trial in 0..300 {
        let mut damaged = bytes.clone();
        let flips = 1 + (trial % 3);
        for _ in 0..flips {
            let bit = (rng.next_u64() % (damaged.len() as u64 * 8)) as usize;
            damaged[bit / 8] ^= 1 << (bit % 8);
        }
        let results = read_all(&damaged, 13);
        let good: Vec<&Packet> = results.iter().filter_map(|r| r.as_ref().ok()).collect();
        // A CRC-32/CRC-16 protected packet that comes through is one that was sent.
        for g in &good {
            assert!(packets.contains(g), "trial {trial}: invented packet {g:?}");
        }
        total_recovered += good.len();
        // The damage is reported (a flip in the signature, or in a packet).
        assert!(
            results.iter().any(|r| r.is_err()),
            "trial {trial}: no error reported"
        );
    }
    // Most packets survive a few flips (only the hit ones are lost).
    assert!(
        total_recovered as f64 > 0.8 * 300.0 * packets.len() as f64,
        "{total_recovered}"
    );
}

#[test]
fn resync_after_garbage_between_packets() {
    let model = Model::candide3();
    let packets = sample_packets(&model);
    let mut bytes = write_all(&packets[..3]);
    let garbage: Vec<u8> = (0..200u32).map(|i| (i * 37 + 11) as u8).collect();
    bytes.extend_from_slice(&garbage);
    for p in &packets[3..] {
        bytes.extend_from_slice(&p.to_bytes().unwrap());
    }
    let results = read_all(&bytes, 17);
    let good: Vec<Packet> = results.iter().filter_map(|r| r.clone().ok()).collect();
    assert_eq!(good, packets);
    let errors: Vec<&ProtocolError> = results.iter().filter_map(|r| r.as_ref().err()).collect();
    assert!(!errors.is_empty());
    let skipped: u64 = errors
        .iter()
        .map(|e| match e {
            ProtocolError::Corrupt { skipped, .. } => *skipped,
            _ => 0,
        })
        .sum();
    assert_eq!(skipped, garbage.len() as u64);
}

#[test]
fn hostile_lengths_are_limit_errors_not_allocations() {
    // A Parameters packet claiming 200 MB: refused at once (no waiting for the bytes).
    let mut bytes = signature().to_vec();
    bytes.push(kind::PARAMETERS);
    bytes.extend_from_slice(&[0x80, 0x80, 0x80, 0x60]);
    let mut r = StreamReader::new();
    r.feed(&bytes);
    r.finish();
    let out = r.drain();
    assert!(out.iter().all(|x| x.is_err()));
    assert!(
        out.iter()
            .any(|e| matches!(e, Err(ProtocolError::Corrupt { cause, .. })
        if matches!(**cause, ProtocolError::Limit { .. }))),
        "{out:?}"
    );
    // A 5-byte length varint is malformed.
    let tiny = Limits {
        max_small_payload: 16,
        ..Limits::default()
    };
    let mut r = StreamReader::with_limits(tiny);
    r.feed(&signature());
    let mut p = Packet::End { frame_count: 3 }.to_bytes().unwrap();
    r.feed(&p);
    assert_eq!(r.poll().unwrap(), Some(Packet::End { frame_count: 3 }));
    // A payload above the configured limit.
    p = Packet::Unknown {
        kind: 0x31,
        payload: vec![0; 40],
    }
    .to_bytes()
    .unwrap();
    r.feed(&p);
    r.finish();
    let e = r.poll().unwrap_err();
    assert!(
        matches!(e, ProtocolError::Corrupt { ref cause, .. }
        if matches!(**cause, ProtocolError::Limit { what: "payload length", .. })),
        "{e}"
    );
    // Hostile counts inside a valid frame: a header with 200 shape units.
    let model = Model::candide3();
    let mut h = header(&model);
    h.shape = vec![0.0; 200];
    assert!(matches!(
        Packet::Header(Box::new(h)).to_bytes(),
        Err(ProtocolError::Limit { .. })
    ));
}

#[test]
fn signature_and_version() {
    let mut r = StreamReader::new();
    r.feed(b"RIFF\x01\x00");
    assert!(matches!(r.poll(), Err(ProtocolError::BadMagic(_))));
    let mut r = StreamReader::new();
    r.feed(b"FCDC\x02\x00");
    r.feed(&Packet::End { frame_count: 1 }.to_bytes().unwrap());
    let e = r.poll().unwrap_err();
    assert!(matches!(
        e,
        ProtocolError::UnsupportedVersion { major: 2, .. }
    ));
    assert_eq!(
        r.poll().unwrap(),
        None,
        "nothing after an unknown major version"
    );
    // Minor versions are accepted.
    let mut r = StreamReader::new();
    r.feed(b"FCDC\x01\x07");
    r.feed(&Packet::End { frame_count: 1 }.to_bytes().unwrap());
    assert_eq!(r.poll().unwrap(), Some(Packet::End { frame_count: 1 }));
    // Bare packets without the signature.
    let mut r = StreamReader::without_signature();
    r.feed(&Packet::End { frame_count: 2 }.to_bytes().unwrap());
    assert_eq!(r.poll().unwrap(), Some(Packet::End { frame_count: 2 }));
    // Datagram with trailing bytes.
    let mut d = Packet::End { frame_count: 2 }.to_bytes().unwrap();
    d.push(0);
    assert!(decode_packet(&d).is_err());
}

#[test]
fn random_bytes_never_panic() {
    let mut rng = SplitMix::new(5);
    for _ in 0..400 {
        let len = (rng.next_u64() % 300) as usize;
        let mut bytes: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
        if rng.next_u64().is_multiple_of(2) {
            let mut s = signature().to_vec();
            s.append(&mut bytes);
            bytes = s;
        }
        let _ = read_all(&bytes, 1 + (rng.next_u64() % 20) as usize);
        let _ = decode_packet(&bytes);
    }
}

#[test]
fn stream_decoder_end_to_end_and_model_refusal() {
    let model = Model::candide3();
    let packets = sample_packets(&model);
    let bytes = write_all(&packets);
    let mut dec = StreamDecoder::new(&model);
    let mut events = Vec::new();
    for c in bytes.chunks(11) {
        events.extend(dec.feed(c).unwrap());
    }
    events.extend(dec.finish().unwrap());
    assert!(matches!(events.first(), Some(StreamEvent::Header(_))));
    assert!(events
        .iter()
        .any(|e| matches!(e, StreamEvent::Texture { frame, .. } if frame.width() == 176 && frame.u.height == 72)));
    assert!(events.iter().any(|e| matches!(e,
        StreamEvent::Refinement { frame_index: 0, patch }
            if (patch.x, patch.y, patch.size()) == (40, 30, (64, 80))
                && patch.planes[0].data.iter().all(|&d| d == 4))));
    let frames: Vec<u64> = events
        .iter()
        .filter_map(|e| match e {
            StreamEvent::Parameters(DecoderEvent::Frame { index, .. }) => Some(*index),
            _ => None,
        })
        .collect();
    assert_eq!(frames, (0..60).collect::<Vec<u64>>());
    assert!(!events.iter().any(|e| matches!(e, StreamEvent::Damaged(_))));
    assert_eq!(
        events
            .iter()
            .filter(|e| matches!(e, StreamEvent::Other(_)))
            .count(),
        3
    );

    // Another model: refused with the clear error, at the header.
    let mut other = header(&model);
    other.model_fingerprint = 0x1234;
    let mut w = StreamWriter::new();
    let bytes = w.write(&Packet::Header(Box::new(other))).unwrap();
    let mut dec = StreamDecoder::new(&model);
    let err = dec.feed(&bytes).unwrap_err();
    assert!(matches!(
        err,
        ProtocolError::ModelMismatch { stream: 0x1234, .. }
    ));
}

#[test]
fn damaged_length_does_not_stall_a_live_stream() {
    // A Parameters packet whose length byte was hit claims 16 KB; the stream goes on
    // with small packets and is never finished (a live pipe): the reader must not wait
    // for the 16 KB.
    let model = Model::candide3();
    let packets = sample_packets(&model);
    let small: Vec<&Packet> = packets
        .iter()
        .filter(|p| matches!(p, Packet::Parameters(_) | Packet::Refresh(_)))
        .collect();
    assert!(small.len() >= 4);
    let mut bytes = signature().to_vec();
    let mut first = small[0].to_bytes().unwrap();
    // type, then a 2-byte length of 16000 in place of the 1-byte one.
    first.splice(1..2, [0x80 | (16000 & 0x7f) as u8, (16000 >> 7) as u8]);
    bytes.extend_from_slice(&first);
    for p in &small[1..] {
        bytes.extend_from_slice(&p.to_bytes().unwrap());
    }
    let mut r = StreamReader::new();
    let mut got = Vec::new();
    let mut errors = 0;
    for c in bytes.chunks(9) {
        r.feed(c);
        for x in r.drain() {
            match x {
                Ok(p) => got.push(p),
                Err(_) => errors += 1,
            }
        }
    }
    // Without finish(): all packets but the damaged one and possibly the last (which
    // the look-ahead needs a successor to trust) came out.
    assert_eq!(errors, 1);
    assert!(
        got.len() >= small.len() - 2,
        "{} of {}",
        got.len(),
        small.len() - 1
    );
    for (g, p) in got.iter().zip(&small[1..]) {
        assert_eq!(g, *p);
    }
}

/// A Tracking packet (SPEC §4.7) with a state other than 0 or 1 is damage, not a state.
#[test]
fn a_tracking_state_other_than_0_or_1_is_invalid() {
    let mut bytes = Packet::Tracking {
        frame_index: 7,
        lost: true,
    }
    .to_bytes()
    .unwrap();
    // type, length 2, frame 7, state 1, CRC-16: set the state to 2 and fix the check.
    assert_eq!(&bytes[..4], &[kind::TRACKING, 2, 7, 1]);
    bytes[3] = 2;
    let crc = facecodec_protocol::crc16(&bytes[..4]);
    bytes[4..6].copy_from_slice(&crc.to_le_bytes());
    assert!(decode_packet(&bytes).is_err());
}

/// The restart flag (version 1.3) is a trailing byte, absent when clear: a 1.2
/// UseReference is byte for byte what it was, and a 1.2 decoder (which reads two fields)
/// ignores the flag.
#[test]
fn a_restart_is_a_trailing_flag_byte() {
    let plain = Packet::UseReference {
        frame_index: 7,
        reference: 0,
        restart: false,
    }
    .to_bytes()
    .unwrap();
    assert_eq!(&plain[..4], &[kind::USE_REFERENCE, 2, 7, 0]);
    let restart = Packet::UseReference {
        frame_index: 7,
        reference: 0,
        restart: true,
    };
    let bytes = restart.to_bytes().unwrap();
    assert_eq!(&bytes[..5], &[kind::USE_REFERENCE, 3, 7, 0, 1]);
    assert_eq!(decode_packet(&bytes).unwrap(), restart);
    // A restart names reference 0: one naming 1 is damage.
    let mut bad = bytes.clone();
    bad[3] = 1;
    let crc = facecodec_protocol::crc16(&bad[..5]);
    bad[5..7].copy_from_slice(&crc.to_le_bytes());
    assert!(decode_packet(&bad).is_err());
}

/// A UseReference packet (SPEC §4.8) naming a reference other than 0 or 1 is damage.
#[test]
fn a_reference_other_than_0_or_1_is_invalid() {
    let mut bytes = Packet::UseReference {
        frame_index: 7,
        reference: 1,
        restart: false,
    }
    .to_bytes()
    .unwrap();
    assert_eq!(&bytes[..4], &[kind::USE_REFERENCE, 2, 7, 1]);
    bytes[3] = 2;
    let crc = facecodec_protocol::crc16(&bytes[..4]);
    bytes[4..6].copy_from_slice(&crc.to_le_bytes());
    assert!(decode_packet(&bytes).is_err());
}

/// A MouthInterior packet (SPEC §4.9, version 1.4): the frame index and the colour, a
/// short check; a shorter payload is damage, trailing bytes a later minor version's.
#[test]
fn a_mouth_interior_is_a_frame_index_and_three_bytes() {
    let packet = Packet::MouthInterior {
        frame_index: 300,
        colour: [97, 112, 163],
    };
    let bytes = packet.to_bytes().unwrap();
    assert_eq!(
        &bytes[..7],
        &[kind::MOUTH_INTERIOR, 5, 0xAC, 0x02, 97, 112, 163]
    );
    assert_eq!(bytes.len(), 9, "CRC-16: bit 6 of the type");
    assert_eq!(decode_packet(&bytes).unwrap(), packet);
    let mut short = vec![kind::MOUTH_INTERIOR, 4, 0xAC, 0x02, 97, 112];
    let crc = facecodec_protocol::crc16(&short);
    short.extend(crc.to_le_bytes());
    assert!(decode_packet(&short).is_err());
    let mut longer = vec![kind::MOUTH_INTERIOR, 6, 0xAC, 0x02, 97, 112, 163, 9];
    let crc = facecodec_protocol::crc16(&longer);
    longer.extend(crc.to_le_bytes());
    assert_eq!(decode_packet(&longer).unwrap(), packet);
}

/// An intact packet (its check matches) whose payload does not parse is one damaged
/// packet: the reader passes over exactly its bytes and reads the next packets as they
/// are, at any chunking. (Searching byte by byte from inside it, a live reader met false
/// length claims and looked for two valid packets in a row; with another malformed one
/// two packets on, it skipped the good packet between them too: a MouthInterior with a
/// malformed frame index once cost the Parameters packet after it.)
#[test]
fn a_malformed_payload_costs_only_its_own_packet() {
    // A MouthInterior whose frame index is a malformed varint (a continuation byte,
    // then a zero byte), with a valid check.
    let bad = Packet::Unknown {
        kind: kind::MOUTH_INTERIOR,
        payload: vec![0xAC, 0x00],
    }
    .to_bytes()
    .unwrap();
    assert!(decode_packet(&bad).is_err());
    only_the_damaged_bytes_are_lost(&bad);
}

/// The same with damage the check catches: every single bit of a packet flipped in turn
/// (a false length inside the damage waits for bytes; the look-ahead's chain of two
/// packets then shows it false, and the good packet before the chain is read too).
#[test]
fn a_good_packet_between_two_damaged_ones_is_kept() {
    let packet = Packet::MouthInterior {
        frame_index: 300,
        colour: [97, 112, 163],
    }
    .to_bytes()
    .unwrap();
    for bit in 0..packet.len() * 8 {
        let mut bad = packet.clone();
        bad[bit / 8] ^= 1 << (bit % 8);
        if decode_packet(&bad).is_ok() {
            continue;
        }
        only_the_damaged_bytes_are_lost(&bad);
    }
}

/// good 0, `bad`, good 1, `bad`, good 2, good 3 at several chunkings: the four good
/// packets come through, and each damaged place is one report of exactly its bytes.
fn only_the_damaged_bytes_are_lost(bad: &[u8]) {
    let good: Vec<Packet> = (0..4)
        .map(|k| Packet::Tracking {
            frame_index: 100 + k,
            lost: k % 2 == 1,
        })
        .collect();
    // good 0, bad, good 1, bad, good 2, good 3.
    let mut bytes = write_all(&good[..1]);
    let mut bad_at = Vec::new();
    for (k, p) in good.iter().enumerate().skip(1) {
        if k < 3 {
            bad_at.push(bytes.len() as u64);
            bytes.extend(bad);
        }
        bytes.extend(p.to_bytes().unwrap());
    }
    for chunk in [1, 3, 7, 64, bytes.len()] {
        let out = read_all(&bytes, chunk);
        let packets: Vec<&Packet> = out.iter().filter_map(|r| r.as_ref().ok()).collect();
        assert_eq!(packets, good.iter().collect::<Vec<_>>(), "chunk {chunk}");
        let skips: Vec<(u64, u64)> = out
            .iter()
            .filter_map(|r| match r {
                Err(ProtocolError::Corrupt {
                    offset, skipped, ..
                }) => Some((*offset, *skipped)),
                Err(e) => panic!("chunk {chunk}: {e:?}"),
                Ok(_) => None,
            })
            .collect();
        let expected: Vec<(u64, u64)> = bad_at.iter().map(|&at| (at, bad.len() as u64)).collect();
        assert_eq!(skips, expected, "chunk {chunk}");
    }
}

/// The adaptive predictor (α = 9, SPEC §4.1) is version 1.7's: a Header that says 1.6
/// with it is invalid, and so is any α above 9.
#[test]
fn the_adaptive_predictor_needs_version_1_7() {
    let model = Model::candide3();
    let h = header(&model);
    assert_eq!(h.quant.predictor_alpha8, ADAPTIVE_PREDICTOR);
    let bytes = Packet::Header(Box::new(h.clone())).to_bytes().unwrap();
    assert!(decode_packet(&bytes).is_ok());
    // type, 2-byte length, major, minor, ..., CRC-32 at the end.
    let relabel = |bytes: &[u8], at: usize, value: u8| {
        let mut b = bytes.to_vec();
        b[at] = value;
        let end = b.len() - 4;
        let crc = facecodec_protocol::crc32(&b[..end]).to_le_bytes();
        b[end..].copy_from_slice(&crc);
        b
    };
    assert_eq!(bytes[4], 7);
    assert!(
        decode_packet(&relabel(&bytes, 4, 6)).is_err(),
        "1.6 with α 9"
    );
    let alpha_at = bytes.len() - 4 - 1 - 4 * h.parameter_count() - 1;
    assert_eq!(bytes[alpha_at], ADAPTIVE_PREDICTOR);
    assert!(
        decode_packet(&relabel(&bytes, alpha_at, 10)).is_err(),
        "α 10"
    );
    let fixed = relabel(&bytes, alpha_at, 4);
    let Packet::Header(back) = decode_packet(&relabel(&fixed, 4, 6)).unwrap() else {
        panic!("not a header");
    };
    assert!(!back.adapts_prediction());
}
