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
