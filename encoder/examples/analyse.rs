//! Runs motion analysis on a y4m sequence and reports what it found.
//!
//! With `--truth` (a synthetic sequence's ground-truth JSON) it starts from the true
//! frame-0 state and prints the error of each parameter beside the error of always
//! answering "no motion, neutral face". It always prints the re-synthesis PSNR
//! (renderer driven by the estimated, unquantised parameters, texture = frame 0).
//!
//!   cargo run --release -p facecodec-encoder --example analyse -- synth.y4m --truth synth.json

use candide::synthetic::GroundTruth;
use candide::{Auv, FaceState, Mask, Model, ShapedFace};
use facecodec_encoder::analysis::{estimator, AnalysisSetup, EstimatorKind, FrameAnalysis};
use facecodec_encoder::calibration::{Calibration, Calibrator, MeshCalibrator};
use facecodec_quality::QualityMeter;
use facecodec_synthesis::{parameter_vector, Synthesizer};
use facecodec_video::draw::{contact_sheet, mesh_overlay, upscale};
use facecodec_video::rgb::to_rgb;
use std::path::PathBuf;
use std::time::Instant;

struct Args {
    input: PathBuf,
    truth: Option<PathBuf>,
    calibration: Option<PathBuf>,
    estimator: EstimatorKind,
    csv: Option<PathBuf>,
    json: Option<PathBuf>,
    overlay: Option<PathBuf>,
    sheet: Option<PathBuf>,
    units: Vec<Auv>,
}

fn parse_args() -> Result<Args, String> {
    let mut it = std::env::args().skip(1);
    let mut args = Args {
        input: PathBuf::new(),
        truth: None,
        calibration: None,
        estimator: EstimatorKind::Dense,
        csv: None,
        json: None,
        overlay: None,
        sheet: None,
        units: Auv::TRACKED.to_vec(),
    };
    while let Some(a) = it.next() {
        let mut value = || it.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--truth" => args.truth = Some(value()?.into()),
            "--calibration" => args.calibration = Some(value()?.into()),
            "--csv" => args.csv = Some(value()?.into()),
            "--json" => args.json = Some(value()?.into()),
            "--overlay" => args.overlay = Some(value()?.into()),
            "--sheet" => args.sheet = Some(value()?.into()),
            "--estimator" => {
                args.estimator = match value()?.as_str() {
                    "paper" => EstimatorKind::Paper,
                    "dense" => EstimatorKind::Dense,
                    other => return Err(format!("unknown estimator {other}")),
                }
            }
            "--paper-units" => args.units = Auv::PAPER.to_vec(),
            other if !other.starts_with("--") => args.input = other.into(),
            other => return Err(format!("unknown option {other}")),
        }
    }
    if args.input.as_os_str().is_empty() {
        return Err("usage: analyse INPUT.y4m [--truth T.json | --calibration C.json] [--estimator dense|paper] [--csv F] [--json F] [--overlay DIR] [--sheet F.png] [--paper-units]".into());
    }
    Ok(args)
}

fn main() {
    if let Err(e) = run() {
        eprintln!("analyse: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = parse_args()?;
    let model = Model::candide3();
    let (info, frames) = facecodec_video::read_all(&args.input)?;
    let truth: Option<GroundTruth> = match &args.truth {
        Some(p) => Some(serde_json::from_slice(&std::fs::read(p)?)?),
        None => None,
    };
    let (camera, calibration): (candide::Camera, FaceState) = match (&truth, &args.calibration) {
        (Some(t), _) => (t.camera, t.base.clone()),
        (None, Some(p)) => {
            let c = Calibration::read(p, &model)?;
            (c.camera, c.state)
        }
        (None, None) => {
            // Automatic calibration on frame 0 (face detector + mesh + fit).
            let mut calibrator = MeshCalibrator::for_video(model.clone(), &info)?;
            let c = calibrator
                .calibrate(frames.first().ok_or("empty sequence")?)?
                .ok_or("no face found in frame 0")?;
            println!(
                "calibrated frame 0 automatically: {:.2} % IOD mean landmark distance, {:.1} ms",
                c.quality.error.mean_percent, c.quality.elapsed_ms
            );
            (c.camera, c.state)
        }
    };
    let reference = frames.first().ok_or("empty sequence")?.clone();
    let setup = AnalysisSetup {
        model: model.clone(),
        camera,
        reference: reference.clone(),
        calibration: calibration.clone(),
        units: args.units.clone(),
    };
    let mut est = estimator(args.estimator, setup)?;
    let start = Instant::now();
    let mut results: Vec<FrameAnalysis> = Vec::with_capacity(frames.len());
    for f in &frames {
        results.push(est.analyse(f)?);
    }
    let elapsed = start.elapsed().as_secs_f64();
    println!(
        "{}: {} frames {}x{}, estimator {}, {:.2} ms/frame ({:.0} fps, incl. pyramid/gradients)",
        args.input.display(),
        frames.len(),
        info.width,
        info.height,
        args.estimator.name(),
        1e3 * elapsed / frames.len() as f64,
        frames.len() as f64 / elapsed
    );
    let lost = results.iter().filter(|r| r.event.is_some()).count();
    println!("tracking-loss events: {lost}");

    if let Some(t) = &truth {
        report_truth_errors(&model, &results, t, &args.units);
    }

    // Re-synthesis: texture = frame 0, the estimated parameters, against the input; the
    // face region is the project's one (QualityMeter), with real sequences only.
    let header = facecodec_encoder::build_header(
        &model,
        &facecodec_encoder::EncoderConfig {
            units: args.units.clone(),
            ..facecodec_encoder::EncoderConfig::new(info)
        },
        &camera,
        &calibration,
        &reference,
    )?;
    let mut synth = Synthesizer::new(model.clone(), &header)?;
    synth.set_reference(reference.clone(), &calibration)?;
    let face = ShapedFace::new(&model, &calibration.shape)?;
    let mut mask = Mask::new(info.width, info.height);
    let mut meter = if truth.is_none() {
        QualityMeter::new(&info)?
    } else {
        QualityMeter::frame_only()
    };
    let (mut candide_psnr, mut candide_hold) = (0.0, 0.0);
    let mut sheet_rows = Vec::new();
    let sheet_frames = [0, frames.len() / 2, frames.len() - 1];
    for (k, (f, r)) in frames.iter().zip(&results).enumerate() {
        let target = face.project_state(&camera, &r.state)?;
        let out = synth.render_state(&r.state, Some(&mut mask))?;
        if let Some(dir) = &args.overlay {
            std::fs::create_dir_all(dir)?;
            mesh_overlay(f, info.siting, &model, &target, 2)
                .save(dir.join(format!("frame{k:04}.png")))?;
        }
        if sheet_frames.contains(&k) {
            sheet_rows.push((
                mesh_overlay(f, info.siting, &model, &target, 2),
                upscale(&to_rgb(&out, info.siting), 2),
            ));
        }
        meter.add(k as u64, &out, f)?;
        candide_psnr += candide::quality::psnr_masked(&out.y.data, &f.y.data, &mask.data);
        candide_hold += candide::quality::psnr_masked(&reference.y.data, &f.y.data, &mask.data);
    }
    let n = frames.len().max(1) as f64;
    let q = meter.summary();
    println!(
        "re-synthesis Y-PSNR (all frames): whole frame {:.2} dB, Candide mask {:.2} dB; repeating frame 0: {:.2} / {:.2} dB",
        q.frame_psnr_db,
        candide_psnr / n,
        q.hold_frame_psnr_db,
        candide_hold / n
    );
    if let (Some(face), Some(hold)) = (q.face_psnr_db, q.hold_face_psnr_db) {
        println!(
            "FACE-REGION Y-PSNR (468-mesh face oval on the original, {} frames with a face, capped 99): re-synthesis {face:.2} dB, repeating frame 0 {hold:.2} dB",
            q.face_psnr_frames
        );
    }
    if let Some(csv) = &args.csv {
        // The columns of `encode --parameters` (radians, pels, AU values).
        let mut text = facecodec_protocol::parameters_csv_header(&args.units);
        for (k, r) in results.iter().enumerate() {
            let x = parameter_vector(&model, &r.state, &args.units);
            text.push_str(&facecodec_protocol::parameters_csv_row(k as u64, &x));
        }
        std::fs::write(csv, text)?;
    }
    if let Some(json) = &args.json {
        std::fs::write(json, serde_json::to_vec_pretty(&results)?)?;
    }
    if let Some(sheet) = &args.sheet {
        let (a, b): (Vec<_>, Vec<_>) = sheet_rows.into_iter().unzip();
        contact_sheet(&[a, b]).save(sheet)?;
    }
    Ok(())
}

fn report_truth_errors(
    model: &Model,
    results: &[FrameAnalysis],
    truth: &GroundTruth,
    units: &[Auv],
) {
    let frames = results.len().min(truth.states.len());
    let base = &truth.base;
    // (name, estimate, truth, neutral answer)
    type Row = (String, Vec<f64>, Vec<f64>, Vec<f64>);
    let mut rows: Vec<Row> = Vec::new();
    for axis in 0..3 {
        let name = ["theta_h (deg)", "theta_v (deg)", "theta_r (deg)"][axis];
        rows.push((
            name.into(),
            results
                .iter()
                .map(|r| r.state.pose.rotation[axis].to_degrees())
                .collect(),
            truth
                .states
                .iter()
                .map(|s| s.pose.rotation[axis].to_degrees())
                .collect(),
            vec![base.pose.rotation[axis].to_degrees(); frames],
        ));
    }
    for axis in 0..3 {
        let name = ["t_h (pel)", "t_v (pel)", "t_r (pel)"][axis];
        rows.push((
            name.into(),
            results
                .iter()
                .map(|r| r.state.pose.translation[axis])
                .collect(),
            truth
                .states
                .iter()
                .map(|s| s.pose.translation[axis])
                .collect(),
            vec![base.pose.translation[axis]; frames],
        ));
    }
    for &u in units {
        rows.push((
            u.name().into(),
            results.iter().map(|r| r.state.auv(model, u)).collect(),
            truth.states.iter().map(|s| s.auv(model, u)).collect(),
            vec![0.0; frames],
        ));
    }
    println!(
        "{:<22} {:>10} {:>10} {:>14} {:>14}",
        "parameter", "mean |err|", "max |err|", "no-motion mean", "no-motion max"
    );
    for (name, est, tru, neutral) in rows {
        let err: Vec<f64> = (0..frames).map(|k| (est[k] - tru[k]).abs()).collect();
        let base_err: Vec<f64> = (0..frames).map(|k| (neutral[k] - tru[k]).abs()).collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let max = |v: &[f64]| v.iter().cloned().fold(0.0, f64::max);
        println!(
            "{:<22} {:>10.4} {:>10.4} {:>14.4} {:>14.4}",
            name,
            mean(&err),
            max(&err),
            mean(&base_err),
            max(&base_err)
        );
    }
}
