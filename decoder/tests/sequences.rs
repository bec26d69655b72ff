//! The recorded sequences of ../shared (ignored without it): the whole pipeline with the
//! automatic calibration, at the ends of the design range.

mod common;

use candide::Model;
use common::decode_bytes;
use facecodec_encoder::{Encoder, EncoderConfig};
use facecodec_quality::QualityMeter;
use facecodec_video::read_all;

#[test]
#[ignore = "needs ../shared"]
fn carphone_at_300_and_2000_bit_per_second() {
    let Some(path) = facecodec_tests::shared_sequence("carphone_qcif.y4m") else {
        panic!("../shared/data/sequences/carphone_qcif.y4m is missing (set FACECODEC_SHARED)");
    };
    let (format, frames) = read_all(&path).unwrap();
    let model = Model::candide3();
    let mut face = Vec::new();
    for rate in [300.0, 2000.0] {
        // The whole library pipeline: automatic calibration on the first frame.
        let mut config = EncoderConfig::new(format);
        config.bitrate_bps = rate;
        config.frame_count = Some(frames.len() as u64);
        let mut encoder = Encoder::new(model.clone(), config).unwrap();
        let mut bytes = facecodec_protocol::signature().to_vec();
        for f in &frames {
            encoder.send_frame(f.clone()).unwrap();
            while let Some(p) = encoder.receive_packet() {
                bytes.extend(p.data);
            }
        }
        let stats = encoder.flush().unwrap();
        while let Some(p) = encoder.receive_packet() {
            bytes.extend(p.data);
        }
        assert_eq!(stats.frames, 120);
        assert_eq!(stats.window_violations, 0, "{rate}: {stats:?}");
        assert!(
            stats.max_window_bits as f64 <= 1.1 * rate * 2.0,
            "{stats:?}"
        );
        // The parameters' own target: the rate less the texture patches' share (SPEC
        // §6.2), whose 2-s cap the stats report; every byte within the 10-s rule.
        let parameter_target = stats.window_limit_bits / (1.1 * 2.0);
        assert!(parameter_target <= rate, "{stats:?}");
        assert!(
            stats.parameter_bitrate_bps > 0.8 * parameter_target
                && stats.parameter_bitrate_bps < 1.1 * parameter_target,
            "{rate}: {} for {parameter_target}",
            stats.parameter_bitrate_bps
        );
        assert_eq!(stats.window_10s_violations, 0, "{rate}: {stats:?}");
        assert!(stats.max_window_10s_bits as f64 <= 1.1 * rate * 10.0);
        let d = decode_bytes(&bytes, 4096);
        assert_eq!(d.frames.len(), 120);
        let mut meter = QualityMeter::new(&format).unwrap();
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
