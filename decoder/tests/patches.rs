//! Texture updates after the start-up texture (SPEC §4.2 codec 3, §4.8 UseReference):
//! the closed loop, the rate rule, and what an older decoder makes of them.

mod common;

use common::*;
use facecodec_decoder::Notice;
use facecodec_encoder::TextureUpdates;
use facecodec_protocol::{texture_codec, Packet};

/// The clip back and forth for 12 s: the face changes and comes back to its start-up
/// pose, so that patches and switches back to the start-up texture both happen.
fn long_encode(bitrate: f64) -> Encoded {
    encode_frames(&clip_back_and_forth(360), bitrate, |_| {})
}

/// The closed loop: every patched frame the decoder shows is, bit for bit, the picture
/// the encoder drew for it and keeps drawing from (the reference of the next frames);
/// and after a switch back to the start-up texture the decoder draws from that texture.
#[test]
fn the_decoder_shows_exactly_the_pictures_the_encoder_drew() {
    closed_loop(1000.0);
}

/// The same at 20 000 bit/s, where a patch can follow another before the frame of the
/// first has been decoded (packets of a quarter second): both wait, in order.
#[test]
fn patches_that_wait_for_their_frames_keep_the_loop_closed() {
    closed_loop(20_000.0);
}

fn closed_loop(bitrate: f64) {
    let encoded = long_encode(bitrate);
    let s = &encoded.stats;
    assert!(s.patches >= 2, "{} patches", s.patches);
    assert!(
        s.reference_switches >= 1,
        "{} switches",
        s.reference_switches
    );
    assert_eq!(encoded.reference_pictures.len() as u64, s.patches);
    let d = decode_bytes(&encoded.bytes, 4096);
    assert!(d.fatal.is_none(), "{:?}", d.fatal);
    assert_eq!(d.frames.len(), 360);
    assert!(
        !d.notices.iter().any(|n| matches!(n, Notice::Damaged(_))),
        "{:?}",
        d.notices
    );
    for ((n, r), (k, v)) in encoded
        .reconstructed
        .iter()
        .zip(d.indices.iter().zip(&d.values))
    {
        assert_eq!(n, k);
        assert_eq!(r, v, "frame {n}");
    }
    for (frame, picture) in &encoded.reference_pictures {
        let shown = &d.frames[*frame as usize];
        assert!(shown == picture, "frame {frame}: not the encoder's picture");
        assert!(d.notices.contains(&Notice::Patched { frame: *frame }));
    }
    // A switch to reference 0 draws the start-up texture again: the frame is what a
    // decoder that only ever had that texture draws.
    let back: Vec<u64> = encoded
        .packets
        .iter()
        .filter_map(|p| match p.packet {
            Packet::UseReference {
                frame_index,
                reference: 0,
                ..
            } => Some(frame_index),
            _ => None,
        })
        .collect();
    assert!(!back.is_empty(), "no switch back to the start-up texture");
    let (header, texture) = header_and_texture(&encoded.bytes);
    let mut plain =
        facecodec_synthesis::Synthesizer::new(candide::Model::candide3(), &header).unwrap();
    plain.set_texture(texture).unwrap();
    // Until a whole new texture replaces reference 0 (at high rates, at a re-fit), and
    // where no patch of the same frame is shown instead.
    let whole_texture_at = encoded
        .packets
        .iter()
        .skip(2)
        .find_map(|p| match &p.packet {
            Packet::ReferenceTexture(t)
                if t.codec == texture_codec::JPEG_PLANES
                    || t.codec == texture_codec::JPEG_PLANES_AT_FRAME =>
            {
                Some(t.frame_index)
            }
            _ => None,
        });
    let mut checked = 0;
    for f in back {
        let patched = encoded.reference_pictures.iter().any(|(k, _)| *k == f);
        if patched || whole_texture_at.is_some_and(|w| f >= w) {
            continue;
        }
        let expected = plain.render(&d.values[f as usize]).unwrap();
        assert!(d.frames[f as usize] == expected, "frame {f}");
        checked += 1;
    }
    assert!(checked > 0, "no switch back to check");
}

/// The rate rule (SPEC §6.1), measured on the packets themselves: parameter packets in
/// every 2-s window and every byte after the start-up texture in every 10-s window within
/// the target + 10 %, the start-up texture within its 3 KB, at 300, 1000 and 2000 bit/s.
#[test]
fn texture_updates_keep_the_rate_rule() {
    for bitrate in [300.0, 1000.0, 2000.0] {
        let encoded = long_encode(bitrate);
        let fps = 30.0;
        let slots = 360usize;
        let mut parameter_bits = vec![0u64; slots + 1];
        let mut all_bits = vec![0u64; slots + 1];
        // The start-up texture: the JPEG of the frame and its face's refinement (SPEC
        // §4.2.2), the packets right after the header.
        let start_up_packets = 1 + encoded.packets[1..]
            .iter()
            .take_while(|p| {
                matches!(&p.packet, Packet::ReferenceTexture(t)
                    if t.codec == texture_codec::JPEG_PLANES
                        || t.codec == texture_codec::RESIDUAL_REFINEMENT)
            })
            .count();
        assert_eq!(start_up_packets, 3);
        let start_up: usize = encoded.packets[1..start_up_packets]
            .iter()
            .map(|p| p.data.len())
            .sum();
        assert!(start_up <= 3072, "{start_up} bytes");
        assert_eq!(start_up as u64, encoded.stats.texture_bytes);
        assert!(encoded.stats.texture_refinement_bytes > 0);
        for p in &encoded.packets[start_up_packets..] {
            let slot = (p.frame as usize).min(slots);
            let bits = p.data.len() as u64 * 8;
            all_bits[slot] += bits;
            if p.kind.is_parameter_stream() {
                parameter_bits[slot] += bits;
            }
        }
        let largest = |bits: &[u64], window: usize| {
            (0..bits.len())
                .map(|s| bits[s..(s + window).min(bits.len())].iter().sum::<u64>())
                .max()
                .unwrap_or(0) as f64
        };
        let two = largest(&parameter_bits, (2.0 * fps) as usize);
        let ten = largest(&all_bits, (10.0 * fps) as usize);
        assert!(two <= 1.1 * bitrate * 2.0, "{bitrate}: 2-s window {two}");
        assert!(ten <= 1.1 * bitrate * 10.0, "{bitrate}: 10-s window {ten}");
        let s = &encoded.stats;
        assert_eq!(s.window_10s_violations, 0);
        assert_eq!(s.window_violations, 0);
        assert_eq!(s.max_window_10s_bits as f64, ten, "{bitrate}");
        // Below the parameters' floor nothing goes to patches; above it they do.
        if bitrate <= 300.0 {
            assert_eq!(s.patches, 0);
        } else {
            assert!(s.patches > 0, "{bitrate}: no patch");
        }
        eprintln!(
            "{bitrate} bit/s: 2-s window {two} bits, 10-s window {ten} bits, {} patches ({} bytes), {} switches",
            s.patches, s.patch_bytes, s.reference_switches
        );
    }
}

/// A 1.1 decoder knows neither codec 3 nor UseReference: it skips them (SPEC §2) and
/// draws every frame from the start-up texture, exactly as if they were not there.
/// Modelled by renaming them to a codec and a packet type this decoder does not know
/// (0x7E: the 0x4B this test once used became MouthInterior in 1.4).
#[test]
fn an_older_decoder_skips_patches_and_switches() {
    let encoded = long_encode(1000.0);
    let (mut renamed, mut without) = (
        facecodec_protocol::signature().to_vec(),
        facecodec_protocol::signature().to_vec(),
    );
    let mut skipped = 0;
    for p in &encoded.packets {
        let unknown = match &p.packet {
            Packet::ReferenceTexture(t) if t.codec == texture_codec::RESIDUAL_PATCH => {
                let mut t = t.clone();
                t.codec = 99;
                Some(Packet::ReferenceTexture(t))
            }
            Packet::UseReference { frame_index, .. } => Some(Packet::Unknown {
                kind: 0x7E,
                payload: vec![*frame_index as u8, 0],
            }),
            _ => None,
        };
        match unknown {
            Some(u) => {
                renamed.extend(u.to_bytes().unwrap());
                skipped += 1;
            }
            None => {
                renamed.extend(&p.data);
                without.extend(&p.data);
            }
        }
    }
    assert!(skipped >= 3, "{skipped} packets to skip");
    let old = decode_bytes(&renamed, 4096);
    let plain = decode_bytes(&without, 4096);
    let new = decode_bytes(&encoded.bytes, 4096);
    assert!(old.fatal.is_none(), "{:?}", old.fatal);
    // Skipped as unknown, not read as damage: the only notices are the unknown codec's.
    for notice in &old.notices {
        if let Notice::Damaged(what) = notice {
            assert!(what.contains("unknown texture codec 99"), "{what}");
        }
    }
    assert_eq!(old.frames.len(), 360);
    assert!(old.frames == plain.frames, "skipping changed the frames");
    assert!(old.frames != new.frames, "the patches changed nothing");
}

/// The stream's header and start-up texture.
fn header_and_texture(bytes: &[u8]) -> (facecodec_protocol::Header, candide::Frame) {
    let mut stream = facecodec_protocol::StreamDecoder::new(&candide::Model::candide3());
    let (mut header, mut texture) = (None, None);
    for e in stream.feed(bytes).unwrap() {
        match e {
            facecodec_protocol::StreamEvent::Header(h) => header = header.or(Some(*h)),
            facecodec_protocol::StreamEvent::Texture { frame, .. } => {
                texture = texture.or(Some(frame))
            }
            // The start-up texture's face refinement (SPEC §4.2.2), added to it.
            facecodec_protocol::StreamEvent::Refinement {
                frame_index: 0,
                patch,
            } => {
                if let Some(t) = texture.as_mut() {
                    patch.apply(t).unwrap();
                }
            }
            _ => {}
        }
    }
    (header.unwrap(), texture.unwrap())
}

/// With patches off the parameters get the whole rate and no texture follows the
/// start-up one (what `encode --texture-share 0` gives).
#[test]
fn patches_can_be_turned_off() {
    let encoded = encode_frames(&clip_back_and_forth(120), 1000.0, |c| {
        c.texture_updates = TextureUpdates::off()
    });
    assert_eq!(encoded.stats.patches, 0);
    assert_eq!(
        encoded
            .packets
            .iter()
            .filter(|p| matches!(&p.packet, Packet::ReferenceTexture(t)
                if t.codec == texture_codec::RESIDUAL_PATCH || t.frame_index > 0))
            .count(),
        0
    );
    // The start-up texture and its face's refinement, nothing else.
    let start_up: Vec<u8> = encoded
        .packets
        .iter()
        .filter_map(|p| match &p.packet {
            Packet::ReferenceTexture(t) => Some(t.codec),
            _ => None,
        })
        .collect();
    assert_eq!(
        start_up,
        [
            texture_codec::JPEG_PLANES,
            texture_codec::RESIDUAL_REFINEMENT
        ]
    );
}

/// A receiver that lost a patched frame's parameters cannot add that patch as the
/// encoder did (SPEC §4.8): it skips it and every patch after, drawing from reference 0,
/// until the restart the encoder sends with the Refresh the loss report asks for; from
/// there on it shows exactly the loss-free frames.
#[test]
fn a_lost_patched_frame_puts_the_decoder_out_of_step_until_the_restart() {
    let frames = clip_back_and_forth(360);
    let first_patch = long_encode(1000.0)
        .reference_pictures
        .first()
        .map(|(k, _)| *k)
        .expect("a patch");
    // The loss report reaches the encoder 1.5 s after the lost packet.
    let restart_at = first_patch as usize + 45;
    let encoded = encode_frames_with(
        &frames,
        1000.0,
        |_| {},
        |e, n| {
            if n == restart_at {
                e.request_refresh();
            }
        },
    );
    assert!(encoded.stats.reference_restarts >= 1);
    assert!(encoded
        .reference_pictures
        .iter()
        .any(|(k, _)| *k == first_patch));
    // The Parameters packet that carries the patched frame is lost.
    let lost = encoded
        .packets
        .iter()
        .position(|p| p.kind == facecodec_encoder::PacketKind::Parameters && p.frame >= first_patch)
        .unwrap();
    let mut bytes = facecodec_protocol::signature().to_vec();
    for (i, p) in encoded.packets.iter().enumerate() {
        if i != lost {
            bytes.extend(&p.data);
        }
    }
    let d = decode_bytes(&bytes, 4096);
    let clean = decode_bytes(&encoded.bytes, 4096);
    assert!(d.fatal.is_none(), "{:?}", d.fatal);
    assert_eq!(d.frames.len(), 360);
    assert!(
        d.notices
            .contains(&Notice::OutOfStep { frame: first_patch }),
        "{:?}",
        d.notices
    );
    // Out of step: every frame drawn from reference 0 (the start-up texture), as a
    // decoder that only ever had it draws the decoder's own values.
    let (header, texture) = header_and_texture(&encoded.bytes);
    let mut plain =
        facecodec_synthesis::Synthesizer::new(candide::Model::candide3(), &header).unwrap();
    plain.set_texture(texture).unwrap();
    for f in first_patch as usize..restart_at {
        assert!(
            d.frames[f] == plain.render(&d.values[f]).unwrap(),
            "frame {f}: not drawn from reference 0"
        );
    }
    // In step again from the restart: the loss-free frames, patches and all.
    assert!(
        d.notices.contains(&Notice::BackInStep {
            frame: restart_at as u64
        }),
        "{:?}",
        d.notices
    );
    assert!(encoded
        .reference_pictures
        .iter()
        .any(|(k, _)| *k as usize > restart_at));
    for f in restart_at..360 {
        assert!(d.frames[f] == clean.frames[f], "frame {f}");
    }
}

/// Many losses, each answered by a Refresh (and a restart) a few frames later, as a
/// call's loss reports do: after each Refresh the decoder shows exactly the loss-free
/// frames until the next loss.
#[test]
fn after_every_loss_the_restart_brings_back_the_loss_free_frames() {
    use facecodec_encoder::{Encoder, EncoderConfig, PacketKind};
    let frames = clip_back_and_forth(360);
    let model = candide::Model::candide3();
    let calibration =
        facecodec_encoder::calibration::Calibration::read(&fixture(CLIP_CALIBRATION), &model)
            .unwrap();
    let format = facecodec_video::read_all(fixture(CLIP)).unwrap().0;
    let mut config = EncoderConfig::new(format);
    config.frame_count = Some(frames.len() as u64);
    config.calibration = Some(calibration);
    let mut encoder = Encoder::new(model, config).unwrap();
    encoder.keep_reconstructed(true);
    let mut packets = Vec::new();
    let mut patched: Vec<u64> = Vec::new();
    let mut patch_lost = None;
    let mut lost = Vec::new();
    let mut refresh_at = None;
    let mut parameters = 0;
    for (n, f) in frames.iter().enumerate() {
        if refresh_at == Some(n) {
            encoder.request_refresh_after_loss();
            refresh_at = None;
        }
        encoder.send_frame(f.clone()).unwrap();
        while let Some(p) = encoder.receive_packet() {
            if p.kind == PacketKind::Parameters {
                parameters += 1;
                // The packet that carries a patched frame is lost, and every fourth
                // other; the report comes 4 frames on.
                let newest = patched.last().copied();
                let carries_patch =
                    newest.is_some_and(|k| k + 20 >= n as u64) && newest != patch_lost;
                if (carries_patch || parameters % 4 == 0) && refresh_at.is_none() {
                    if carries_patch {
                        patch_lost = newest;
                    }
                    lost.push(packets.len());
                    refresh_at = Some(n + 4);
                }
            }
            packets.push(p);
        }
        patched.extend(
            encoder
                .take_reference_pictures()
                .into_iter()
                .map(|(k, _)| k),
        );
    }
    let stats = encoder.flush().unwrap();
    while let Some(p) = encoder.receive_packet() {
        packets.push(p);
    }
    let stream = |drop: &[usize]| {
        let mut bytes = facecodec_protocol::signature().to_vec();
        for (i, p) in packets.iter().enumerate() {
            if !drop.contains(&i) {
                bytes.extend(&p.data);
            }
        }
        bytes
    };
    let clean = decode_bytes(&stream(&[]), 4096);
    let lossy = decode_bytes(&stream(&lost), 4096);
    assert!(lossy.fatal.is_none(), "{:?}", lossy.fatal);
    assert_eq!(lossy.frames.len(), 360);
    let same: Vec<bool> = (0..360)
        .map(|f| lossy.frames[f] == clean.frames[f])
        .collect();
    let differ: Vec<usize> = (0..360).filter(|&f| !same[f]).collect();
    eprintln!("{} losses; frames that differ: {differ:?}", lost.len());
    assert!(lost.len() >= 5, "{} losses", lost.len());
    assert!(!differ.is_empty(), "the losses changed nothing");
    // Patches fell on lost frames (the decoder went out of step), and the restarts
    // (after a loss report, only with a patch in the last 3 s) brought it back.
    let skipped = lossy
        .notices
        .iter()
        .filter(|n| matches!(n, Notice::OutOfStep { .. }))
        .count();
    assert!(skipped >= 1 && !patched.is_empty(), "{skipped} {patched:?}");
    assert!(stats.reference_restarts >= skipped as u64, "{stats:?}");
    // Out of step from each OutOfStep notice to the next BackInStep: drawn from
    // reference 0 alone. Elsewhere, every frame drawn from the encoder's values is the
    // loss-free frame: no patch was ever added to a picture the encoder did not draw.
    let mut out_of_step = vec![false; 360];
    let mut since = None;
    for n in &lossy.notices {
        match *n {
            Notice::OutOfStep { frame } => since = Some(frame as usize),
            Notice::BackInStep { frame } => {
                if let Some(a) = since.take() {
                    out_of_step[a..frame as usize]
                        .iter_mut()
                        .for_each(|o| *o = true);
                }
            }
            _ => {}
        }
    }
    if let Some(a) = since {
        out_of_step[a..].iter_mut().for_each(|o| *o = true);
    }
    let (header, texture) = header_and_texture(&stream(&[]));
    let mut plain =
        facecodec_synthesis::Synthesizer::new(candide::Model::candide3(), &header).unwrap();
    plain.set_texture(texture).unwrap();
    let (mut in_step, mut outside) = (0, 0);
    for f in 0..360 {
        let concealed = matches!(
            lossy.origins[f],
            facecodec_decoder::Origin::Stream(facecodec_protocol::FrameOrigin::Concealed)
        );
        if out_of_step[f] {
            let expected = plain.render(&lossy.values[f]).unwrap();
            assert!(
                lossy.frames[f] == expected,
                "frame {f}: out of step, not reference 0"
            );
            outside += 1;
        } else if !concealed {
            assert!(same[f], "frame {f}: in step, not the loss-free frame");
            in_step += 1;
        }
    }
    assert!(
        in_step >= 30 && outside >= 30,
        "{in_step} in step, {outside} out of step"
    );
}

/// A Refresh asked for after a loss restarts the references only after a recent patch;
/// for a receiver that joins, always once reference 1 exists or patches are on; never
/// in a stream without patches (whose bytes stay what they were).
#[test]
fn restarts_come_only_where_a_receiver_may_be_out_of_step() {
    let frames = clip_back_and_forth(240);
    let off = encode_frames_with(
        &frames,
        1000.0,
        |c| c.texture_updates = TextureUpdates::off(),
        |e, n| match n {
            60 => e.request_refresh_after_loss(),
            120 => e.request_refresh(),
            _ => {}
        },
    );
    assert_eq!(off.stats.reference_restarts, 0);
    let first_patch = long_encode(1000.0).reference_pictures[0].0 as usize;
    let at = |n: usize| {
        encode_frames_with(
            &frames,
            1000.0,
            |_| {},
            move |e, k| {
                if k == n {
                    e.request_refresh_after_loss();
                }
            },
        )
        .stats
        .reference_restarts
    };
    // A loss report 1 s after the first patch: it may concern it.
    assert_eq!(at(first_patch + 30), 1);
    // Before any patch: nothing the receiver could have skipped.
    assert_eq!(at(first_patch.saturating_sub(1).max(1)), 0);
    let join = encode_frames_with(
        &frames,
        1000.0,
        |_| {},
        |e, n| {
            if n == 2 {
                e.request_refresh();
            }
        },
    );
    assert_eq!(join.stats.reference_restarts, 1);
}
