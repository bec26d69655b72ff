//! Calibration on the committed synthetic generator (no ../shared needed): the fit is
//! compared with the TRUE Candide state the frame was rendered from.

use candide::synthetic::SyntheticConfig;
use candide::{Auv, FaceState, Frame, Model, ShapedFace};
use facecodec_encoder::calibration::{
    Calibration, CalibrationEvent, CalibrationMachine, Calibrator, CalibratorOptions,
    MeshCalibrator, ReinitOptions, MAPPING,
};
use facecodec_facemesh::face_oval_mask;
use facecodec_tests::synth::{generate, SyntheticSequence};
use glam::DVec2;

fn sequence(model: &Model) -> SyntheticSequence {
    let config = SyntheticConfig {
        frames: 30,
        supersample: 2,
        ..SyntheticConfig::default()
    };
    match generate(model, 176, 144, &config) {
        Ok(s) => s,
        Err(e) => panic!("synthetic generator failed: {e}"),
    }
}

fn calibrator(model: &Model) -> MeshCalibrator {
    match MeshCalibrator::new(model.clone(), CalibratorOptions::default()) {
        Ok(c) => c,
        Err(e) => panic!("loading the networks failed: {e}"),
    }
}

/// Candide's pupil centres: the means of the iris bounding-box corners.
fn true_iod(points: &[DVec2]) -> f64 {
    let mean = |v: [usize; 4]| v.iter().map(|&i| points[i]).sum::<DVec2>() / 4.0;
    (mean([67, 68, 71, 72]) - mean([69, 70, 73, 74])).length()
}

/// Mean distance of the mapped vertices of `fit` from the true ones, % of the true IOD;
/// and the same for the interior (not outline) vertices.
fn truth_error(model: &Model, calibration: &Calibration, truth: &FaceState) -> (f64, f64) {
    let project = |s: &FaceState| -> Vec<DVec2> {
        let face = ShapedFace::new(model, &s.shape).unwrap_or_else(|e| panic!("{e}"));
        face.project_positions(&calibration.camera, s)
            .unwrap_or_else(|e| panic!("{e}"))
    };
    let fitted = project(&calibration.state);
    let real = project(truth);
    let iod = true_iod(&real);
    let (mut all, mut interior, mut n_interior) = (0.0, 0.0, 0);
    for c in MAPPING {
        let d = (fitted[c.vertex as usize] - real[c.vertex as usize]).length() / iod * 100.0;
        all += d;
        if c.region != facecodec_encoder::calibration::Region::Outline {
            interior += d;
            n_interior += 1;
        }
    }
    (all / MAPPING.len() as f64, interior / n_interior as f64)
}

/// Mean distance (% of the landmark IOD) of the mapped vertices that the jaw-drop unit
/// moves from their landmark targets.
fn jaw_vertex_distance(model: &Model, c: &Calibration, landmarks: &[glam::DVec3]) -> f64 {
    let Some(unit) = model.auv_position(Auv::JawDrop) else {
        panic!("no jaw drop unit")
    };
    let moved: Vec<u16> = model.animation_units[unit]
        .displacements
        .iter()
        .map(|&(v, _)| v)
        .collect();
    let points = c.project(model).unwrap_or_else(|e| panic!("{e}"));
    let iod = facecodec_facemesh::topology::inter_ocular_distance(landmarks).unwrap_or(f64::NAN);
    let distances: Vec<f64> = MAPPING
        .iter()
        .filter(|m| moved.contains(&m.vertex))
        .filter_map(|m| {
            let t = facecodec_encoder::calibration::target(landmarks, m)?;
            Some((points[m.vertex as usize].position - t).length() / iod * 100.0)
        })
        .collect();
    assert!(
        distances.len() >= 8,
        "only {} jaw vertices mapped",
        distances.len()
    );
    distances.iter().sum::<f64>() / distances.len() as f64
}

fn calibrate(c: &mut MeshCalibrator, frame: &Frame) -> Calibration {
    c.reset();
    match c.calibrate(frame) {
        Ok(Some(cal)) => cal,
        Ok(None) => panic!("no face found in a synthetic frame"),
        Err(e) => panic!("calibration failed: {e}"),
    }
}

#[test]
fn synthetic_fit_is_near_the_true_vertices_with_the_jaw_vertices_on_the_jaw() {
    let model = Model::candide3();
    let seq = sequence(&model);
    let mut cal = calibrator(&model);
    let jaw = |s: &FaceState| s.auv(&model, Auv::JawDrop);
    // Frame 0 (the neutral base) and the frame with the widest-open jaw.
    let open = (0..seq.frames.len())
        .max_by(|&a, &b| jaw(&seq.truth.states[a]).total_cmp(&jaw(&seq.truth.states[b])))
        .unwrap_or(0);
    let mut figures = Vec::new();
    let mut jaw_distances = Vec::new();
    for k in [0, open] {
        let c = calibrate(&mut cal, &seq.frames[k]);
        let landmarks = cal
            .last_observation()
            .map(|o| o.landmarks.clone())
            .unwrap_or_default();
        let d = jaw_vertex_distance(&model, &c, &landmarks);
        println!("synthetic frame {k}: jaw-drop vertices {d:.2} % IOD from their landmarks");
        jaw_distances.push((k, d));
        let (all, interior) = truth_error(&model, &c, &seq.truth.states[k]);
        println!(
            "synthetic frame {k}: true jaw {:.2}, fitted {:.2}; vertices vs truth {all:.2} % IOD \
             (interior {interior:.2} %); vs landmarks {:.2} %; {:.1} ms",
            jaw(&seq.truth.states[k]),
            jaw(&c.state),
            c.quality.error.mean_percent,
            c.quality.elapsed_ms
        );
        figures.push((k, all, interior, c.quality.error.mean_percent));
    }
    for (k, all, interior, landmarks) in figures {
        // The truth's own frame-0 placement comes from 14 hand-picked points on a smiling
        // portrait with parted lips (jaw = 0 by construction), so part of this figure is
        // the truth's error, not the fit's: see the report of issue 3.
        assert!(
            all < 9.0,
            "frame {k}: mapped vertices {all:.2} % IOD from the truth"
        );
        assert!(
            interior < 8.0,
            "frame {k}: interior vertices {interior:.2} % IOD from the truth"
        );
        assert!(
            landmarks < 3.5,
            "frame {k}: {landmarks:.2} % IOD from the landmarks"
        );
    }
    let true_open = jaw(&seq.truth.states[open]);
    assert!(
        true_open > 0.4,
        "the trajectory should open the jaw (max {true_open:.2})"
    );
    // The vertices the jaw-drop unit moves sit on the lips and chin the mesh network
    // found, on the neutral and on the open-jaw frame, so animating the unit moves the
    // jaw of the picture.
    for (k, distance) in jaw_distances {
        assert!(
            distance < JAW_LIMIT,
            "frame {k}: jaw vertices {distance:.2} % IOD off"
        );
    }
}

/// Largest mean distance (% IOD) of the jaw-drop vertices from their landmarks.
const JAW_LIMIT: f64 = 4.0;

fn assert_close(a: &Calibration, b: &Calibration) {
    let values = |c: &Calibration| -> Vec<f64> {
        let p = &c.state.pose;
        let mut v = vec![
            p.scale,
            c.camera.fx,
            c.camera.fy,
            c.camera.d,
            c.quality.rms_px,
        ];
        v.extend(p.rotation.to_array());
        v.extend(p.translation.to_array());
        v.extend(&c.state.shape);
        v.extend(&c.state.animation);
        v
    };
    let (va, vb) = (values(a), values(b));
    assert_eq!(va.len(), vb.len());
    for (x, y) in va.iter().zip(&vb) {
        assert!((x - y).abs() <= 1e-12 * x.abs().max(1.0), "{x} vs {y}");
    }
    assert_eq!(a.model_fingerprint, b.model_fingerprint);
    assert_eq!(a.frame_size, b.frame_size);
}

#[test]
fn calibration_json_round_trips_and_checks_the_model() {
    let model = Model::candide3();
    let seq = sequence(&model);
    let mut cal = calibrator(&model);
    let c = calibrate(&mut cal, &seq.frames[0]);
    let text = c.to_json().unwrap_or_else(|e| panic!("{e}"));
    let back = Calibration::from_json(&text).unwrap_or_else(|e| panic!("{e}"));
    // serde_json may parse the last digit of an f64 one ULP off (without its
    // float_roundtrip feature): the values must agree to 1e-12.
    assert_close(&back, &c);
    assert!(back.check_model(&model).is_ok());
    let points = back.project(&model).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(points.len(), model.vertex_count());
    let mut other = back.clone();
    other.model_fingerprint = "0123456789abcdef".into();
    assert!(matches!(
        other.check_model(&model),
        Err(facecodec_encoder::EncoderError::ModelMismatch { .. })
    ));
    let dir = std::env::temp_dir().join(format!("facecodec-cal-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let path = dir.join("cal.json");
    c.write(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_close(
        &Calibration::read(&path, &model).unwrap_or_else(|e| panic!("{e}")),
        &c,
    );
    let _ = std::fs::remove_dir_all(&dir);
    assert!(Calibration::from_json("{\"format\": 1}").is_err());
}

#[test]
fn face_oval_mask_covers_the_true_face() {
    let model = Model::candide3();
    let seq = sequence(&model);
    let mut cal = calibrator(&model);
    calibrate(&mut cal, &seq.frames[0]);
    let landmarks = cal
        .last_observation()
        .map(|o| o.landmarks.clone())
        .unwrap_or_default();
    let (w, h) = (176, 144);
    let mask = face_oval_mask(&landmarks, w, h);
    let truth = &seq.truth.states[0];
    let face = ShapedFace::new(&model, &truth.shape).unwrap_or_else(|e| panic!("{e}"));
    let points = face
        .project_state(&seq.truth.camera, truth)
        .unwrap_or_else(|e| panic!("{e}"));
    let inside = |v: usize| {
        let p = points[v].position;
        mask[p.y.round() as usize * w + p.x.round() as usize] == 255
    };
    // Eye corners, nose tip, mouth corners, lips: inside; the frame corners: outside.
    for v in [20, 53, 23, 56, 5, 31, 64, 7, 8] {
        assert!(inside(v), "vertex {v} outside the face oval");
    }
    for (x, y) in [(0, 0), (w - 1, 0), (0, h - 1), (w - 1, h - 1)] {
        assert_eq!(mask[y * w + x], 0);
    }
    let area = mask.iter().filter(|&&m| m == 255).count();
    assert!(area > 1500 && area < w * h / 2, "face area {area} px");
}

#[test]
fn machine_waits_on_blank_frames_then_calibrates_loses_and_resumes() {
    let model = Model::candide3();
    let seq = sequence(&model);
    let mut cal = calibrator(&model);
    let blank = Frame::filled(176, 144, 120, 128, 128);
    let mut machine = CalibrationMachine::new(ReinitOptions::default());
    // Two blank frames: waiting, and saying so.
    for k in 0..2 {
        let e = machine
            .step(k, &blank, &mut cal)
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            e,
            CalibrationEvent::WaitingForFace {
                frame: k,
                frames_without_face: k as usize + 1
            }
        );
    }
    let e = machine
        .step(2, &seq.frames[0], &mut cal)
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        matches!(e, CalibrationEvent::Calibrated { frame: 2, .. }),
        "{e:?}"
    );
    // Tracking: the machine asks for nothing; the face flag stays high on a face.
    let e = machine
        .step(3, &seq.frames[1], &mut cal)
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(e, CalibrationEvent::Tracking { frame: 3 });
    let flag = cal
        .face_flag(&seq.frames[1])
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(machine.on_face_flag(3, flag), None);
    // A blank frame: the flag drops (or no face is found), the face is lost.
    let flag = cal.face_flag(&blank).unwrap_or_else(|e| panic!("{e}"));
    assert!(
        flag.is_none_or(|f| f < 0.5),
        "face flag {flag:?} on a blank frame"
    );
    assert!(matches!(
        machine.on_face_flag(4, flag),
        Some(CalibrationEvent::Lost { frame: 4, .. })
    ));
    let e = machine
        .step(5, &blank, &mut cal)
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        e,
        CalibrationEvent::Searching {
            frame: 5,
            frames_lost: 1
        }
    );
    // The face is back near the reference pose: re-fitted, no new texture needed.
    let e = machine
        .step(6, &seq.frames[1], &mut cal)
        .unwrap_or_else(|e| panic!("{e}"));
    match e {
        CalibrationEvent::Recalibrated {
            needs_texture,
            frames_lost,
            ..
        } => {
            assert!(!needs_texture, "frame 1 is close to the reference pose");
            assert_eq!(frames_lost, 1);
        }
        e => panic!("expected a re-calibration, got {e:?}"),
    }
    assert_eq!(
        machine.step(7, &seq.frames[2], &mut cal).ok(),
        Some(CalibrationEvent::Tracking { frame: 7 })
    );
}

/// The region a calibrator follows a state in (`MeshCalibrator::face_roi`, from the
/// Candide vertices) is the mesh's own tracking region for the same face: the same
/// centre, size and tilt within a tenth of the region, a quarter of its side and 3°.
#[test]
fn a_followed_state_s_region_is_the_mesh_s_region_of_that_face() {
    let model = Model::candide3();
    let (format, frames) =
        facecodec_video::read_all(facecodec_tests::fixture("carphone_clip_qcif.y4m")).unwrap();
    let mut c = MeshCalibrator::for_video(model, &format).unwrap();
    for frame in [&frames[0], &frames[29]] {
        c.reset();
        let fit = calibrate(&mut c, frame);
        let landmarks = &c.last_observation().expect("a face").landmarks;
        let mesh = facecodec_facemesh::Roi::from_landmarks(landmarks, &format).unwrap();
        let ours = c.face_roi(&fit.state, &fit.camera).expect("a region");
        println!("mesh {mesh:?}, Candide {ours:?}");
        assert!(
            (ours.centre - mesh.centre).length() < 0.1 * mesh.side,
            "{ours:?} against {mesh:?}"
        );
        assert!(
            (0.75..1.25).contains(&(ours.side / mesh.side)),
            "{ours:?} against {mesh:?}"
        );
        assert!(
            (ours.rotation - mesh.rotation).abs() < 3f64.to_radians(),
            "{ours:?} against {mesh:?}"
        );
    }
}
