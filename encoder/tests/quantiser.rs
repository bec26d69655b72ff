//! The header's quantiser steps: one step of every parameter costs about the same.

use candide::synthetic::SyntheticConfig;
use candide::FaceState;
use candide::{Auv, Model, ShapedFace};
use facecodec_encoder::quantiser::{equal_motion_table, STEP_MOTION_QCIF_PELS};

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
use facecodec_tests::synth::generate;

#[test]
fn one_step_moves_the_face_by_the_same_rms_distance_for_every_parameter() {
    let model = Model::candide3();
    let seq = generate(
        &model,
        176,
        144,
        &SyntheticConfig {
            frames: 2,
            ..Default::default()
        },
    )
    .expect("synthetic");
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
