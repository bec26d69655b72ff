//! The header's quantiser steps: one step of every parameter costs about the same.

use candide::synthetic::SyntheticConfig;
use candide::FaceState;
use candide::{Auv, Frame, Model, ShapedFace};
use facecodec_encoder::quantiser::{equal_motion_table, weigh_closing_lids, STEP_MOTION_QCIF_PELS};
use facecodec_encoder::{build_header, EncoderConfig};
use facecodec_protocol::Header;
use facecodec_synthesis::Synthesizer;
use facecodec_video::VideoFormat;

/// Adds `d` to coded parameter `k` (θh θv θr th tv tr, then `units`) of `state`.
fn add_to_parameter(model: &Model, state: &mut FaceState, units: &[Auv], k: usize, d: f64) {
    match k {
        0..=2 => state.pose.rotation[k] += d,
        3..=5 => state.pose.translation[k - 3] += d,
        _ => {
            let u = units[k - 6];
            let v = state.auv(model, u);
            state.set_auv(model, u, v + d);
        }
    }
}
use facecodec_tests::synth::{generate, SyntheticSequence};

/// The synthetic portrait at QCIF, two frames.
fn portrait(model: &Model) -> SyntheticSequence {
    generate(
        model,
        176,
        144,
        &SyntheticConfig {
            frames: 2,
            ..Default::default()
        },
    )
    .expect("synthetic")
}

#[test]
fn one_step_moves_the_face_by_the_same_rms_distance_for_every_parameter() {
    let model = Model::candide3();
    let seq = portrait(&model);
    let (camera, state) = (seq.truth.camera, seq.truth.states[0].clone());
    let units = Auv::TRACKED;
    let table = equal_motion_table(&model, &camera, &state, &units, 176).unwrap();
    let face = ShapedFace::new(&model, &state.shape).unwrap();
    let before = face.project_state(&camera, &state).unwrap();
    for (k, &step) in table.base_steps.iter().enumerate() {
        let mut moved = state.clone();
        add_to_parameter(&model, &mut moved, &units, k, step as f64);
        let after = face.project_state(&camera, &moved).unwrap();
        // Area-weighted RMS of the vertex motion, as the table defines it.
        let (mut sum, mut area_sum) = (0.0, 0.0);
        for f in &model.faces {
            let [a, b, c] = f.map(|v| v as usize);
            let area = 0.5
                * (before[b].position - before[a].position)
                    .perp_dot(before[c].position - before[a].position)
                    .abs();
            area_sum += area;
            for v in [a, b, c] {
                sum += area * (after[v].position - before[v].position).length_squared() / 3.0;
            }
        }
        let rms = (sum / area_sum).sqrt();
        println!("parameter {k}: step {step:.5}, RMS motion {rms:.4} pel");
        assert!(
            (rms / STEP_MOTION_QCIF_PELS - 1.0).abs() < 0.05,
            "parameter {k}: one step moves the face {rms:.4} pel RMS, not {STEP_MOTION_QCIF_PELS}"
        );
    }
}

/// The portrait's header, its eyes-closed step by the unit's motion, and that unit's
/// place in the parameter vector.
fn portrait_header(reference: &Frame) -> (Model, Header, f32, usize) {
    let model = Model::candide3();
    let seq = portrait(&model);
    let (camera, state) = (seq.truth.camera, seq.truth.states[0].clone());
    let config = EncoderConfig::new(VideoFormat::new(176, 144, (30, 1)));
    let header = build_header(&model, &config, &camera, &state, reference).unwrap();
    let motion = equal_motion_table(&model, &camera, &state, &config.units, 176).unwrap();
    let k = 6 + config
        .units
        .iter()
        .position(|&u| u == Auv::EyesClosed)
        .unwrap();
    (model, header, motion.base_steps[k], k)
}

fn portrait_frame() -> Frame {
    portrait(&Model::candide3()).frames.remove(0)
}

/// The luma of `frame` flattened to its mean over the eyes' box (the eyes-closed
/// unit's vertices at the header's base state, 4 pels around them).
fn without_eyes(model: &Model, header: &Header, frame: &Frame) -> Frame {
    let synth = Synthesizer::new(model.clone(), header).unwrap();
    let state = synth.state(&header.base);
    let face = ShapedFace::new(model, &state.shape).unwrap();
    let points = face.project_state(&header.camera, &state).unwrap();
    let unit = &model.animation_units[model.auv_position(Auv::EyesClosed).unwrap()];
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for &(v, _) in &unit.displacements {
        let p = points[v as usize].position;
        (x0, y0, x1, y1) = (x0.min(p.x), y0.min(p.y), x1.max(p.x), y1.max(p.y));
    }
    let (x0, y0, x1, y1) = (
        (x0 - 4.0) as usize,
        (y0 - 4.0) as usize,
        (x1 + 4.0) as usize,
        (y1 + 4.0) as usize,
    );
    let mut out = frame.clone();
    let w = frame.y.width;
    let (mut sum, mut n) = (0u64, 0u64);
    for y in y0..=y1 {
        for x in x0..=x1 {
            sum += u64::from(frame.y.data[y * w + x]);
            n += 1;
        }
    }
    let mean = (sum / n.max(1)) as u8;
    for y in y0..=y1 {
        out.y.data[y * w + x0..=y * w + x1].fill(mean);
    }
    out
}

#[test]
fn the_eyes_closing_gets_the_step_of_what_it_draws() {
    let reference = portrait_frame();
    let (model, header, motion_step, k) = portrait_header(&reference);
    let dark_eyes = header.quant.base_steps[k];
    println!("eyes closed: step {dark_eyes:.4} (by its motion {motion_step:.4})");
    // Dark eyes under bright lids: closing them changes the picture more than the
    // lids' motion says, so the step is finer.
    assert!(
        dark_eyes < 0.8 * motion_step,
        "step {dark_eyes} against the motion's {motion_step}"
    );
    // The same face with nothing to see where the eyes are: closing them draws nothing,
    // and the step is the motion's again.
    let flat = without_eyes(&model, &header, &reference);
    let (_, flat_header, _, _) = portrait_header(&flat);
    let no_eyes = flat_header.quant.base_steps[k];
    println!("without eyes: step {no_eyes:.4}");
    assert_eq!(no_eyes, motion_step);
    // Every other parameter keeps its motion's step.
    let model_camera_state = portrait(&model);
    let motion = equal_motion_table(
        &model,
        &model_camera_state.truth.camera,
        &model_camera_state.truth.states[0],
        &header.aus,
        176,
    )
    .unwrap();
    for (j, (&a, &m)) in header
        .quant
        .base_steps
        .iter()
        .zip(&motion.base_steps)
        .enumerate()
    {
        if j != k {
            assert_eq!(a, m, "parameter {j}");
        }
    }
}

#[test]
fn a_stream_before_the_closing_lids_keeps_the_motions_step() {
    let reference = portrait_frame();
    let (model, mut header, motion_step, k) = portrait_header(&reference);
    header.minor_version = 4;
    header.quant.predictor_alpha8 = 4;
    header.quant.base_steps[k] = motion_step;
    weigh_closing_lids(&model, &mut header, &reference).unwrap();
    assert_eq!(header.quant.base_steps[k], motion_step);
}

#[test]
fn eyes_shut_in_the_reference_keep_the_motions_step() {
    let reference = portrait_frame();
    let (model, mut header, motion_step, k) = portrait_header(&reference);
    // The calibrated base already shut: no closing is left to measure.
    header.base[k] = 1.0;
    header.quant.base_steps[k] = motion_step;
    weigh_closing_lids(&model, &mut header, &reference).unwrap();
    assert_eq!(header.quant.base_steps[k], motion_step);
    // Half shut: half a unit is measured, and scaled to one.
    header.base[k] = 0.5;
    weigh_closing_lids(&model, &mut header, &reference).unwrap();
    let half = header.quant.base_steps[k];
    assert!(half < motion_step, "{half} against {motion_step}");
}
