//! The recorded sequences of ../shared (ignored without it): the whole pipeline with the
//! automatic calibration, at the ends of the design range.

mod common;

use candide::Model;
use common::decode_bytes;
use facecodec_decoder::metrics::QualityMeter;
use facecodec_encoder::calibration::{Calibrator, MeshCalibrator};
use facecodec_encoder::pipeline::{EncodeSession, EncodeSettings, SessionSetup};
use facecodec_encoder::source::{FrameSource, RawOptions};
use facecodec_facemesh::FrameFormat;

#[test]
#[ignore = "needs ../shared"]
fn carphone_at_300_and_2000_bit_per_second() {
    let Some(path) = facecodec_tests::shared_sequence("carphone_qcif.y4m") else {
        panic!("../shared/data/sequences/carphone_qcif.y4m is missing (set FACECODEC_SHARED)");
    };
    let path = path.to_str().unwrap().to_string();
    let frames: Vec<_> = FrameSource::open(&path, RawOptions::default())
        .unwrap()
        .map(|f| f.unwrap())
        .collect();
    let source = FrameSource::open(&path, RawOptions::default()).unwrap();
    let format = source.format();
    let model = Model::candide3();
    let mut calibrator = MeshCalibrator::for_video(model.clone(), &format).unwrap();
    let cal = calibrator.calibrate(&frames[0]).unwrap().unwrap();
    let mut face = Vec::new();
    for rate in [300.0, 2000.0] {
        let (mut session, mut bytes) = EncodeSession::new(
            SessionSetup {
                model: model.clone(),
                format,
                camera: cal.camera,
                calibration: cal.state.clone(),
                frame_count: source.frame_count(),
            },
            EncodeSettings {
                bitrate_bps: rate,
                ..EncodeSettings::default()
            },
        )
        .unwrap();
        for f in &frames {
            bytes.extend(session.push_frame(f).unwrap().bytes);
        }
        let (tail, stats) = session.finish().unwrap();
        bytes.extend(tail);
        assert_eq!(stats.frames, 120);
        assert_eq!(stats.window_violations, 0, "{rate}: {stats:?}");
        assert!(
            stats.max_window_bits as f64 <= 1.1 * rate * 2.0,
            "{stats:?}"
        );
        assert!(
            stats.parameter_bitrate_bps > 0.8 * rate && stats.parameter_bitrate_bps < 1.1 * rate,
            "{rate}: {}",
            stats.parameter_bitrate_bps
        );
        let d = decode_bytes(&bytes, 4096);
        assert_eq!(d.frames.len(), 120);
        let mut meter = QualityMeter::new(FrameFormat::new(128.0 / 117.0, format.siting)).unwrap();
        for (k, (a, b)) in d.frames.iter().zip(&frames).enumerate() {
            meter.add(k as u64, a, b).unwrap();
        }
        let q = meter.summary();
        let (f, hold) = (q.face_psnr_db.unwrap(), q.hold_face_psnr_db.unwrap());
        eprintln!(
            "{rate} bit/s: {stats:?}\n  face {f:.2} dB (still picture {hold:.2}), frame {:.2} dB",
            q.frame_psnr_db
        );
        assert!(f > hold + 0.5, "{rate}: face {f:.2} vs still {hold:.2}");
        face.push(f);
    }
    assert!(
        face[1] >= face[0] - 0.1,
        "more bits must not look worse: {face:?}"
    );
}
