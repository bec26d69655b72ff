//! The parameter vector (SPEC §4.1): θh, θv, θr (radians), th, tv, tr (pels), then the
//! AU values in the order of the stream's AU set. Its one home: the encoder builds it
//! here and the decoder inverts it here.

use candide::{Auv, FaceState, Model, Pose};
use facecodec_protocol::POSE_COUNT;

/// θh θv θr th tv tr, then the units' values.
pub fn parameter_vector(model: &Model, state: &FaceState, units: &[Auv]) -> Vec<f32> {
    let mut x: Vec<f32> = state.pose.to_array().iter().map(|&v| v as f32).collect();
    x.extend(units.iter().map(|&u| state.auv(model, u) as f32));
    x
}

/// The state of a parameter vector with a person's `shape` and the model `scale`: AUs
/// outside `units` are zero (missing values count as zero).
pub fn state_from_parameters(
    model: &Model,
    values: &[f32],
    units: &[Auv],
    shape: &[f64],
    scale: f64,
) -> FaceState {
    let mut pose = [0.0f64; POSE_COUNT];
    for (p, v) in pose.iter_mut().zip(values) {
        *p = *v as f64;
    }
    let mut state = FaceState::neutral(model, Pose::from_array(pose, scale));
    state.shape = shape.to_vec();
    for (&auv, &v) in units.iter().zip(values.iter().skip(POSE_COUNT)) {
        state.set_auv(model, auv, v as f64);
    }
    state
}

/// `state` restricted to the coded units: AUs that are not sent are zero on both sides,
/// so the decoder's picture of the reference is the encoder's.
pub fn coded_state(model: &Model, state: &FaceState, units: &[Auv]) -> FaceState {
    let mut s = state.clone();
    s.animation.iter_mut().for_each(|a| *a = 0.0);
    for &u in units {
        s.set_auv(model, u, state.auv(model, u));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    #[test]
    fn vector_and_state_invert_each_other() {
        let model = Model::candide3();
        let units = Auv::TRACKED;
        let mut state = FaceState::neutral(
            &model,
            Pose {
                rotation: DVec3::new(0.1, -0.2, 0.05),
                translation: DVec3::new(3.0, -4.0, 12.5),
                scale: 61.0,
            },
        );
        state.shape = (0..model.shape_units.len())
            .map(|k| k as f64 * 0.01)
            .collect();
        for (k, &u) in units.iter().enumerate() {
            state.set_auv(&model, u, 0.1 * k as f64 - 0.2);
        }
        let x = parameter_vector(&model, &state, &units);
        assert_eq!(x.len(), POSE_COUNT + units.len());
        let back = state_from_parameters(&model, &x, &units, &state.shape, 61.0);
        assert_eq!(parameter_vector(&model, &back, &units), x);
        assert_eq!(back.shape, state.shape);
        assert_eq!(back.pose.scale, 61.0);
        // Units outside the set are not carried.
        let coded = coded_state(&model, &state, &units[..2]);
        assert_eq!(coded.auv(&model, units[2]), 0.0);
        assert_eq!(coded.auv(&model, units[1]), state.auv(&model, units[1]));
    }
}
