//! Round trip through the library API: the committed clip → EncodeSession → bytes →
//! StreamDecoder → Decoder → frames.

mod common;

use candide::quality::{psnr, psnr_masked};
use candide::Model;
use common::*;
use facecodec_decoder::metrics::QualityMeter;
use facecodec_facemesh::FrameFormat;

#[test]
fn decoder_shows_exactly_what_the_encoder_predicted() {
    let encoded = encode_clip(1000.0);
    let decoded = decode_bytes(&encoded.bytes, 4096);
    assert!(decoded.fatal.is_none(), "{:?}", decoded.fatal);
    assert!(decoded.notices.is_empty(), "{:?}", decoded.notices);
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
    // Stats add up: the stream is header + texture + parameter packets.
    let s = &encoded.stats;
    assert_eq!(s.total_bytes as usize, encoded.bytes.len());
    assert_eq!(
        s.header_bytes * 8 + s.texture_bytes * 8 + s.parameter_bits,
        s.total_bytes * 8
    );
    assert!(
        s.texture_bytes > 1000 && s.texture_bytes < 4000,
        "{}",
        s.texture_bytes
    );
    // 2-s window cap (1.1 × target × 2 s).
    assert!(s.max_window_bits as f64 <= 2200.0, "{}", s.max_window_bits);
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
    let mut meter =
        QualityMeter::new(FrameFormat::new(128.0 / 117.0, candide::ChromaSiting::Left)).unwrap();
    let mut hold =
        QualityMeter::new(FrameFormat::new(128.0 / 117.0, candide::ChromaSiting::Left)).unwrap();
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
    assert_eq!(q.psnr_frames, 29);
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

/// A recalibration mid-stream (what `encode` does after tracking loss): frame 15 becomes
/// the new reference with its own fit; the decoder switches texture and geometry there.
#[test]
fn recalibration_switches_texture_and_geometry() {
    use facecodec_decoder::Notice;
    use facecodec_encoder::calibration::{Calibration, Calibrator, MeshCalibrator};
    use facecodec_encoder::pipeline::{EncodeSession, EncodeSettings, SessionSetup};
    let model = Model::candide3();
    let frames = clip_frames();
    let cal = Calibration::read(&fixture(CLIP_CALIBRATION), &model).unwrap();
    let format = facecodec_encoder::source::VideoFormat {
        width: 176,
        height: 144,
        fps: (30000, 1001),
        pixel_aspect: (128, 117),
        siting: candide::ChromaSiting::Left,
    };
    let mut calibrator = MeshCalibrator::for_video(model.clone(), &format).unwrap();
    let at15 = calibrator.calibrate(&frames[15]).unwrap().unwrap();
    assert!(facecodec_encoder::pipeline::same_camera(
        &at15.camera,
        &cal.camera
    ));
    let (mut session, mut bytes) = EncodeSession::new(
        SessionSetup {
            model: model.clone(),
            format,
            camera: cal.camera,
            calibration: cal.state.clone(),
            frame_count: Some(30),
        },
        EncodeSettings::default(),
    )
    .unwrap();
    session.keep_reconstructed(true);
    for (k, f) in frames.iter().enumerate() {
        if k == 15 {
            bytes.extend(session.recalibrate(f, &at15.state).unwrap());
        }
        bytes.extend(session.push_frame(f).unwrap().bytes);
    }
    let (tail, stats) = session.finish().unwrap();
    bytes.extend(tail);
    assert_eq!(stats.recalibrations, 1);
    assert!(
        stats.texture_bytes > 4000,
        "two textures: {}",
        stats.texture_bytes
    );
    assert_eq!(
        (stats.header_bytes + stats.texture_bytes) * 8 + stats.parameter_bits,
        bytes.len() as u64 * 8
    );
    let d = decode_bytes(&bytes, 1000);
    assert!(d.fatal.is_none(), "{:?}", d.fatal);
    assert_eq!(d.frames.len(), 30);
    assert!(
        d.notices.contains(&Notice::Recalibrated { frame: 15 }),
        "{:?}",
        d.notices
    );
    let recon = session.take_reconstructed();
    assert_eq!(recon.len(), 30);
    for ((n, r), v) in recon.iter().zip(&d.values) {
        assert_eq!(r, v, "frame {n}");
    }
    // Frame 15 is the new texture drawn at (about) its own calibration.
    let p15 = psnr(&d.frames[15].y.data, &frames[15].y.data);
    let p14 = psnr(&d.frames[14].y.data, &frames[15].y.data);
    assert!(
        p15 > 28.0 && p15 > p14 + 2.0,
        "frame 15: {p15:.2} dB (frame 14: {p14:.2})"
    );
}
