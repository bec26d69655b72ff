//! Parameter coding: the decoder reproduces the encoder's reconstruction exactly,
//! interpolates skipped frames, conceals lost packets and recovers at a Refresh; the
//! closed loop keeps the error within half a step; proptest round trips.

use candide::{Auv, Model};
use facecodec_protocol::trajectories::{jerky, smooth};
use facecodec_protocol::*;
use proptest::prelude::*;

fn header(model: &Model) -> Header {
    Header::new(model, 176, 144, (30, 1), &Auv::TRACKED)
}

fn frames_of(events: &[DecoderEvent]) -> Vec<(u64, Vec<f32>, FrameOrigin)> {
    events
        .iter()
        .filter_map(|e| match e {
            DecoderEvent::Frame {
                index,
                values,
                origin,
            } => Some((*index, values.clone(), *origin)),
            _ => None,
        })
        .collect()
}

fn decode_all(h: &Header, packets: &[Packet]) -> Vec<DecoderEvent> {
    let mut dec = ParameterDecoder::new(h, &Model::candide3()).unwrap();
    dec.push_all(packets)
}

#[test]
fn decoder_matches_encoder_reconstruction_exactly() {
    let model = Model::candide3();
    let h = header(&model);
    let traj = jerky(200, 30.0, 8, 1);
    let mut enc = ParameterEncoder::new(&h, PacketConfig::frames(12)).unwrap();
    for (n, x) in traj.iter().enumerate() {
        let c = match n % 7 {
            0 if n % 70 == 0 => FrameControl::refresh(8),
            2 | 3 => FrameControl::skip(),
            k => FrameControl::code(4 + 3 * k as u8),
        };
        enc.push(x, c).unwrap();
    }
    enc.finish().unwrap();
    let recon = enc.take_reconstructed();
    let packets = enc.take_packets();
    let frames = frames_of(&decode_all(&h, &packets));
    assert_eq!(recon.len(), 200);
    assert_eq!(frames.len(), 200);
    for ((n, v), (m, w, origin)) in recon.iter().zip(&frames) {
        assert_eq!(n, m);
        assert_eq!(v, w, "frame {n} ({origin:?})");
    }
    let origins: Vec<FrameOrigin> = frames.iter().map(|f| f.2).collect();
    assert!(origins.contains(&FrameOrigin::Interpolated));
    assert!(origins.contains(&FrameOrigin::Refresh));
}

/// With a maximum packet size, Parameters packets close before they would grow past
/// it (measured exactly), the frames still decode bit-exactly, and a limit below what
/// one frame may need is refused.
#[test]
fn packets_never_exceed_the_maximum_size() {
    let model = Model::candide3();
    let h = header(&model);
    let traj = jerky(300, 30.0, 8, 3);
    let max = MIN_PACKET_BYTES;
    let mut enc = ParameterEncoder::new(
        &h,
        PacketConfig {
            // Far more frames than fit: the size closes every packet.
            frames_per_packet: 1000,
            max_packet_bytes: Some(max),
        },
    )
    .unwrap();
    for x in &traj {
        // The finest knob: the largest frames.
        enc.push(x, FrameControl::code(0)).unwrap();
    }
    enc.finish().unwrap();
    let packets = enc.take_packets();
    let sizes: Vec<usize> = packets
        .iter()
        .map(|p| p.to_bytes().unwrap().len())
        .collect();
    assert!(sizes.len() > 3, "the limit split the frames: {sizes:?}");
    assert!(sizes.iter().all(|&n| n <= max), "{sizes:?}");
    // Packets are full, not cut needlessly short.
    let params: Vec<usize> = packets
        .iter()
        .zip(&sizes)
        .filter(|(p, _)| matches!(p, Packet::Parameters(_)))
        .map(|(_, &n)| n)
        .collect();
    assert!(
        params[..params.len() - 1].iter().all(|&n| n > max - 120),
        "{params:?}"
    );
    let recon = enc.take_reconstructed();
    let frames = frames_of(&decode_all(&h, &packets));
    assert_eq!(frames.len(), 300);
    for ((n, v), (m, w, _)) in recon.iter().zip(&frames) {
        assert_eq!((n, v), (m, w));
    }
    assert!(ParameterEncoder::new(
        &h,
        PacketConfig {
            frames_per_packet: 10,
            max_packet_bytes: Some(MIN_PACKET_BYTES - 1),
        },
    )
    .is_err());
}

#[test]
fn closed_loop_error_is_bounded_by_half_a_step() {
    let model = Model::candide3();
    let h = header(&model);
    let traj = smooth(300, 30.0, 8, 2);
    for q in [0u8, 8, 20] {
        let mut enc = ParameterEncoder::new(&h, PacketConfig::frames(15)).unwrap();
        for x in &traj {
            enc.push(x, FrameControl::code(q)).unwrap();
        }
        let recon = enc.take_reconstructed();
        for (n, v) in &recon {
            for k in 0..h.parameter_count() {
                let err = (traj[*n as usize][k] - v[k]).abs() as f64;
                // Half a step, plus f32 rounding of the output.
                let bound = 0.5 * h.quant.step(k, q) + 1e-5 * (1.0 + v[k].abs() as f64);
                assert!(err <= bound, "q {q} frame {n} param {k}: {err} > {bound}");
            }
        }
    }
}

#[test]
fn skipped_frames_are_interpolated_linearly() {
    let model = Model::candide3();
    let mut h = header(&model);
    h.base = vec![0.0; 14];
    let mut enc = ParameterEncoder::new(&h, PacketConfig::frames(30)).unwrap();
    // A ramp: coded at 0 and 4, skipped in between.
    for n in 0..5 {
        let x = vec![n as f32 * 0.01; 14];
        let c = if n % 4 == 0 {
            FrameControl::code(0)
        } else {
            FrameControl::skip()
        };
        enc.push(&x, c).unwrap();
    }
    enc.finish().unwrap();
    let frames = frames_of(&decode_all(&h, &enc.take_packets()));
    assert_eq!(frames.len(), 5);
    for (n, v, origin) in &frames {
        let expect = *n as f32 * 0.01;
        assert!(
            (v[0] - expect).abs() < 0.0006,
            "frame {n}: {} vs {expect}",
            v[0]
        );
        let want = if n % 4 == 0 {
            FrameOrigin::Coded
        } else {
            FrameOrigin::Interpolated
        };
        assert_eq!(*origin, want);
    }
}

#[test]
fn lost_packet_is_concealed_and_refresh_recovers() {
    let model = Model::candide3();
    let h = header(&model);
    let traj = smooth(120, 30.0, 8, 4);
    let mut enc = ParameterEncoder::new(&h, PacketConfig::frames(10)).unwrap();
    for (n, x) in traj.iter().enumerate() {
        let c = if n == 60 {
            FrameControl::refresh(6)
        } else {
            FrameControl::code(6)
        };
        enc.push(x, c).unwrap();
    }
    enc.finish().unwrap();
    let recon = enc.take_reconstructed();
    let mut packets = enc.take_packets();
    // Drop the Parameters packet of frames 20..30.
    let lost = packets
        .iter()
        .position(|p| matches!(p, Packet::Parameters(q) if q.first_frame == 20))
        .unwrap();
    packets.remove(lost);
    let events = decode_all(&h, &packets);
    let frames = frames_of(&events);
    assert_eq!(frames.len(), 120, "every frame is output once");
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.0, i as u64);
    }
    // Reported as concealment: the lost packet, then the packets that cannot be decoded
    // until the Refresh.
    let concealed: Vec<(u64, u64)> = events
        .iter()
        .filter_map(|e| match e {
            DecoderEvent::Concealed { first, count, .. } => Some((*first, *count)),
            _ => None,
        })
        .collect();
    assert_eq!(concealed.first(), Some(&(20, 10)));
    assert_eq!(concealed.iter().map(|c| c.1).sum::<u64>(), 40);
    for (n, v, origin) in &frames {
        let exact = *v == recon[*n as usize].1;
        match n {
            0..=19 | 60.. => assert!(exact && *origin != FrameOrigin::Concealed, "frame {n}"),
            _ => assert_eq!(*origin, FrameOrigin::Concealed, "frame {n}"),
        }
    }
    // Concealment holds plausibly: within 0.2 rad / 20 pel of the truth.
    for (n, v, _) in &frames[20..60] {
        for k in 0..6 {
            let tol = if k < 3 { 0.2 } else { 20.0 };
            assert!(
                (v[k] - traj[*n as usize][k]).abs() < tol,
                "frame {n} param {k}"
            );
        }
    }
}

#[test]
fn corrupt_payload_with_valid_crc_is_concealed_not_fatal() {
    let model = Model::candide3();
    let h = header(&model);
    let traj = smooth(40, 30.0, 8, 5);
    let mut enc = ParameterEncoder::new(&h, PacketConfig::frames(10)).unwrap();
    for x in &traj {
        enc.push(x, FrameControl::code(4)).unwrap();
    }
    enc.finish().unwrap();
    let mut packets = enc.take_packets();
    if let Packet::Parameters(p) = &mut packets[1] {
        for b in p.data.iter_mut() {
            *b = 0xff;
        }
    }
    let events = decode_all(&h, &packets);
    assert_eq!(frames_of(&events).len(), 40);
    assert!(events
        .iter()
        .any(|e| matches!(e, DecoderEvent::Concealed { first: 10, .. })));
}

#[test]
fn recalibration_restarts_prediction_from_the_new_state() {
    let model = Model::candide3();
    let h = header(&model);
    let traj = smooth(60, 30.0, 8, 6);
    let mut enc = ParameterEncoder::new(&h, PacketConfig::frames(8)).unwrap();
    for (n, x) in traj.iter().enumerate() {
        if n == 30 {
            enc.recalibrate(1.2, &[0.1; 14], x, true).unwrap();
        }
        let c = if n % 2 == 1 {
            FrameControl::skip()
        } else {
            FrameControl::code(5)
        };
        enc.push(x, c).unwrap();
    }
    enc.finish().unwrap();
    let recon = enc.take_reconstructed();
    let events = decode_all(&h, &enc.take_packets());
    let rec = events.iter().find_map(|e| match e {
        DecoderEvent::Recalibrated(r) => Some(r.clone()),
        _ => None,
    });
    let rec = rec.unwrap();
    assert_eq!(rec.frame_index, 30);
    assert!(rec.texture_follows);
    assert_eq!(rec.model_scale, 1.2);
    let frames = frames_of(&events);
    assert_eq!(frames.len(), 60);
    for (f, r) in frames.iter().zip(&recon) {
        assert_eq!(f.1, r.1, "frame {}", f.0);
    }
    assert_eq!(
        frames[29].2,
        FrameOrigin::Held,
        "skip before a recalibration holds"
    );
}

#[test]
fn bad_inputs_are_errors() {
    let model = Model::candide3();
    let h = header(&model);
    let mut enc = ParameterEncoder::new(&h, PacketConfig::frames(8)).unwrap();
    assert!(enc.push(&[0.0; 3], FrameControl::code(0)).is_err());
    let mut x = vec![0.0; 14];
    x[3] = f32::NAN;
    assert!(enc.push(&x, FrameControl::code(0)).is_err());
    assert!(ParameterEncoder::new(&h, PacketConfig::frames(0)).is_err());
    enc.finish().unwrap();
    assert!(enc.push(&[0.0; 14], FrameControl::code(0)).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Random values, knobs and frame types: the decoder always shows exactly what the
    /// encoder said it would.
    #[test]
    fn coder_round_trip(
        frames in proptest::collection::vec(
            (proptest::collection::vec(-50.0f32..50.0, 14), 0u8..=MAX_Q, 0u8..10),
            1..60,
        ),
        fpp in 1u32..20,
        // 0..=8 fixed, 9 the adaptive predictor (SPEC §5.2).
        alpha in 0u8..=ADAPTIVE_PREDICTOR,
    ) {
        let model = Model::candide3();
        let mut h = header(&model);
        h.quant.predictor_alpha8 = alpha;
        let mut enc = ParameterEncoder::new(&h, PacketConfig::frames(fpp)).unwrap();
        for (x, q, kind) in &frames {
            let c = match kind {
                0..=2 => FrameControl::skip(),
                3 => FrameControl::refresh(*q),
                _ => FrameControl::code(*q),
            };
            enc.push(x, c).unwrap();
        }
        enc.finish().unwrap();
        let recon = enc.take_reconstructed();
        let packets = enc.take_packets();
        // Through the byte stream too.
        let mut w = StreamWriter::new();
        let mut bytes = Vec::new();
        for p in &packets { w.write_into(p, &mut bytes).unwrap(); }
        let mut r = StreamReader::new();
        r.feed(&bytes);
        r.finish();
        let read: Vec<Packet> = r.drain().into_iter().map(|p| p.unwrap()).collect();
        prop_assert_eq!(&read, &packets);
        let frames_out = frames_of(&decode_all(&h, &read));
        prop_assert_eq!(frames_out.len(), frames.len());
        for ((n, v), (m, w, _)) in recon.iter().zip(&frames_out) {
            prop_assert_eq!(n, m);
            prop_assert_eq!(v, w);
        }
    }

    /// Arbitrary Parameters payloads never panic the decoder and never produce
    /// non-finite values.
    #[test]
    fn garbage_parameters_never_panic(
        data in proptest::collection::vec(any::<u8>(), 0..200),
        count in 1u32..50,
        first in 0u64..3,
    ) {
        let model = Model::candide3();
        let h = header(&model);
        let mut dec = ParameterDecoder::new(&h, &model).unwrap();
        let events = dec.push_packet(&Packet::Parameters(Parameters { first_frame: first, frame_count: count, data }));
        for (_, v, _) in frames_of(&events) {
            prop_assert!(v.iter().all(|x| x.is_finite()));
        }
    }
}

/// Bits a whole trajectory costs at knob `q`, every frame coded, with the Header's
/// predictor `alpha8`; and the decoder's values are the encoder's.
fn coded_bits(trajectory: &[Vec<f32>], alpha8: u8, q: u8) -> u64 {
    let model = Model::candide3();
    let mut h = header(&model);
    h.quant.predictor_alpha8 = alpha8;
    let mut enc = ParameterEncoder::new(&h, PacketConfig::frames(15)).unwrap();
    let mut bits = 0;
    for x in trajectory {
        bits += enc.push(x, FrameControl::code(q)).unwrap().emitted_bits;
    }
    bits += enc.finish().unwrap();
    let recon = enc.take_reconstructed();
    let frames = frames_of(&decode_all(&h, &enc.take_packets()));
    assert_eq!(recon.len(), frames.len());
    for ((n, v), (m, w, _)) in recon.iter().zip(&frames) {
        assert_eq!((n, v), (m, w), "alpha8 {alpha8}");
    }
    bits
}

/// SPEC §5.2 (1.7): the adaptive predictor learns each parameter's damping from its own
/// past predictions, so a smooth motion (which the full velocity predicts) costs fewer
/// bits than with the fixed half velocity, and a jerky one (which a velocity predicts
/// badly) not many more than with it.
#[test]
fn the_adaptive_predictor_learns_smooth_and_jerky_motion() {
    assert_eq!(
        Header::new(&Model::candide3(), 176, 144, (30, 1), &[])
            .quant
            .predictor_alpha8,
        ADAPTIVE_PREDICTOR
    );
    // Every parameter a slow swing of a few steps a frame (q 8: 4 base steps).
    let steps = QuantTable::default_for(176, 8).base_steps;
    let smooth_motion: Vec<Vec<f32>> = (0..300)
        .map(|n| {
            let phase = n as f32 * std::f32::consts::TAU / 120.0;
            steps
                .iter()
                .enumerate()
                .map(|(k, s)| 400.0 * s * (phase + k as f32).sin())
                .collect()
        })
        .collect();
    let (adaptive, fixed) = (
        coded_bits(&smooth_motion, ADAPTIVE_PREDICTOR, 8),
        coded_bits(&smooth_motion, 4, 8),
    );
    assert!(
        (adaptive as f64) < 0.9 * fixed as f64,
        "smooth: adaptive {adaptive} bits, fixed 1/2 {fixed}"
    );
    let jerky_motion = jerky(300, 30.0, 8, 3);
    let (adaptive, fixed) = (
        coded_bits(&jerky_motion, ADAPTIVE_PREDICTOR, 8),
        coded_bits(&jerky_motion, 4, 8),
    );
    assert!(
        (adaptive as f64) < 1.05 * fixed as f64,
        "jerky: adaptive {adaptive} bits, fixed 1/2 {fixed}"
    );
}
