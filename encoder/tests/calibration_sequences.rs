//! Calibration on the recorded sequences in ../shared (ignored without them).

use candide::{Frame, Model};
use facecodec_encoder::calibration::{
    Calibration, CalibrationEvent, CalibrationMachine, Calibrator, CalibratorOptions,
    MeshCalibrator, ReinitOptions,
};
use facecodec_tests::shared_sequence;
use facecodec_video::{read_all, VideoFormat};

const SEQUENCES: [&str; 4] = [
    "carphone_qcif.y4m",
    "miss_am_qcif.y4m",
    "akiyo_cif.y4m",
    "grid_bbaf2n.y4m",
];

fn load(name: &str) -> (VideoFormat, Vec<Frame>) {
    let path = shared_sequence(name)
        .unwrap_or_else(|| panic!("{name} not found: this test needs ../shared"));
    read_all(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn calibrator(format: VideoFormat) -> MeshCalibrator {
    MeshCalibrator::new(
        Model::candide3(),
        CalibratorOptions {
            format,
            ..CalibratorOptions::default()
        },
    )
    .unwrap_or_else(|e| panic!("loading the networks: {e}"))
}

fn calibrate(c: &mut MeshCalibrator, frame: &Frame, what: &str) -> Calibration {
    c.reset();
    match c.calibrate(frame) {
        Ok(Some(cal)) => cal,
        Ok(None) => panic!("{what}: no face"),
        Err(e) => panic!("{what}: {e}"),
    }
}

#[test]
#[ignore = "needs ../shared"]
fn every_sequence_calibrates_within_3_percent_of_iod_on_frame_0_and_a_late_frame() {
    for name in SEQUENCES {
        let (format, frames) = load(name);
        let mut cal = calibrator(format);
        let late = frames.len() * 4 / 5;
        for k in [0, late] {
            let c = calibrate(&mut cal, &frames[k], &format!("{name} frame {k}"));
            let e = &c.quality.error;
            println!(
                "{name} frame {k}: {:.1} ms, IOD {:.1} px, mean {:.2} % IOD (interior {:.2} %), \
                 max {:.2} % (v{}), face flag {:.3}",
                c.quality.elapsed_ms,
                e.iod_px,
                e.mean_percent,
                e.interior_mean_percent,
                e.max_percent,
                e.worst_vertex,
                c.quality.face_flag
            );
            assert!(
                e.mean_percent < 3.0,
                "{name} frame {k}: mean {:.2} % of IOD",
                e.mean_percent
            );
            assert!(c.quality.face_flag > 0.5);
        }
    }
}

#[test]
#[ignore = "needs ../shared"]
fn spliced_blank_frames_make_the_machine_wait_redetect_and_resume() {
    let (format, frames) = load("carphone_qcif.y4m");
    let (w, h) = (frames[0].width(), frames[0].height());
    let blank = Frame::filled(w, h, 16, 128, 128);
    // 3 blank, 5 face, 4 blank, 5 face.
    let mut clip: Vec<Option<&Frame>> = vec![None; 3];
    clip.extend(frames[..5].iter().map(Some));
    clip.extend([None; 4]);
    clip.extend(frames[5..10].iter().map(Some));
    let mut cal = calibrator(format);
    let mut machine = CalibrationMachine::new(ReinitOptions::default());
    let mut events = Vec::new();
    for (k, f) in clip.iter().enumerate() {
        let frame = f.unwrap_or(&blank);
        // Watch the face flag while calibrated (the encoder relies on analysis instead:
        // a mesh run every frame would cost 10 ms).
        if !machine.needs_calibration() {
            let flag = cal.face_flag(frame).unwrap_or_else(|e| panic!("{e}"));
            if let Some(e) = machine.on_face_flag(k as u64, flag) {
                events.push(e);
            }
        }
        events.push(
            machine
                .step(k as u64, frame, &mut cal)
                .unwrap_or_else(|e| panic!("{e}")),
        );
    }
    let kinds: Vec<String> = events
        .iter()
        .map(|e| match e {
            CalibrationEvent::WaitingForFace { .. } => "wait".to_string(),
            CalibrationEvent::Calibrated { .. } => "calibrated".to_string(),
            CalibrationEvent::Tracking { .. } => "track".to_string(),
            CalibrationEvent::Lost { .. } => "lost".to_string(),
            CalibrationEvent::Searching { .. } => "search".to_string(),
            CalibrationEvent::Recovered { .. } => "recovered".to_string(),
            CalibrationEvent::Recalibrated { needs_texture, .. } => {
                format!("recalibrated(texture={needs_texture})")
            }
        })
        .collect();
    println!("{kinds:?}");
    let expected: Vec<&str> = [
        vec!["wait"; 3],
        vec!["calibrated"],
        vec!["track"; 4],
        vec!["lost", "search", "search", "search", "search"],
        vec!["recalibrated(texture=false)"],
        vec!["track"; 4],
    ]
    .concat();
    assert_eq!(kinds, expected);
}

/// Pearson correlation of two series.
fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

#[test]
#[ignore = "needs ../shared"]
fn fitted_jaw_drop_follows_the_mouth_opening_on_carphone() {
    // Carphone opens the mouth wide several times: per frame, the fitted jaw-drop unit
    // must rise and fall with the gap between the inner lips (landmarks 13 and 14, in
    // IOD), i.e. the jaw vertices follow the picture's jaw.
    let (format, frames) = load("carphone_qcif.y4m");
    let model = Model::candide3();
    let jaw_position = model
        .auv_position(candide::Auv::JawDrop)
        .unwrap_or_else(|| panic!("no jaw drop unit"));
    let mut cal = calibrator(format);
    let (mut gaps, mut jaws) = (Vec::new(), Vec::new());
    for (k, frame) in frames.iter().enumerate() {
        let c = match cal.calibrate(frame) {
            Ok(Some(c)) => c,
            Ok(None) => panic!("carphone frame {k}: no face"),
            Err(e) => panic!("carphone frame {k}: {e}"),
        };
        let lm = &cal
            .last_observation()
            .unwrap_or_else(|| panic!("no observation"))
            .landmarks;
        gaps.push((lm[13] - lm[14]).truncate().length() / c.quality.error.iod_px);
        jaws.push(c.state.animation[jaw_position]);
    }
    let r = correlation(&gaps, &jaws);
    let range = |v: &[f64]| {
        v.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            - v.iter().cloned().fold(f64::INFINITY, f64::min)
    };
    println!(
        "carphone: jaw drop {:.2} .. range {:.2}, lip gap range {:.2} IOD, correlation {r:.3}",
        jaws.iter().cloned().fold(f64::INFINITY, f64::min),
        range(&jaws),
        range(&gaps)
    );
    assert!(range(&gaps) > 0.2, "carphone should open the mouth");
    assert!(r > 0.9, "fitted jaw vs lip gap correlation {r:.3}");
    assert!(range(&jaws) > 0.3, "fitted jaw range {:.2}", range(&jaws));
}
