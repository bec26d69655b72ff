//! Calibrates Candide-3 on frames of a y4m file: prints timings and the IOD figure,
//! writes the overlay PNG (fitted mesh in green, landmark targets in red, vertex→target
//! in yellow) and the calibration JSON.
//!
//!   cargo run --release -p facecodec-encoder --example calibrate -- IN.y4m \
//!       [--frame N]... [--out PREFIX] [--zoom Z] [--labels]
//!
//! `--labels` also writes PREFIX_fN_labels.png: every mapped landmark with its
//! MediaPipe index and the contours in colour, to check the mapping by eye.

use candide::{Frame, Model};
use facecodec_encoder::calibration::{
    target, Calibrator, CalibratorOptions, FitSettings, MeshCalibrator, MAPPING,
};
use facecodec_facemesh::topology;
use facecodec_video::draw::{draw_line, mesh_overlay};
use facecodec_video::rgb::to_rgb;
use glam::{DVec2, DVec3};
use image::{Rgb, RgbImage};
use std::path::PathBuf;
use std::time::Instant;

struct Args {
    input: PathBuf,
    frames: Vec<usize>,
    out: String,
    zoom: u32,
    labels: bool,
    fit: FitSettings,
}

fn parse_args() -> Result<Args, String> {
    let mut it = std::env::args().skip(1);
    let mut args = Args {
        input: PathBuf::new(),
        frames: Vec::new(),
        out: "calibration".into(),
        zoom: 0,
        labels: false,
        fit: FitSettings::default(),
    };
    while let Some(a) = it.next() {
        let mut value = || it.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--frame" => args
                .frames
                .push(value()?.parse().map_err(|e| format!("--frame: {e}"))?),
            "--out" => args.out = value()?,
            "--zoom" => args.zoom = value()?.parse().map_err(|e| format!("--zoom: {e}"))?,
            "--labels" => args.labels = true,
            // Fit settings, e.g. `--set outline_weight=0.5` (any numeric FitSettings field).
            "--set" => {
                let v = value()?;
                let (key, number) = v.split_once('=').ok_or("--set needs KEY=VALUE")?;
                let number: f64 = number.parse().map_err(|e| format!("--set {key}: {e}"))?;
                let mut json = serde_json::to_value(&args.fit).map_err(|e| e.to_string())?;
                json[key] = serde_json::json!(number);
                args.fit = serde_json::from_value(json).map_err(|e| format!("--set {key}: {e}"))?;
            }
            s if s.starts_with("--") => return Err(format!("unknown option {s}")),
            s => args.input = s.into(),
        }
    }
    if args.input.as_os_str().is_empty() {
        return Err(
            "usage: calibrate IN.y4m [--frame N]... [--out PREFIX] [--zoom Z] [--labels]".into(),
        );
    }
    if args.frames.is_empty() {
        args.frames.push(0);
    }
    Ok(args)
}

fn main() {
    if let Err(e) = run() {
        eprintln!("calibrate: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = parse_args()?;
    let (info, frames) = facecodec_video::read_all(&args.input)?;
    let format = info;
    let model = Model::candide3();
    let start = Instant::now();
    let mut calibrator = MeshCalibrator::new(
        model.clone(),
        CalibratorOptions {
            format,
            fit: args.fit.clone(),
            ..CalibratorOptions::default()
        },
    )?;
    println!(
        "{}: {}x{}, pixel aspect {:.4}, {:?}; networks loaded in {:.0} ms",
        args.input.display(),
        info.width,
        info.height,
        format.pixel_aspect_f64(),
        info.siting,
        start.elapsed().as_secs_f64() * 1e3
    );
    let zoom = if args.zoom > 0 {
        args.zoom
    } else if info.width < 300 {
        4
    } else {
        2
    };
    for &n in &args.frames {
        let frame = frames
            .get(n)
            .ok_or(format!("no frame {n} (of {})", frames.len()))?;
        // Each requested frame is calibrated from scratch (detector + mesh + fit).
        calibrator.reset();
        let Some(c) = calibrator.calibrate(frame)? else {
            println!("frame {n}: no face");
            continue;
        };
        let obs = calibrator
            .last_observation()
            .ok_or("no observation")?
            .clone();
        // A second call on the same frame follows the landmarks (tracking ROI).
        let t = Instant::now();
        calibrator.calibrate(frame)?;
        let tracked_ms = t.elapsed().as_secs_f64() * 1e3;
        let e = &c.quality.error;
        println!(
            "frame {n}: {:.1} ms (mesh+detect {:.1}, fit {:.1}; tracked call {:.1}), face flag {:.3}, \
             IOD {:.1} px, mean {:.2} % IOD (interior {:.2} %), max {:.2} % at v{}, rms {:.2} px",
            c.quality.elapsed_ms, obs.mesh_ms, obs.fit_ms, tracked_ms, c.quality.face_flag,
            e.iod_px, e.mean_percent, e.interior_mean_percent, e.max_percent, e.worst_vertex,
            c.quality.rms_px
        );
        let named = |a: candide::Auv| c.state.auv(&model, a);
        println!(
            "  pose: rot ({:.1}, {:.1}, {:.1}) deg, t ({:.1}, {:.1}), m {:.1}; jaw {:.2}, lip raiser {:.2}, brow lowerer {:.2}",
            c.state.pose.rotation.x.to_degrees(),
            c.state.pose.rotation.y.to_degrees(),
            c.state.pose.rotation.z.to_degrees(),
            c.state.pose.translation.x,
            c.state.pose.translation.y,
            c.state.pose.scale,
            named(candide::Auv::JawDrop),
            named(candide::Auv::UpperLipRaiser),
            named(candide::Auv::BrowLowerer),
        );
        println!(
            "  shape: {:?}",
            c.state
                .shape
                .iter()
                .map(|u| (u * 100.0).round() / 100.0)
                .collect::<Vec<_>>()
        );
        let points = c.project(&model)?;
        // The five worst vertices, and the landmark nearest to each fitted vertex.
        let mut rows: Vec<(f64, u16, usize)> = MAPPING
            .iter()
            .filter_map(|m| {
                let t = target(&obs.landmarks, m)?;
                let p = points[m.vertex as usize].position;
                let nearest = nearest_landmark(&obs.landmarks, p);
                Some(((p - t).length() / e.iod_px * 100.0, m.vertex, nearest))
            })
            .collect();
        rows.sort_by(|a, b| b.0.total_cmp(&a.0));
        let worst: Vec<String> = rows
            .iter()
            .take(if std::env::var_os("CALIBRATE_ALL").is_some() {
                usize::MAX
            } else {
                6
            })
            .map(|(d, v, near)| format!("v{v} {d:.1}% (nearest lm {near})"))
            .collect();
        println!("  worst: {}", worst.join(", "));
        let mut img = mesh_overlay(frame, info.siting, &model, &points, zoom);
        let z = zoom as f64;
        let at = |p: DVec2| ((p.x + 0.5) * z - 0.5, (p.y + 0.5) * z - 0.5);
        for m in MAPPING {
            if let Some(t) = target(&obs.landmarks, m) {
                draw_line(
                    &mut img,
                    at(points[m.vertex as usize].position),
                    at(t),
                    Rgb([255, 230, 0]),
                );
                dot(&mut img, at(t), Rgb([255, 40, 40]));
            }
        }
        let stem = format!("{}_f{n}", args.out);
        img.save(format!("{stem}.png"))?;
        // The face alone, larger, to judge the fit.
        let face_zoom = (600 / (e.iod_px * 4.0).max(1.0) as u32).clamp(2, 10);
        let mut face = mesh_overlay(frame, info.siting, &model, &points, face_zoom);
        let fz = face_zoom as f64;
        let fat = |p: DVec2| ((p.x + 0.5) * fz - 0.5, (p.y + 0.5) * fz - 0.5);
        for m in MAPPING {
            if let Some(t) = target(&obs.landmarks, m) {
                draw_line(
                    &mut face,
                    fat(points[m.vertex as usize].position),
                    fat(t),
                    Rgb([255, 230, 0]),
                );
                dot(&mut face, fat(t), Rgb([255, 40, 40]));
            }
        }
        let (lo, hi) = bounds(&obs.landmarks);
        let pad = e.iod_px * 0.6;
        let x0 = ((lo.x - pad).max(0.0) * fz) as u32;
        let y0 = ((lo.y - pad).max(0.0) * fz) as u32;
        let x1 = (((hi.x + pad) * fz) as u32).min(face.width());
        let y1 = (((hi.y + pad) * fz) as u32).min(face.height());
        image::imageops::crop_imm(
            &face,
            x0,
            y0,
            x1.saturating_sub(x0).max(1),
            y1.saturating_sub(y0).max(1),
        )
        .to_image()
        .save(format!("{stem}_face.png"))?;
        c.write(std::path::Path::new(&format!("{stem}.json")))?;
        if args.labels {
            labels(frame, &obs.landmarks, zoom.max(4) + 2)?.save(format!("{stem}_labels.png"))?;
        }
    }
    Ok(())
}

fn bounds(landmarks: &[DVec3]) -> (DVec2, DVec2) {
    let mut lo = DVec2::splat(f64::INFINITY);
    let mut hi = DVec2::splat(f64::NEG_INFINITY);
    for l in landmarks {
        lo = lo.min(l.truncate());
        hi = hi.max(l.truncate());
    }
    (lo, hi)
}

fn nearest_landmark(landmarks: &[DVec3], p: DVec2) -> usize {
    let mut best = (f64::INFINITY, 0);
    for (i, l) in landmarks.iter().enumerate() {
        let d = (l.truncate() - p).length();
        if d < best.0 {
            best = (d, i);
        }
    }
    best.1
}

fn dot(img: &mut RgbImage, p: (f64, f64), colour: Rgb<u8>) {
    for dy in -1..=1 {
        for dx in -1..=1 {
            let (x, y) = (p.0.round() as i64 + dx, p.1.round() as i64 + dy);
            if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
                img.put_pixel(x as u32, y as u32, colour);
            }
        }
    }
}

/// 3x5 digits, one row of 3 bits per entry, top row first.
const DIGITS: [[u8; 5]; 10] = [
    [7, 5, 5, 5, 7],
    [2, 6, 2, 2, 7],
    [7, 1, 7, 4, 7],
    [7, 1, 7, 1, 7],
    [5, 5, 7, 1, 1],
    [7, 4, 7, 1, 7],
    [7, 4, 7, 5, 7],
    [7, 1, 1, 1, 1],
    [7, 5, 7, 5, 7],
    [7, 5, 7, 1, 7],
];

fn text(img: &mut RgbImage, x: i64, y: i64, s: &str, colour: Rgb<u8>) {
    for (k, ch) in s.chars().enumerate() {
        let Some(d) = ch.to_digit(10) else { continue };
        for (row, bits) in DIGITS[d as usize].iter().enumerate() {
            for col in 0..3 {
                if bits >> (2 - col) & 1 == 1 {
                    let (px, py) = (x + k as i64 * 4 + col, y + row as i64);
                    if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height()
                    {
                        img.put_pixel(px as u32, py as u32, colour);
                    }
                }
            }
        }
    }
}

/// The face crop, zoomed, with the mapped landmarks numbered and the contour lists drawn.
fn labels(
    frame: &Frame,
    landmarks: &[DVec3],
    zoom: u32,
) -> Result<RgbImage, Box<dyn std::error::Error>> {
    let mut lo = DVec2::splat(f64::INFINITY);
    let mut hi = DVec2::splat(f64::NEG_INFINITY);
    for l in landmarks {
        lo = lo.min(l.truncate());
        hi = hi.max(l.truncate());
    }
    let margin = 4.0;
    let x0 = (lo.x - margin).max(0.0) as u32;
    let y0 = (lo.y - margin).max(0.0) as u32;
    let x1 = ((hi.x + margin) as u32).min(frame.width() as u32);
    let y1 = ((hi.y + margin) as u32).min(frame.height() as u32);
    let rgb = to_rgb(frame, candide::ChromaSiting::Center);
    let crop = image::imageops::crop_imm(
        &rgb,
        x0,
        y0,
        x1.saturating_sub(x0).max(1),
        y1.saturating_sub(y0).max(1),
    )
    .to_image();
    let mut img = image::imageops::resize(
        &crop,
        crop.width() * zoom,
        crop.height() * zoom,
        image::imageops::FilterType::Triangle,
    );
    let z = zoom as f64;
    let at = |p: DVec2| {
        (
            (p.x - x0 as f64 + 0.5) * z - 0.5,
            (p.y - y0 as f64 + 0.5) * z - 0.5,
        )
    };
    let contour = |img: &mut RgbImage, list: &[u16], colour: Rgb<u8>, closed: bool| {
        let n = list.len();
        for k in 0..if closed { n } else { n - 1 } {
            let a = landmarks[list[k] as usize].truncate();
            let b = landmarks[list[(k + 1) % n] as usize].truncate();
            draw_line(img, at(a), at(b), colour);
        }
    };
    contour(
        &mut img,
        &facecodec_facemesh::FACE_OVAL,
        Rgb([0, 200, 255]),
        true,
    );
    contour(&mut img, &topology::RIGHT_EYE, Rgb([255, 0, 255]), true);
    contour(&mut img, &topology::LEFT_EYE, Rgb([255, 0, 255]), true);
    contour(&mut img, &topology::LIPS_OUTER, Rgb([255, 128, 0]), true);
    contour(&mut img, &topology::LIPS_INNER, Rgb([255, 128, 0]), true);
    contour(&mut img, &topology::RIGHT_BROW, Rgb([0, 255, 0]), true);
    contour(&mut img, &topology::LEFT_BROW, Rgb([0, 255, 0]), true);
    for m in MAPPING {
        for &l in m.landmarks {
            let p = at(landmarks[l as usize].truncate());
            dot(&mut img, p, Rgb([255, 40, 40]));
            text(
                &mut img,
                p.0 as i64 + 2,
                p.1 as i64 - 6,
                &l.to_string(),
                Rgb([255, 255, 0]),
            );
        }
    }
    Ok(img)
}
