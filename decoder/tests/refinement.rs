//! The start-up texture's face refinement (SPEC §4.2.2, codec 4): what it buys, that it
//! stays inside the start-up budget, and what a decoder that cannot use it does.

mod common;

use candide::Frame;
use common::*;
use facecodec_decoder::Notice;
use facecodec_protocol::{texture_codec, Packet, TexturePatch};

/// The refinement packet of a stream (the rectangle it covers).
fn refinement_of(encoded: &Encoded) -> TexturePatch {
    let data = encoded
        .packets
        .iter()
        .find_map(|p| match &p.packet {
            Packet::ReferenceTexture(t) if t.codec == texture_codec::RESIDUAL_REFINEMENT => {
                Some(t.data.clone())
            }
            _ => None,
        })
        .expect("no refinement");
    let deblocked = encoded
        .packets
        .iter()
        .find_map(|p| match &p.packet {
            Packet::Header(h) => Some(h.deblocks_patches()),
            _ => None,
        })
        .expect("no header");
    facecodec_protocol::decode_patch(&data, 176, 144, deblocked).unwrap()
}

/// Luma PSNR of `decoded` against `original` over the rectangle of `patch`.
fn rectangle_psnr(original: &Frame, decoded: &Frame, patch: &TexturePatch) -> f64 {
    let (w, h) = patch.size();
    let mut sum = 0.0;
    for y in patch.y..patch.y + h {
        for x in patch.x..patch.x + w {
            let i = y * original.width() + x;
            let d = original.y.data[i] as f64 - decoded.y.data[i] as f64;
            sum += d * d;
        }
    }
    10.0 * (255.0f64 * 255.0 / (sum / (w * h) as f64).max(1e-3)).log10()
}

/// The stream with each packet passed through `change` (None: dropped).
fn rewritten(encoded: &Encoded, change: impl Fn(&Packet) -> Option<Packet>) -> Vec<u8> {
    let mut bytes = facecodec_protocol::signature().to_vec();
    for p in &encoded.packets {
        if let Some(q) = change(&p.packet) {
            bytes.extend(q.to_bytes().unwrap());
        }
    }
    bytes
}

fn renamed_refinement(p: &Packet, codec: u8, frame_index: Option<u64>) -> Packet {
    match p {
        Packet::ReferenceTexture(t) if t.codec == texture_codec::RESIDUAL_REFINEMENT => {
            let mut t = t.clone();
            t.codec = codec;
            t.frame_index = frame_index.unwrap_or(t.frame_index);
            Packet::ReferenceTexture(t)
        }
        other => other.clone(),
    }
}

/// Within the same 3 KB, the face comes out much finer than from the JPEG of the whole
/// frame, and the decoder adds the refinement to the texture it draws every frame from.
#[test]
fn the_refined_start_up_texture_shows_the_face_finer_in_the_same_budget() {
    let frames = clip_frames();
    let refined = encode_clip(1000.0);
    let plain = encode_frames(&frames, 1000.0, |c| c.texture_face_share = 0.0);
    for e in [&refined, &plain] {
        assert!(e.stats.texture_bytes <= 3072, "{}", e.stats.texture_bytes);
    }
    assert!(refined.stats.texture_refinement_bytes > 0);
    assert_eq!(plain.stats.texture_refinement_bytes, 0);
    let rectangle = refinement_of(&refined);
    let (d_refined, d_plain) = (
        decode_bytes(&refined.bytes, 4096),
        decode_bytes(&plain.bytes, 4096),
    );
    for d in [&d_refined, &d_plain] {
        assert!(d.fatal.is_none(), "{:?}", d.fatal);
        assert_eq!(d.frames.len(), frames.len());
    }
    let mean = |d: &Decoded| {
        d.frames
            .iter()
            .zip(&frames)
            .map(|(f, o)| rectangle_psnr(o, f, &rectangle))
            .sum::<f64>()
            / frames.len() as f64
    };
    let first = (
        rectangle_psnr(&frames[0], &d_refined.frames[0], &rectangle),
        rectangle_psnr(&frames[0], &d_plain.frames[0], &rectangle),
    );
    eprintln!(
        "face box: frame 0 {:.2} dB against {:.2} without the refinement; the clip {:.2} against {:.2}",
        first.0,
        first.1,
        mean(&d_refined),
        mean(&d_plain)
    );
    assert!(first.0 > first.1 + 3.0, "{first:?}");
    assert!(
        mean(&d_refined) > mean(&d_plain),
        "the refinement did not carry"
    );
}

/// A 1.2 decoder does not know codec 4: it skips it with a notice (SPEC §2) and draws
/// every frame from the JPEG alone. Modelled by renaming it to a codec this decoder
/// does not know.
#[test]
fn a_decoder_that_does_not_know_the_refinement_skips_it() {
    let encoded = encode_clip(1000.0);
    let old = decode_bytes(
        &rewritten(&encoded, |p| Some(renamed_refinement(p, 99, None))),
        4096,
    );
    let new = decode_bytes(&encoded.bytes, 4096);
    assert!(old.fatal.is_none(), "{:?}", old.fatal);
    assert_eq!(old.frames.len(), new.frames.len());
    assert!(old
        .notices
        .iter()
        .any(|n| matches!(n, Notice::Damaged(what) if what.contains("texture codec 99"))));
    assert!(
        old.frames[0] != new.frames[0],
        "the refinement changed nothing"
    );
}

/// A refinement of a texture the decoder does not have as reference 0 (another frame
/// index) is skipped: the frames are those of the stream without it.
#[test]
fn a_refinement_of_another_texture_is_skipped() {
    let encoded = encode_clip(1000.0);
    let stray = decode_bytes(
        &rewritten(&encoded, |p| {
            Some(renamed_refinement(
                p,
                texture_codec::RESIDUAL_REFINEMENT,
                Some(7),
            ))
        }),
        4096,
    );
    let without = decode_bytes(
        &rewritten(&encoded, |p| match p {
            Packet::ReferenceTexture(t) if t.codec == texture_codec::RESIDUAL_REFINEMENT => None,
            other => Some(other.clone()),
        }),
        4096,
    );
    assert!(stray.fatal.is_none(), "{:?}", stray.fatal);
    assert!(stray
        .notices
        .contains(&Notice::ReferenceSkipped { frame: 7 }));
    assert!(stray.frames == without.frames);
}

/// A texture is refined once: a second copy of its refinement (a replay for a receiver
/// that joins again, a duplicate) is skipped, so that reference 0 stays the encoder's.
#[test]
fn a_second_refinement_of_the_same_texture_is_skipped() {
    let encoded = encode_clip(1000.0);
    let twice = decode_bytes(
        &rewritten_with_copies(
            &encoded,
            |p| matches!(p, Packet::ReferenceTexture(t) if t.codec == texture_codec::RESIDUAL_REFINEMENT),
        ),
        4096,
    );
    let once = decode_bytes(&encoded.bytes, 4096);
    assert!(twice.fatal.is_none(), "{:?}", twice.fatal);
    assert!(twice
        .notices
        .contains(&Notice::ReferenceSkipped { frame: 0 }));
    assert!(twice.frames == once.frames);
}

/// The stream with a second copy of each packet `copy` picks, right after it.
fn rewritten_with_copies(encoded: &Encoded, copy: impl Fn(&Packet) -> bool) -> Vec<u8> {
    let mut bytes = facecodec_protocol::signature().to_vec();
    for p in &encoded.packets {
        bytes.extend(&p.data);
        if copy(&p.packet) {
            bytes.extend(&p.data);
        }
    }
    bytes
}
