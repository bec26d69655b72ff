//! Quantiser steps from the calibrated face (the header's table, SPEC.md §5.1).
//!
//! A parameter error δ moves the face's pixels by J·δ, and adds about |∇I|²·|J·δ|² to
//! the squared error of each pixel. With the same step *image motion* for every
//! parameter, measured as the RMS over the face's area rather than at one vertex, each
//! step costs about the same face-region MSE, and the rate controller's distortion
//! (errors in steps, squared) becomes a proxy of the face MSE: bits go where PSNR gains.
//! A jaw or brow unit moves a small part of the face and gets a coarser step than a
//! head turn, which moves all of it.
//!
//! Measured against the fixed table of earlier streams (one step ≈ 0.03 pel at one
//! vertex), at 300 bit/s: face PSNR +0.9 to +2.0 dB on the four test sequences, at
//! 1000 bit/s +0.1 dB. Weighting the motion by the reference's gradients was
//! tried and was no better overall (±0.5 dB by sequence): at these rates the errors are
//! pixels, where a gradient (linear) model of the cost no longer holds.

use crate::EncoderError;
use candide::{Auv, Camera, FaceState, Frame, Model, ShapedFace};
use facecodec_protocol::{Header, QuantTable, POSE_COUNT};
use facecodec_synthesis::Synthesizer;

/// RMS image motion of one base step (pels, at QCIF width; scaled with the frame): the
/// fine end of the knob range.
pub const STEP_MOTION_QCIF_PELS: f64 = 0.02;

/// RMS image motion (pels per unit) of each coded parameter over the face's projected
/// area: θh θv θr th tv tr, then `units`.
pub fn face_motion_rms(
    model: &Model,
    camera: &Camera,
    state: &FaceState,
    units: &[Auv],
) -> Result<Vec<f64>, EncoderError> {
    let face = ShapedFace::new(model, &state.shape)?;
    let points = face.project_state(camera, state)?;
    let positions: Vec<usize> = units
        .iter()
        .map(|&u| {
            model
                .auv_position(u)
                .ok_or(EncoderError::MissingUnit(u.name()))
        })
        .collect::<Result<_, _>>()?;
    // Per vertex, the squared image motion of each parameter.
    let squared = (0..points.len())
        .map(|v| {
            let j = face.jacobian(camera, &state.pose, &state.animation, v, &positions)?;
            Ok(j.pose
                .iter()
                .chain(&j.units)
                .map(|c| c.length_squared())
                .collect())
        })
        .collect::<Result<Vec<Vec<f64>>, EncoderError>>()?;
    let mut energy = vec![0.0; 6 + units.len()];
    let mut area_sum = 0.0;
    for face in &model.faces {
        let [a, b, c] = face.map(|v| v as usize);
        let (Some(pa), Some(pb), Some(pc)) = (points.get(a), points.get(b), points.get(c)) else {
            continue;
        };
        let area = 0.5
            * (pb.position - pa.position)
                .perp_dot(pc.position - pa.position)
                .abs();
        if !area.is_finite() {
            continue;
        }
        area_sum += area;
        for v in [a, b, c] {
            for (e, m) in energy.iter_mut().zip(&squared[v]) {
                *e += area * m / 3.0;
            }
        }
    }
    Ok(energy
        .iter()
        .map(|e| (e / area_sum.max(1e-9)).sqrt())
        .collect())
}

/// The table whose base step moves the face by [`STEP_MOTION_QCIF_PELS`] (scaled with
/// the width) RMS over its area, for every parameter; a parameter that moves nothing
/// visible gets the coarsest step the table allows.
pub fn equal_motion_table(
    model: &Model,
    camera: &Camera,
    state: &FaceState,
    units: &[Auv],
    width: u32,
) -> Result<QuantTable, EncoderError> {
    let target = STEP_MOTION_QCIF_PELS * width.max(1) as f64 / 176.0;
    let motion = face_motion_rms(model, camera, state, units)?;
    let mut table = QuantTable::default_for(width, units.len());
    table.base_steps = motion
        .iter()
        .map(|&m| {
            let step = if m > 1e-9 { target / m } else { 1.0 };
            step.clamp(1e-6, 1.0) as f32
        })
        .collect();
    Ok(table)
}

/// Below this much closing left before its bound (units) the pictures are not measured.
const MIN_MEASURED_CLOSING: f64 = 0.25;

/// Gives the eyes-closed unit the step that costs what one step of a head's shift
/// costs, measured on pictures: SPEC §4.10 draws a closing lid as lid skin over a dark
/// eye, a change of the picture that the unit's vertex motion (a few pels over a tenth
/// of the face) understates by up to three times on a face with dark eyes. Rendered
/// from `reference` as a 1.5 decoder draws it, one unit of the eyes closing changes
/// the luma by as much squared error as a shift of the whole face by `e` pels RMS, a
/// pel right and a pel down standing for the texture's gradients; the base step is
/// [`STEP_MOTION_QCIF_PELS`] (scaled with the width) over `e`. Measured on the six
/// shared sequences: 0.33 to 0.97 times the motion's step (akiyo 0.33, carphone and
/// foreman 0.94-0.97); akiyo +0.45 dB at 300 bit/s. Never coarser than the motion's
/// step; headers before 1.5, and bases less than a quarter unit from shut, keep it.
pub fn weigh_closing_lids(
    model: &Model,
    header: &mut Header,
    reference: &Frame,
) -> Result<(), EncoderError> {
    let Some(k) = header
        .aus
        .iter()
        .position(|&u| u == Auv::EyesClosed)
        .map(|p| p + POSE_COUNT)
    else {
        return Ok(());
    };
    if header.minor_version < 5 {
        return Ok(());
    }
    let mut synth = Synthesizer::new(model.clone(), header)?;
    synth.set_texture(reference.clone())?;
    let base = header.base.clone();
    // The closing drawn: a base already partly closed leaves less than a unit before
    // the plausible bound (SPEC §5.5), and the pictures measure only that much.
    let closing = {
        let mut shut = base.clone();
        if let Some(v) = shut.get_mut(k) {
            *v += 1.0;
        }
        synth.drawn_state(&shut).auv(model, Auv::EyesClosed)
            - synth.drawn_state(&base).auv(model, Auv::EyesClosed)
    };
    if closing.is_nan() || closing <= MIN_MEASURED_CLOSING {
        return Ok(());
    }
    let neutral = synth.render(&base)?;
    let mut squared_change = |parameter: usize, delta: f32| -> Result<f64, EncoderError> {
        let mut x = base.clone();
        if let Some(v) = x.get_mut(parameter) {
            *v += delta;
        }
        let picture = synth.render(&x)?;
        Ok(neutral
            .y
            .data
            .iter()
            .zip(&picture.y.data)
            .map(|(&a, &b)| (f64::from(a) - f64::from(b)).powi(2))
            .sum())
    };
    // th and tv, the shifts right and down (pels).
    let shift = 0.5 * (squared_change(3, 1.0)? + squared_change(4, 1.0)?);
    let closed = squared_change(k, 1.0)?;
    if !(shift > 0.0 && closed > 0.0) {
        return Ok(());
    }
    let equivalent_pels = (closed / shift).sqrt() / closing;
    let target = STEP_MOTION_QCIF_PELS * header.width.max(1) as f64 / 176.0;
    if let Some(step) = header.quant.base_steps.get_mut(k) {
        // Never coarser than the motion's: a closing the reference hardly shows (its
        // eyes shut, or too small to see) still moves the lids.
        let rendered = (target / equivalent_pels).clamp(1e-6, 1.0) as f32;
        *step = step.min(rendered);
    }
    Ok(())
}
