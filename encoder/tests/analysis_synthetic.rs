//! Motion analysis against exact ground truth on a synthetic sequence.

use candide::synthetic::SyntheticConfig;
use candide::{Auv, Frame, Model};
use facecodec_encoder::analysis::{
    estimator, AnalysisSetup, EstimatorKind, FrameAnalysis, MotionEstimator, TrackingEvent,
};
use facecodec_encoder::analysis::{DenseEstimator, DenseOptions};
use facecodec_tests::synth::{generate, SyntheticSequence};

/// The acceptance sequence: the generator's defaults (90 QCIF frames, 4x supersampled,
/// rotations to ±20°, all 8 tracked AUs sweeping 0..0.8), seed 1.
fn sequence(model: &Model) -> SyntheticSequence {
    let config = SyntheticConfig::default();
    generate(model, 176, 144, &config).expect("synthetic sequence")
}

fn setup(model: &Model, seq: &SyntheticSequence, units: &[Auv]) -> AnalysisSetup {
    AnalysisSetup {
        model: model.clone(),
        camera: seq.truth.camera,
        reference: seq.frames[0].clone(),
        calibration: seq.truth.base.clone(),
        units: units.to_vec(),
    }
}

fn run(
    kind: EstimatorKind,
    model: &Model,
    seq: &SyntheticSequence,
    units: &[Auv],
) -> Vec<FrameAnalysis> {
    let mut est = estimator(kind, setup(model, seq, units)).unwrap();
    seq.frames.iter().map(|f| est.analyse(f).unwrap()).collect()
}

fn mean_error(values: impl Iterator<Item = (f64, f64)>) -> f64 {
    let v: Vec<f64> = values.map(|(a, b)| (a - b).abs()).collect();
    v.iter().sum::<f64>() / v.len() as f64
}

/// Mean rotation error (degrees, over the 3 axes) and the mean error of each AU,
/// each printed beside the "no motion, neutral face" answer.
fn dense_errors(model: &Model, seq: &SyntheticSequence) -> (f64, Vec<(Auv, f64)>) {
    dense_errors_with(model, seq, DenseOptions::default())
}

fn dense_errors_with(
    model: &Model,
    seq: &SyntheticSequence,
    options: DenseOptions,
) -> (f64, Vec<(Auv, f64)>) {
    let mut est = DenseEstimator::new(setup(model, seq, &Auv::TRACKED), options).unwrap();
    let results: Vec<FrameAnalysis> = seq.frames.iter().map(|f| est.analyse(f).unwrap()).collect();
    assert!(
        results.iter().all(|r| r.event.is_none()),
        "no tracking loss on a clean sequence"
    );
    let mut rotation = 0.0;
    for axis in 0..3 {
        let err = mean_error(results.iter().zip(&seq.truth.states).map(|(r, t)| {
            (
                r.state.pose.rotation[axis].to_degrees(),
                t.pose.rotation[axis].to_degrees(),
            )
        }));
        let neutral = mean_error(seq.truth.states.iter().map(|t| {
            (
                seq.truth.base.pose.rotation[axis].to_degrees(),
                t.pose.rotation[axis].to_degrees(),
            )
        }));
        println!("rotation {axis}: mean error {err:.3}° (no motion: {neutral:.3}°)");
        rotation += err / 3.0;
    }
    let units = Auv::TRACKED
        .iter()
        .map(|&auv| {
            let err = mean_error(
                results
                    .iter()
                    .zip(&seq.truth.states)
                    .map(|(r, t)| (r.state.auv(model, auv), t.auv(model, auv))),
            );
            let neutral = mean_error(seq.truth.states.iter().map(|t| (0.0, t.auv(model, auv))));
            println!(
                "{}: mean error {err:.4} (neutral answer: {neutral:.4})",
                auv.name()
            );
            (auv, err)
        })
        .collect();
    (rotation, units)
}

fn assert_targets(rotation: f64, units: &[(Auv, f64)], skip: &[Auv]) {
    assert!(
        rotation < 0.3,
        "mean rotation error {rotation:.3}° (target < 0.3°)"
    );
    for &(auv, err) in units.iter().filter(|(auv, _)| !skip.contains(auv)) {
        assert!(
            err < 0.03,
            "{}: mean AU error {err:.4} (target < 0.03)",
            auv.name()
        );
    }
}

#[test]
fn dense_estimator_meets_the_targets_on_synthetic_truth() {
    let model = Model::candide3();
    let (rotation, units) = dense_errors(&model, &sequence(&model));
    // Every AU, the eyelid pair included: at QCIF it moves the lid by about 3 pixels per
    // unit, which the anti-aliased eye boxes of the dense estimator resolve.
    assert_targets(rotation, &units, &[]);
}

#[test]
fn dense_estimator_meets_every_au_target_at_cif() {
    let model = Model::candide3();
    let config = SyntheticConfig::default();
    let seq = generate(&model, 352, 288, &config).expect("synthetic sequence");
    let (rotation, units) = dense_errors(&model, &seq);
    assert_targets(rotation, &units, &[]);
}

#[test]
fn dense_estimator_is_exact_when_the_generator_renders_like_the_decoder() {
    // Without anti-aliasing the generator draws exactly the model the analysis
    // inverts, so what is left is the estimator's own error. Its camera point-samples,
    // so the estimator's model of an area-integrating camera is turned off to match.
    let model = Model::candide3();
    let config = SyntheticConfig {
        supersample: 1,
        ..SyntheticConfig::default()
    };
    let seq = generate(&model, 176, 144, &config).expect("synthetic sequence");
    let options = DenseOptions {
        area_sampling: false,
        ..DenseOptions::default()
    };
    let (rotation, units) = dense_errors_with(&model, &seq, options);
    assert!(rotation < 0.03, "mean rotation error {rotation:.4}°");
    assert_targets(rotation, &units, &[]);
}

#[test]
fn paper_estimator_tracks_better_than_no_motion() {
    let model = Model::candide3();
    let seq = sequence(&model);
    let results = run(EstimatorKind::Paper, &model, &seq, &Auv::PAPER);
    // The roll about the optical axis is the paper estimator's easiest parameter.
    let err = mean_error(
        results
            .iter()
            .zip(&seq.truth.states)
            .map(|(r, t)| (r.state.pose.rotation.z, t.pose.rotation.z)),
    );
    let neutral = mean_error(
        seq.truth
            .states
            .iter()
            .map(|t| (seq.truth.base.pose.rotation.z, t.pose.rotation.z)),
    );
    println!(
        "paper: roll error {:.3}° vs no motion {:.3}°",
        err.to_degrees(),
        neutral.to_degrees()
    );
    assert!(err < neutral / 3.0);
}

#[test]
fn a_frame_without_the_face_is_reported_as_loss() {
    let model = Model::candide3();
    let seq = sequence(&model);
    for kind in [EstimatorKind::Dense, EstimatorKind::Paper] {
        let setup = AnalysisSetup {
            model: model.clone(),
            camera: seq.truth.camera,
            reference: seq.frames[0].clone(),
            calibration: seq.truth.base.clone(),
            units: Auv::TRACKED.to_vec(),
        };
        let mut est = estimator(kind, setup).unwrap();
        assert!(est.analyse(&seq.frames[0]).unwrap().event.is_none());
        // Noise where the face was: nothing the model can explain.
        let mut noise = Frame::filled(176, 144, 128, 128, 128);
        let mut state = 1u32;
        for v in noise.y.data.iter_mut() {
            state = state.wrapping_mul(1664525).wrapping_add(1013904223);
            *v = (state >> 24) as u8;
        }
        let lost = (0..3).any(|_| est.analyse(&noise).unwrap().event.is_some());
        assert!(lost, "{kind:?} did not report loss");
        let wrong_size = Frame::filled(64, 64, 0, 128, 128);
        assert!(est.analyse(&wrong_size).is_err());
    }
    let _ = TrackingEvent::FaceLeftFrame {
        visible_fraction: 0.0,
    };
}

/// However many sparse first iterations are asked for, the finest level's last one sees
/// every pixel (and the eye boxes): asking for more than there are iterations is asking
/// for all but the last, frame for frame the same analysis.
#[test]
fn the_last_finest_iteration_is_never_sparse() {
    let model = Model::candide3();
    let seq = sequence(&model);
    let analyse = |sparse_iterations_fine: usize| -> Vec<String> {
        let options = DenseOptions {
            sparse_iterations_fine,
            // Every pixel of the finest level (the sparse steps apply only there).
            max_samples: 100_000,
            ..DenseOptions::default()
        };
        let mut est = DenseEstimator::new(setup(&model, &seq, &Auv::TRACKED), options).unwrap();
        assert!(
            est.sample_counts()[0] > 3000,
            "the finest level at stride 1"
        );
        seq.frames
            .iter()
            .take(20)
            .map(|f| format!("{:?}", est.analyse(f).unwrap()))
            .collect()
    };
    let fine = DenseOptions::default().iterations_fine;
    assert!(fine >= 2, "a sparse and a full iteration");
    let all_but_last = analyse(fine - 1);
    assert!(
        analyse(fine + 6) == all_but_last,
        "more sparse steps than iterations"
    );
    // The sparse steps do change the analysis (so the comparison above means something).
    assert!(analyse(0) != all_but_last, "sparse steps had no effect");
}

/// A sparse finest step that moves the face by less than `sparse_stop_motion` hands over
/// to the last, full step at once: with every sparse step stopping, four finest
/// iterations are one sparse and one full step, frame for frame.
#[test]
fn a_sparse_step_that_barely_moves_hands_over_to_the_full_one() {
    let model = Model::candide3();
    let seq = sequence(&model);
    let analyse = |iterations_fine: usize, sparse_stop_motion: f64| -> Vec<String> {
        let options = DenseOptions {
            iterations_fine,
            sparse_iterations_fine: 3,
            sparse_stop_motion,
            // Every pixel of the finest level (the sparse steps apply only there).
            max_samples: 100_000,
            ..DenseOptions::default()
        };
        let mut est = DenseEstimator::new(setup(&model, &seq, &Auv::TRACKED), options).unwrap();
        seq.frames
            .iter()
            .take(20)
            .map(|f| format!("{:?}", est.analyse(f).unwrap()))
            .collect()
    };
    let always_stopping = analyse(4, f64::INFINITY);
    assert!(
        always_stopping == analyse(2, 0.0),
        "a stopping sparse step is followed by the last step alone"
    );
    // Never stopping runs all three sparse steps: another analysis.
    assert!(analyse(4, 0.0) != always_stopping, "the stop had no effect");
}
