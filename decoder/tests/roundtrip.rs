//! Round trip through the library API, no binary: the committed clip → Encoder →
//! packets → Decoder → frames.

mod common;

use candide::quality::{psnr, psnr_masked};
use candide::Model;
use common::*;
use facecodec_encoder::calibration::{Calibration, MeshCalibrator, ReinitOptions};
use facecodec_encoder::{
    Encoder, EncoderConfig, EncoderOutput, Notice as EncoderNotice, PacketKind,
};
use facecodec_quality::QualityMeter;

#[test]
fn decoder_shows_exactly_what_the_encoder_predicted() {
    let encoded = encode_clip(1000.0);
    let decoded = decode_bytes(&encoded.bytes, 4096);
    assert!(decoded.fatal.is_none(), "{:?}", decoded.fatal);
    // Nothing to say but the texture patches' new references.
    assert!(patches_only(&decoded.notices), "{:?}", decoded.notices);
    assert_eq!(decoded.notices.len() as u64, encoded.stats.patches);
    assert_eq!(decoded.frames.len(), 30);
    assert_eq!(encoded.stats.frames, 30);
    // The closed loop: every decoded vector is bit-identical to the encoder's own
    // reconstruction of it.
    assert_eq!(encoded.reconstructed.len(), 30);
    for ((n, r), (k, v)) in encoded
        .reconstructed
        .iter()
        .zip(decoded.indices.iter().zip(&decoded.values))
    {
        assert_eq!(n, k);
        assert_eq!(r, v, "frame {n}");
    }
    // Stats add up: the stream is header + texture + parameter packets + texture
    // updates.
    let s = &encoded.stats;
    assert_eq!(s.total_bytes as usize, encoded.bytes.len());
    assert_eq!(
        s.header_bytes * 8 + s.texture_bytes * 8 + s.parameter_bits + s.patch_bytes * 8,
        s.total_bytes * 8
    );
    assert!(
        s.texture_bytes > 1000 && s.texture_bytes < 4000,
        "{}",
        s.texture_bytes
    );
    // 2-s window cap (1.1 × target × 2 s).
    assert!(s.max_window_bits as f64 <= 2200.0, "{}", s.max_window_bits);
    // The clip is 1 s: its one 10-s window holds every byte after the start-up texture.
    assert_eq!(
        s.max_window_10s_bits,
        (s.total_bytes - s.header_bytes - s.texture_bytes) * 8
    );
    assert_eq!(s.window_10s_limit_bits, 1.1 * 1000.0 * 10.0);
}

#[test]
fn decoded_frames_follow_the_face_better_than_the_reference_frame() {
    let original = clip_frames();
    let encoded = encode_clip(1000.0);
    let decoded = decode_bytes(&encoded.bytes, 1 << 16);
    assert_eq!(decoded.frames.len(), original.len());
    // Frame 0 is the reference texture (JPEG q30): close to the original everywhere.
    let p0 = psnr(&decoded.frames[0].y.data, &original[0].y.data);
    assert!(p0 > 28.0, "frame 0 PSNR {p0:.2}");
    let format = facecodec_video::read_all(fixture(CLIP)).unwrap().0;
    assert_eq!(format.pixel_aspect, (128, 117));
    let mut meter = QualityMeter::new(&format).unwrap();
    let mut hold = QualityMeter::new(&format).unwrap();
    for (k, (d, o)) in decoded.frames.iter().zip(&original).enumerate() {
        meter.add(k as u64, d, o).unwrap();
        hold.add(k as u64, &decoded.frames[0], o).unwrap();
    }
    let (q, h) = (meter.summary(), hold.summary());
    let (qf, hf) = (q.face_psnr_db.unwrap(), h.face_psnr_db.unwrap());
    eprintln!(
        "face {qf:.2} dB (holding frame 0: {hf:.2}), frame {:.2} dB ({:.2})",
        q.frame_psnr_db, h.frame_psnr_db
    );
    // Every frame counts, frame 0 included (DEVELOPERS.md: the face PSNR rule).
    assert_eq!(q.psnr_frames, 30);
    assert!(
        qf > hf + 0.5,
        "animating the model must beat a still picture in the face"
    );
    // Sanity of the masked figure itself: identical frames give the 99 dB cap.
    let m = vec![255u8; original[1].y.data.len()];
    assert_eq!(
        psnr_masked(&original[1].y.data, &original[1].y.data, &m),
        99.0
    );
    let _ = Model::candide3();
}

/// Encodes the clip with a re-fit requested before frame 15 (what tracking loss
/// triggers): the encoder's state machine decides whether frame 15 becomes a new
/// reference texture (`options`), and the decoder follows.
fn encode_with_recalibration(options: ReinitOptions) -> (Encoded, Vec<EncoderNotice>) {
    encode_with_recalibration_at(options, 1000.0)
}

fn encode_with_recalibration_at(
    options: ReinitOptions,
    bitrate_bps: f64,
) -> (Encoded, Vec<EncoderNotice>) {
    let model = Model::candide3();
    let frames = clip_frames();
    let cal = Calibration::read(&fixture(CLIP_CALIBRATION), &model).unwrap();
    let format = facecodec_video::read_all(fixture(CLIP)).unwrap().0;
    let mut config = EncoderConfig::new(format);
    config.calibration = Some(cal);
    config.frame_count = Some(30);
    config.bitrate_bps = bitrate_bps;
    config.reinit = ReinitOptions {
        min_gap_frames: 1,
        ..options
    };
    let calibrator = MeshCalibrator::for_video(model.clone(), &format).unwrap();
    let mut encoder = Encoder::with_calibrator(model, config, Box::new(calibrator)).unwrap();
    encoder.keep_reconstructed(true);
    let mut packets = Vec::new();
    let mut notices = Vec::new();
    let mut take = |encoder: &mut Encoder| {
        while let Some(o) = encoder.receive() {
            match o {
                EncoderOutput::Packet(p) => packets.push(p),
                EncoderOutput::Notice(n) => notices.push(n),
                EncoderOutput::Report(_) => {}
            }
        }
    };
    for (k, f) in frames.iter().enumerate() {
        if k == 15 {
            encoder.request_recalibration();
        }
        encoder.send_frame(f.clone()).unwrap();
        take(&mut encoder);
    }
    let stats = encoder.flush().unwrap();
    take(&mut encoder);
    let mut bytes = facecodec_protocol::signature().to_vec();
    for p in &packets {
        bytes.extend(&p.data);
    }
    let reconstructed = encoder.take_reconstructed();
    let reference_pictures = encoder.take_reference_pictures();
    (
        Encoded {
            bytes,
            stats,
            reconstructed,
            reference_pictures,
            packets,
        },
        notices,
    )
}

/// Options that make any pose change need a new texture, sent whether or not SPEC §6.1
/// counts it apart (a requested re-fit is no recovery: the texture counts in the 10-s
/// windows).
fn always_texture() -> ReinitOptions {
    ReinitOptions {
        max_rotation_deg: 0.0,
        max_shift: 0.0,
        max_scale_change: 0.0,
        texture_only_for_recovery: false,
        ..ReinitOptions::default()
    }
}

/// Frame 15 becomes the new reference with its own fit (the options make any pose
/// change need a new texture); the decoder switches texture there, at the frame's
/// decoded state.
#[test]
fn recalibration_switches_texture_and_geometry() {
    use facecodec_decoder::Notice;
    let frames = clip_frames();
    let (encoded, notices) = encode_with_recalibration(always_texture());
    let stats = &encoded.stats;
    assert!(
        notices.contains(&EncoderNotice::Recalibrated {
            frame: 15,
            new_texture: true
        }),
        "{notices:?}"
    );
    assert_eq!(stats.recalibrations, 1);
    assert_eq!(stats.recalibration_textures, 1);
    // Requested, not after a loss of over 1 s: not a recovery texture, so it counts in
    // the 10-s window of all bytes after the start-up texture.
    assert_eq!(stats.recovery_texture_bytes, 0);
    assert!(stats.max_window_10s_bits >= stats.recalibration_texture_bytes * 8);
    assert!(
        stats.recalibration_texture_bytes > 1000 && stats.texture_bytes > 1000,
        "two textures: {stats:?}"
    );
    assert_eq!(
        (stats.header_bytes
            + stats.texture_bytes
            + stats.recalibration_texture_bytes
            + stats.patch_bytes)
            * 8
            + stats.parameter_bits,
        encoded.bytes.len() as u64 * 8
    );
    let d = decode_bytes(&encoded.bytes, 1000);
    assert!(d.fatal.is_none(), "{:?}", d.fatal);
    assert_eq!(d.frames.len(), 30);
    // No Recalibration packet: the texture is taken at frame 15's decoded state (a
    // Refresh), SPEC §4.2 codec 2.
    assert!(
        d.notices.contains(&Notice::NewReference { frame: 15 }),
        "{:?}",
        d.notices
    );
    assert!(!encoded
        .packets
        .iter()
        .any(|p| p.kind == PacketKind::Recalibration));
    assert!(encoded
        .packets
        .iter()
        .any(|p| p.kind == PacketKind::Refresh));
    assert_eq!(encoded.reconstructed.len(), 30);
    for ((n, r), v) in encoded.reconstructed.iter().zip(&d.values) {
        assert_eq!(r, v, "frame {n}");
    }
    // The new texture comes with its face's refinement (SPEC §4.2.2), which waits
    // with it for frame 15: from there on, until a patch, the decoder draws from the
    // texture the encoder keeps (JPEG and refinement), at frame 15's decoded state.
    let refinements: Vec<u64> = encoded
        .packets
        .iter()
        .filter_map(|p| match &p.packet {
            facecodec_protocol::Packet::ReferenceTexture(t)
                if t.codec == facecodec_protocol::texture_codec::RESIDUAL_REFINEMENT =>
            {
                Some(t.frame_index)
            }
            _ => None,
        })
        .collect();
    assert_eq!(refinements, [0, 15]);
    let (_, texture) = encoded
        .reference_pictures
        .iter()
        .find(|(k, _)| *k == 15)
        .expect("frame 15's texture");
    let header = match &encoded.packets[0].packet {
        facecodec_protocol::Packet::Header(h) => (**h).clone(),
        other => panic!("{other:?}"),
    };
    let mut mirror =
        facecodec_synthesis::Synthesizer::new(candide::Model::candide3(), &header).unwrap();
    let state = mirror.drawn_state(&d.values[15]);
    mirror.set_reference(texture.clone(), &state).unwrap();
    let next_patch = encoded
        .reference_pictures
        .iter()
        .map(|(k, _)| *k as usize)
        .find(|&k| k > 15)
        .unwrap_or(30);
    for f in 15..next_patch {
        assert!(
            d.frames[f] == mirror.render(&d.values[f]).unwrap(),
            "frame {f}: not drawn from the encoder's texture"
        );
    }
    // Frame 15 is the new texture drawn at (about) its own calibration.
    let p15 = psnr(&d.frames[15].y.data, &frames[15].y.data);
    let p14 = psnr(&d.frames[14].y.data, &frames[15].y.data);
    assert!(
        p15 > 28.0 && p15 > p14 + 2.0,
        "frame 15: {p15:.2} dB (frame 14: {p14:.2})"
    );
}

/// A new reference at 300 bit/s costs its texture (counted apart when it is a recovery
/// texture; here a requested one) and one Refresh of its frame: well under a second of
/// the budget, where the Recalibration packet it replaces (raw binary32 state and shape)
/// was over 3 s of it and broke the 2-s window of parameter packets.
#[test]
fn a_new_reference_at_300_bits_costs_a_refresh_and_keeps_the_window() {
    use facecodec_protocol::{Packet, Recalibration};
    let (encoded, notices) = encode_with_recalibration_at(always_texture(), 300.0);
    assert!(
        notices.contains(&EncoderNotice::Recalibrated {
            frame: 15,
            new_texture: true
        }),
        "{notices:?}"
    );
    let stats = &encoded.stats;
    assert_eq!(stats.window_violations, 0, "{stats:?}");
    let refresh = encoded
        .packets
        .iter()
        .find(|p| p.kind == PacketKind::Refresh && p.frame == 15)
        .expect("the new reference's frame is a Refresh");
    let bits = refresh.data.len() as f64 * 8.0;
    let Packet::Refresh(r) = &refresh.packet else {
        panic!("not a Refresh");
    };
    let raw = Packet::Recalibration(Recalibration {
        frame_index: 15,
        texture_follows: true,
        model_scale: 100.0,
        shape: vec![0.0; 14],
        state: vec![0.0; r.levels.len()],
    })
    .to_bytes()
    .unwrap()
    .len() as f64
        * 8.0;
    // Two thirds of a second at most (measured: 168 bits, 0.56 s); the Recalibration
    // packet alone is over 3 s.
    assert!(bits <= 200.0, "{bits} bits for the new reference");
    assert!(raw > 3.0 * 300.0, "a Recalibration: {raw} bits");
    eprintln!("new reference: {bits} bits; a Recalibration: {raw} bits");
    let d = decode_bytes(&encoded.bytes, 1000);
    assert_eq!(d.frames.len(), 30);
    assert!(d
        .notices
        .contains(&facecodec_decoder::Notice::NewReference { frame: 15 }));
}

/// A re-fit close to the reference pose keeps the reference texture and the stream's
/// shape and scale: nothing but the frames' parameters is sent for it (no Recalibration
/// packet), and the decoder renders the same as the encoder.
#[test]
fn recalibration_near_the_reference_pose_keeps_the_texture() {
    use facecodec_decoder::Notice;
    let keep_texture = ReinitOptions {
        max_rotation_deg: 90.0,
        max_shift: 10.0,
        max_scale_change: 1.0,
        ..ReinitOptions::default()
    };
    let (encoded, notices) = encode_with_recalibration(keep_texture);
    assert!(
        notices.contains(&EncoderNotice::Recalibrated {
            frame: 15,
            new_texture: false
        }),
        "{notices:?}"
    );
    let stats = &encoded.stats;
    assert_eq!(stats.recalibrations, 1);
    assert_eq!(stats.recalibration_textures, 0);
    assert_eq!(stats.recalibration_texture_bytes, 0);
    let textures = encoded
        .packets
        .iter()
        .filter(|p| {
            matches!(&p.packet, facecodec_protocol::Packet::ReferenceTexture(t)
                if t.codec == facecodec_protocol::texture_codec::JPEG_PLANES
                    || t.codec == facecodec_protocol::texture_codec::JPEG_PLANES_AT_FRAME)
        })
        .count();
    assert_eq!(textures, 1, "the start-up texture only (and patches)");
    assert!(
        !encoded
            .packets
            .iter()
            .any(|p| p.kind == PacketKind::Recalibration),
        "a re-fit that keeps the texture costs no Recalibration packet"
    );
    let d = decode_bytes(&encoded.bytes, 1000);
    assert!(d.fatal.is_none(), "{:?}", d.fatal);
    assert_eq!(d.frames.len(), 30);
    assert!(!d
        .notices
        .iter()
        .any(|n| matches!(n, Notice::Recalibrated { .. })));
    for ((n, r), v) in encoded.reconstructed.iter().zip(&d.values) {
        assert_eq!(r, v, "frame {n}");
    }
}

/// The datagram path: the committed clip's packets, as the encoder gave them, fed one by
/// one to a packet-mode decoder with some parameter packets dropped (as a lossy
/// transport would): every frame still comes out, in order; the frames of the lost
/// packets are concealed and reported; what came through is what the encoder sent.
#[test]
fn packets_one_by_one_with_some_lost() {
    use facecodec_decoder::Notice;
    // 2000 bit/s: a packet every 1/4 s, so there are packets to lose.
    let encoded = encode_clip(2000.0);
    let full = decode_packets(encoded.packets.iter().map(|p| p.data.as_slice()));
    assert!(full.fatal.is_none(), "{:?}", full.fatal);
    assert!(patches_only(&full.notices), "{:?}", full.notices);
    assert_eq!(full.values, decode_bytes(&encoded.bytes, 4096).values);
    // The end of input after a batch of packets not yet decoded ends after them.
    let batch = decode_packets_then_a_batch(encoded.packets.iter().map(|p| p.data.as_slice()), 3);
    assert!(patches_only(&batch.notices), "{:?}", batch.notices);
    assert_eq!(batch.values, full.values);
    // Every packet that may travel as a datagram fits the maximum packet size; the
    // ones that must arrive (header, texture) say so.
    for p in &encoded.packets {
        if p.reliable {
            assert!(p.kind.must_arrive() || p.data.len() > encoded.stats.max_packet_bytes as usize);
        } else {
            assert!(
                p.data.len() <= encoded.stats.max_packet_bytes as usize,
                "{p:?}"
            );
        }
    }
    assert!(encoded
        .packets
        .iter()
        .any(|p| p.kind == PacketKind::ReferenceTexture && p.reliable));
    let droppable: Vec<usize> = encoded
        .packets
        .iter()
        .enumerate()
        .filter(|(_, p)| p.kind == PacketKind::Parameters)
        .map(|(k, _)| k)
        .collect();
    assert!(droppable.len() >= 3, "{droppable:?}");
    // Drop every other parameter packet from the second on.
    let lost: Vec<usize> = droppable.iter().copied().skip(1).step_by(2).collect();
    let kept = encoded
        .packets
        .iter()
        .enumerate()
        .filter(|(k, _)| !lost.contains(k))
        .map(|(_, p)| p.data.as_slice());
    let d = decode_packets(kept);
    assert!(d.fatal.is_none(), "{:?}", d.fatal);
    assert_eq!(d.indices, (0..30).collect::<Vec<u64>>());
    let concealed: u64 = d
        .notices
        .iter()
        .map(|n| match n {
            Notice::Concealed { count, .. } => *count,
            _ => 0,
        })
        .sum();
    assert!(concealed > 0, "losses are reported: {:?}", d.notices);
    // A corrupt datagram is damage, never a panic or a fatal error.
    let mut packets: Vec<Vec<u8>> = encoded.packets.iter().map(|p| p.data.clone()).collect();
    let last = packets.len() - 2;
    packets[last][3] ^= 0x40;
    packets.insert(3, vec![0x45, 0xff, 0xff]);
    let d = decode_packets(packets.iter().map(Vec::as_slice));
    assert!(d.fatal.is_none(), "{:?}", d.fatal);
    assert_eq!(d.frames.len(), 30);
    assert!(d.notices.iter().any(|n| matches!(n, Notice::Damaged(_))));
}

/// The encoded stream with `extra` packets right after its first packet of `kind`.
fn inserted_after(
    encoded: &Encoded,
    kind: PacketKind,
    extra: &[facecodec_protocol::Packet],
) -> Vec<u8> {
    let mut bytes = facecodec_protocol::signature().to_vec();
    let mut inserted = false;
    for p in &encoded.packets {
        bytes.extend(&p.data);
        if !inserted && p.kind == kind {
            for e in extra {
                bytes.extend(e.to_bytes().unwrap());
            }
            inserted = true;
        }
    }
    assert!(inserted, "no {kind:?} packet");
    bytes
}

/// A texture packet of a codec this decoder does not know (a later minor version)
/// is skipped with a notice: the frames are exactly those of the stream without it
/// (the old reference stays warped), as SPEC §2 promises.
#[test]
fn a_texture_of_an_unknown_codec_is_skipped_and_the_warp_goes_on() {
    use facecodec_protocol::{Packet, ReferenceTexture};
    let encoded = encode_clip(1000.0);
    let texture = Packet::ReferenceTexture(ReferenceTexture {
        codec: 77,
        frame_index: 1,
        data: vec![1, 2, 3, 4, 5],
    });
    let with = inserted_after(&encoded, PacketKind::Parameters, &[texture]);
    let plain = decode_bytes(&encoded.bytes, 1000);
    let d = decode_bytes(&with, 1000);
    assert_eq!(d.frames.len(), plain.frames.len());
    assert!(d.frames == plain.frames, "the warp changed");
    assert!(
        d.notices
            .iter()
            .any(|n| matches!(n, facecodec_decoder::Notice::Damaged(m) if m.contains("unknown texture codec 77"))),
        "{:?}",
        d.notices
    );
}

/// Tracking packets (SPEC §4.7) say which frames show a held face: the decoder tells
/// when the face was lost and found, and counts the frames between.
#[test]
fn tracking_packets_mark_the_frames_of_a_lost_face() {
    use facecodec_decoder::{Decoder, Notice, Output};
    use facecodec_protocol::Packet;
    let encoded = encode_clip(1000.0);
    let signals =
        [(10, true), (20, false)].map(|(frame_index, lost)| Packet::Tracking { frame_index, lost });
    let bytes = inserted_after(&encoded, PacketKind::ReferenceTexture, &signals);
    let mut decoder = Decoder::new(candide::Model::candide3());
    decoder.send_bytes(&bytes);
    decoder.end_of_input();
    let mut notices = Vec::new();
    let mut frames = 0;
    while let Some(out) = decoder.receive().unwrap() {
        match out {
            Output::Notice(n) => notices.push(n),
            Output::Frame(_) => frames += 1,
            _ => {}
        }
    }
    let summary = decoder.outcome().unwrap();
    assert_eq!(frames, 30);
    assert!(
        notices.contains(&Notice::FaceLost { frame: 10 }),
        "{notices:?}"
    );
    assert!(
        notices.contains(&Notice::FaceFound { frame: 20 }),
        "{notices:?}"
    );
    assert_eq!(summary.face_lost_frames, 10);
    assert!(!summary.damaged(), "{summary:?}");
}

/// Whether the decoder said nothing but that texture patches became references.
fn patches_only(notices: &[facecodec_decoder::Notice]) -> bool {
    notices
        .iter()
        .all(|n| matches!(n, facecodec_decoder::Notice::Patched { .. }))
}

/// A new texture (codec 2) whose frame the decoder concealed (the Refresh it comes with
/// was lost) is skipped (SPEC §4.2), and with it every patch until a whole texture is
/// bound: the decoder's reference 0 is not the encoder's, and a patch drawn on the
/// encoder's would be added to another picture (SPEC §4.8).
#[test]
fn a_new_texture_on_a_concealed_frame_is_skipped_with_the_patches_after_it() {
    use facecodec_decoder::Notice;
    let (encoded, _) = encode_with_recalibration(always_texture());
    let refresh = encoded
        .packets
        .iter()
        .position(|p| p.kind == PacketKind::Refresh && p.frame == 15)
        .expect("frame 15's Refresh");
    let mut bytes = facecodec_protocol::signature().to_vec();
    for (i, p) in encoded.packets.iter().enumerate() {
        if i != refresh {
            bytes.extend(&p.data);
        }
    }
    let d = decode_bytes(&bytes, 1000);
    assert!(d.fatal.is_none(), "{:?}", d.fatal);
    assert_eq!(d.frames.len(), 30);
    assert!(
        d.notices.contains(&Notice::ReferenceSkipped { frame: 15 }),
        "{:?}",
        d.notices
    );
    assert!(!d.notices.contains(&Notice::NewReference { frame: 15 }));
    assert!(
        !d.notices
            .iter()
            .any(|n| matches!(n, Notice::Patched { frame } if *frame >= 15)),
        "{:?}",
        d.notices
    );
    // Every frame from 15 on is drawn from the start-up texture it kept.
    let header = match &encoded.packets[0].packet {
        facecodec_protocol::Packet::Header(h) => (**h).clone(),
        other => panic!("{other:?}"),
    };
    let mut kept =
        facecodec_synthesis::Synthesizer::new(candide::Model::candide3(), &header).unwrap();
    let mut stream = facecodec_protocol::StreamDecoder::new(&candide::Model::candide3());
    for e in stream.feed(&encoded.bytes).unwrap() {
        match e {
            facecodec_protocol::StreamEvent::Texture {
                frame,
                at_frame: false,
                ..
            } => kept.set_texture(frame).unwrap(),
            facecodec_protocol::StreamEvent::Refinement {
                frame_index: 0,
                patch,
            } => kept.refine_texture(&patch).unwrap(),
            _ => {}
        }
    }
    for f in 15..30 {
        assert!(
            d.frames[f] == kept.render(&d.values[f]).unwrap(),
            "frame {f}: not drawn from the texture kept"
        );
    }
}
