//! Closing eyes are drawn by the rule of the stream's version (SPEC §4.10): streams of
//! 1.5 on with the lid skin over the eyeball, earlier ones as their encoders drew them.

use candide::{Auv, Frame, Model, Plane};
use facecodec_protocol::Header;
use facecodec_synthesis::Synthesizer;

fn textured(width: usize, height: usize) -> Frame {
    let plane = |w: usize, h: usize| {
        let mut p = Plane::new(w, h, 0);
        for y in 0..h {
            for x in 0..w {
                let v = 128.0 + 60.0 * (x as f64 / 5.0).sin() * (y as f64 / 3.0).cos();
                p.data[y * w + x] = v as u8;
            }
        }
        p
    };
    let (cw, ch) = (width / 2, height / 2);
    Frame::from_planes(plane(width, height), plane(cw, ch), plane(cw, ch)).unwrap()
}

/// The pictures of an open and a shut eye from a stream of minor version `minor`.
fn pictures(minor: u8) -> [Frame; 2] {
    let model = Model::candide3();
    let (w, h) = (352u32, 288u32);
    let mut header = Header::new(&model, w, h, (30, 1), &[Auv::EyesClosed]);
    // A face of a third of the frame's height, straight ahead.
    header.model_scale = 0.33 * h as f64 * header.camera.d / header.camera.fx;
    header.minor_version = minor;
    // The adaptive predictor is 1.7's: an older Header has a fixed one.
    header.quant.predictor_alpha8 = 4;
    let mut synthesizer = Synthesizer::new(model, &header).unwrap();
    synthesizer
        .set_texture(textured(w as usize, h as usize))
        .unwrap();
    let open = header.base.clone();
    let mut shut = open.clone();
    shut[6] = 1.0;
    [open, shut].map(|values| synthesizer.render(&values).unwrap())
}

#[test]
fn a_shut_eye_is_drawn_by_the_streams_version() {
    let [open_14, shut_14] = pictures(4);
    let [open_15, shut_15] = pictures(5);
    assert_eq!(
        open_14, open_15,
        "an open eye is drawn the same by both rules"
    );
    let differing = shut_14
        .y
        .data
        .iter()
        .zip(&shut_15.y.data)
        .filter(|(a, b)| a != b)
        .count();
    // Both eyes' lids (a few hundred pixels at this size), nothing else.
    assert!(
        (50..3000).contains(&differing),
        "{differing} pixels differ between the 1.4 and 1.5 pictures of a shut eye"
    );
}
