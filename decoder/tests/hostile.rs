//! Hostile input through the library (fast, so every offset): truncation at every byte
//! of the committed stream, and random bit flips. Nothing panics; damage in the parameter
//! packets is concealed and the video keeps its length.

mod common;

use common::*;
use facecodec_decoder::{Notice, Origin};
use facecodec_protocol::FrameOrigin;

#[test]
fn truncation_at_every_offset() {
    let s = std::fs::read(fixture(CLIP_STREAM)).unwrap();
    let full = decode_bytes(&s, 1 << 16);
    assert_eq!(full.frames.len(), 30);
    let (_, texture_end) = packet_ends(&s);
    for cut in 0..s.len() {
        let d = decode_bytes(&s[..cut], 1 << 16);
        assert!(d.fatal.is_none(), "cut {cut}: {:?}", d.fatal);
        // The header carries the frame count: once the texture is in too, the video
        // keeps its length; before, there is nothing to show.
        if cut >= texture_end {
            assert_eq!(d.frames.len(), 30, "cut {cut}");
        } else {
            assert!(d.frames.is_empty(), "cut {cut}");
        }
        // Frames the stream delivered are those of the full decode.
        let concealed = d
            .notices
            .iter()
            .any(|n| matches!(n, Notice::Concealed { .. }));
        for (k, v) in d.values.iter().enumerate() {
            if d.origins[k] == Origin::Stream(FrameOrigin::Coded) && !concealed {
                assert_eq!(
                    v, &full.values[d.indices[k] as usize],
                    "cut {cut} frame {k}"
                );
            }
        }
    }
}

#[test]
fn random_bit_flips() {
    let s = std::fs::read(fixture(CLIP_STREAM)).unwrap();
    let mut rng = candide::synthetic::SplitMix64::new(0x9e37_79b9_7f4a_7c15);
    let mut next = move || rng.next_u64();
    let (_, texture_end) = packet_ends(&s);
    let mut reported = 0;
    for case in 0..600 {
        let mut b = s.clone();
        let flips = 1 + (next() % 8) as usize;
        let in_params = case % 2 == 1;
        for _ in 0..flips {
            let at = if in_params {
                texture_end + (next() as usize) % (b.len() - texture_end)
            } else {
                (next() as usize) % b.len()
            };
            b[at] ^= 1 << (next() % 8);
        }
        let d = decode_bytes(&b, 1 + (next() % 5000) as usize);
        if in_params {
            assert!(d.fatal.is_none(), "case {case}: {:?}", d.fatal);
            assert_eq!(d.frames.len(), 30, "case {case}: {:?}", d.notices);
            assert_eq!(d.indices, (0..30).collect::<Vec<u64>>(), "case {case}");
            if !d.notices.is_empty() {
                reported += 1;
            }
        }
    }
    assert!(reported > 100, "damage must be reported ({reported})");
}

/// Well-formed packets (valid checks) with absurd contents: a camera at distance 0,
/// a giant model scale, huge shape values and parameter levels. The renderer gets
/// non-finite or far-away vertices; the decoder must still output every frame quickly.
#[test]
fn forged_but_well_formed_streams_render_without_panicking() {
    use candide::{Auv, Model};
    use facecodec_protocol::{Header, Packet, Refresh, StreamWriter};
    let model = Model::candide3();
    type Forge = Box<dyn Fn(&mut Header)>;
    let cases: Vec<(&str, Forge)> = vec![
        ("camera at distance 0", Box::new(|h| h.camera.d = 0.0)),
        ("negative focal", Box::new(|h| h.camera.fx = -1e300)),
        ("giant scale", Box::new(|h| h.model_scale = 1e300)),
        ("zero scale", Box::new(|h| h.model_scale = 0.0)),
        (
            "huge shape",
            Box::new(|h| h.shape.iter_mut().for_each(|s| *s = 3e38)),
        ),
        (
            "huge base",
            Box::new(|h| h.base.iter_mut().for_each(|s| *s = -3e38)),
        ),
    ];
    for (what, forge) in cases {
        let mut h = Header::new(&model, 64, 48, (30, 1), &Auv::TRACKED);
        h.model_scale = 20.0;
        forge(&mut h);
        h.frame_count = Some(4);
        let mut w = StreamWriter::new();
        let mut bytes = Vec::new();
        w.write_into(&Packet::Header(Box::new(h.clone())), &mut bytes)
            .unwrap();
        for (n, level) in [(0u64, 0i64), (1, 1 << 24), (2, -(1 << 24)), (3, 12345)] {
            let p = Packet::Refresh(Refresh {
                frame_index: n,
                q: 47,
                levels: vec![level; h.parameter_count()],
            });
            w.write_into(&p, &mut bytes).unwrap();
        }
        let start = std::time::Instant::now();
        let d = decode_bytes(&bytes, 1 << 16);
        assert!(d.fatal.is_none(), "{what}: {:?}", d.fatal);
        // Frames render (on grey: these streams carry no texture) unless the protocol
        // refused every value, and then there is nothing to show.
        let refused = d
            .notices
            .iter()
            .filter(|n| matches!(n, Notice::Damaged(m) if m.contains("out of range")))
            .count();
        if refused < 4 {
            assert_eq!(d.frames.len(), 4, "{what}: {:?}", d.notices);
        } else {
            assert!(d.frames.is_empty(), "{what}: {:?}", d.notices);
        }
        assert!(start.elapsed().as_secs_f64() < 5.0, "{what}: too slow");
        for f in &d.frames {
            assert_eq!((f.width(), f.height()), (64, 48));
        }
    }
}

/// Fills: a texture-only stream whose header claims more frames than the fill limit
/// still shows the texture (once); lost first packets with no texture render grey
/// stand-ins so the frames that follow keep their indices.
#[test]
fn fills_show_the_texture_once_and_keep_indices() {
    use candide::Model;
    use facecodec_decoder::{Decoder, DecoderConfig, InputKind, Output};
    use facecodec_protocol::{Packet, StreamReader};
    let s = std::fs::read(fixture(CLIP_STREAM)).unwrap();
    let mut reader = StreamReader::new();
    reader.feed(&s);
    reader.finish();
    let mut packets = Vec::new();
    while let Ok(Some(p)) = reader.poll() {
        packets.push(p);
    }
    let mut header = match &packets[0] {
        Packet::Header(h) => (**h).clone(),
        p => panic!("{p:?}"),
    };
    header.frame_count = Some(100_000);
    let config = DecoderConfig {
        max_fill: 50,
        ..DecoderConfig::default()
    };
    let texture = packets[1].to_bytes().unwrap();
    let mut d = Decoder::with_config(Model::candide3(), config, InputKind::Packets);
    d.send_packet(&Packet::Header(Box::new(header)).to_bytes().unwrap());
    d.send_packet(&texture);
    d.end_of_input();
    let mut frames = Vec::new();
    let mut notices = Vec::new();
    while let Some(o) = d.receive().unwrap() {
        match o {
            Output::Frame(f) => frames.push(f.index),
            Output::Notice(n) => notices.push(n),
            Output::Header(_) => {}
        }
    }
    assert_eq!(frames, vec![0], "{notices:?}");
    assert!(notices.contains(&Notice::Dropped {
        first: 1,
        count: 99_999
    }));
    assert!(d.outcome().is_ok());
    // No texture, the first parameter packet lost: grey stand-ins, then the rest.
    let kept: Vec<Vec<u8>> = packets
        .iter()
        .enumerate()
        .filter(|(k, p)| *k != 1 && !(*k == 2 && matches!(p, Packet::Parameters(_))))
        .map(|(_, p)| p.to_bytes().unwrap())
        .collect();
    let d = decode_packets(kept.iter().map(Vec::as_slice));
    assert!(d.fatal.is_none(), "{:?}", d.fatal);
    assert_eq!(d.indices, (0..30).collect::<Vec<u64>>(), "{:?}", d.notices);
    assert!(
        d.notices.contains(&Notice::NoTexture { frame: 0 })
            || d.notices
                .iter()
                .any(|n| matches!(n, Notice::NoTexture { .. }))
    );
}

/// In datagram mode, a header for another model stops the decode with an error, as in
/// a byte stream; packets sent after that are ignored.
#[test]
fn datagrams_of_another_model_are_refused() {
    use candide::Model;
    use facecodec_decoder::{DecodeError, Decoder};
    let encoded = encode_clip(1000.0);
    let wfm = String::from_utf8(candide::CANDIDE3_WFM.to_vec()).unwrap();
    let other = wfm.replacen(
        "0.000000    1.061000    -0.371000",
        "0.000000    1.071000    -0.371000",
        1,
    );
    let model = Model::from_wfm(other.as_bytes()).unwrap();
    let mut d = Decoder::for_packets(model);
    let mut error = None;
    for p in &encoded.packets {
        d.send_packet(&p.data);
        match d.receive() {
            Ok(_) => {}
            Err(e) => {
                error = Some(e.to_string());
                break;
            }
        }
    }
    let error = error.expect("a model mismatch is fatal");
    assert!(error.contains("fingerprint"), "{error}");
    d.send_packet(&encoded.packets[2].data);
    assert!(matches!(d.receive(), Ok(None)));
    assert!(matches!(d.outcome(), Err(DecodeError::Stopped(_))));
}

/// A stream (the committed clip's header and texture) that asks, by well-formed Refresh
/// packets within the protocol's limits, for absurd states: rotations of hundreds of
/// radians, a face thousands of frames away or behind the camera, AU values of
/// thousands. The decoder draws each clamped into SPEC §5.5's bounds: the picture is
/// the clamped state's, the face stays in the frame at a plausible size, and it says so.
#[test]
fn absurd_states_are_drawn_as_a_plausible_face() {
    use candide::{Model, ShapedFace};
    use facecodec_encoder::PacketKind;
    use facecodec_protocol::{Header, Packet, Refresh, StreamEvent, StreamWriter};
    use facecodec_synthesis::{Plausibility, Synthesizer};
    let encoded = encode_clip(1000.0);
    let mut bytes = facecodec_protocol::signature().to_vec();
    for p in encoded.packets.iter().take(2) {
        assert!(matches!(
            p.kind,
            PacketKind::Header | PacketKind::ReferenceTexture
        ));
        bytes.extend(&p.data);
    }
    let (mut header, mut texture) = (None, None);
    let mut stream = facecodec_protocol::StreamDecoder::new(&Model::candide3());
    for event in stream.feed(&bytes).unwrap() {
        match event {
            StreamEvent::Header(h) => header = Some(*h),
            StreamEvent::Texture { frame, .. } => texture = Some(frame),
            _ => {}
        }
    }
    let (mut header, texture): (Header, _) = (header.unwrap(), texture.unwrap());
    // No frame count: the decoder shows exactly the frames asked for.
    header.frame_count = None;
    let mut w = StreamWriter::new();
    let mut bytes = Vec::new(); // the writer starts with the signature
    w.write_into(&Packet::Header(Box::new(header.clone())), &mut bytes)
        .unwrap();
    // The start-up texture only (the clip's texture patches are frames' business).
    for p in encoded
        .packets
        .iter()
        .filter(|p| p.kind == PacketKind::ReferenceTexture)
        .take(1)
    {
        bytes.extend(&p.data);
    }
    let p = header.parameter_count();
    // Absurd values (within the protocol's |x| ≤ 10^6), coded at the coarsest knob.
    let ask = |values: &dyn Fn(usize) -> f64| -> Vec<i64> {
        (0..p)
            .map(|k| {
                ((values(k) - header.base[k] as f64) / header.quant.step(k, 47)).round() as i64
            })
            .collect()
    };
    let absurd: Vec<(&str, Vec<i64>)> = vec![
        ("huge rotations", ask(&|k| if k < 3 { 500.0 } else { 0.0 })),
        ("far behind", ask(&|k| if k == 5 { -9e5 } else { 0.0 })),
        ("at the lens", ask(&|k| if k == 5 { 9e5 } else { 0.0 })),
        (
            "far aside",
            ask(&|k| if k == 3 || k == 4 { 9e5 } else { 0.0 }),
        ),
        (
            "AUs of thousands",
            ask(&|k| if k >= 6 { 5000.0 } else { 0.0 }),
        ),
        (
            "everything at once",
            ask(&|k| [-500.0, 500.0, 500.0, -9e5, 9e5, 9e5, -5000.0][k.min(6)]),
        ),
    ];
    for (n, (_, levels)) in absurd.iter().enumerate() {
        let refresh = Packet::Refresh(Refresh {
            frame_index: n as u64,
            q: 47,
            levels: levels.clone(),
        });
        w.write_into(&refresh, &mut bytes).unwrap();
    }
    let d = decode_bytes(&bytes, 1 << 16);
    assert!(d.fatal.is_none(), "{:?}", d.fatal);
    assert_eq!(d.frames.len(), absurd.len(), "{:?}", d.notices);
    assert!(d
        .notices
        .iter()
        .any(|n| matches!(n, Notice::Implausible { frame: 0 })));

    let model = Model::candide3();
    let mut synth = Synthesizer::new(model.clone(), &header).unwrap();
    let bounds = Plausibility::new(
        &header.camera,
        header.width as usize,
        header.height as usize,
        &header.base,
        &header.aus,
    );
    synth.set_texture(texture).unwrap();
    let geometry = synth.clone();
    let face = ShapedFace::new(&model, &geometry.state(&header.base).shape).unwrap();
    let extent = |values: &[f32]| {
        let points = face
            .project_state(&header.camera, &geometry.state(values))
            .unwrap();
        let used: Vec<_> = points
            .iter()
            .zip(&model.used_vertices)
            .filter(|(_, &u)| u)
            .map(|(p, _)| p.position)
            .collect();
        let lo = used.iter().fold(used[0], |a, &b| a.min(b));
        let hi = used.iter().fold(used[0], |a, &b| a.max(b));
        ((lo + hi) / 2.0, (hi - lo).length())
    };
    let (_, base_size) = extent(&header.base);
    for (k, (what, _)) in absurd.iter().enumerate() {
        let asked = &d.values[k];
        assert!(
            bounds.clearly_outside(asked),
            "{what}: {asked:?} is not absurd"
        );
        let mut clamped = asked.clone();
        bounds.clamp(&mut clamped, &header.base);
        assert!(bounds.contains(&clamped));
        // What was drawn is the clamped state's picture …
        let expected = synth.render(&clamped).unwrap();
        assert!(
            d.frames[k] == expected,
            "{what}: not the clamped state's picture"
        );
        // … a face whose origin (between the eyes and the mouth) is in the frame and
        // whose box is at least half inside, at most about twice or half its size.
        let (centre, size) = extent(&clamped);
        let c = &header.camera;
        let z = c.d - clamped[5] as f64;
        let origin = (
            c.j0 + c.fx * clamped[3] as f64 / z,
            c.i0 - c.fy * clamped[4] as f64 / z,
        );
        let (w, h) = (header.width as f64, header.height as f64);
        assert!(
            (-0.501..=w - 0.499).contains(&origin.0) && (-0.501..=h - 0.499).contains(&origin.1),
            "{what}: origin {origin:?}"
        );
        assert!(
            (-size / 2.0..w + size / 2.0).contains(&centre.x)
                && (-size / 2.0..h + size / 2.0).contains(&centre.y),
            "{what}: centre {centre}"
        );
        let ratio = size / base_size;
        assert!(
            (0.45..=2.2).contains(&ratio),
            "{what}: size {ratio:.2}× the base's"
        );
    }
}
