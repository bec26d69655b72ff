//! The sweep's pictures: face PSNR against rate (`sweep.png`) and per-frame face PSNR
//! (`SEQ.frames.png`), drawn with plotters into an RGB buffer and written with `image`.

use crate::row::{Row, AV1, FACECODEC, X264};
use crate::SweepError;
use facecodec_quality::FrameQuality;
use image::RgbImage;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::Path;
use std::sync::Once;

const FONT: &str = "sans-serif";

/// plotters draws text with the fonts registered by name: DejaVu Sans, embedded, so
/// that no system font library is needed where the sweep runs.
fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is a valid TrueType file compiled in; a failure would only lose text.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

fn plot_error(e: impl std::fmt::Display) -> SweepError {
    SweepError::Plot(e.to_string())
}

/// Draws into a white `width` × `height` picture.
fn picture(
    width: u32,
    height: u32,
    draw: impl FnOnce(&DrawingArea<BitMapBackend, Shift>) -> Result<(), SweepError>,
) -> Result<RgbImage, SweepError> {
    register_font();
    let mut buf = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        draw(&root)?;
        root.present().map_err(plot_error)?;
    }
    RgbImage::from_raw(width, height, buf).ok_or_else(|| plot_error("buffer size"))
}

/// Writes `text` on `img` at (x, y) (top left of the text), `size` px high.
pub fn draw_text(img: &mut RgbImage, text: &str, x: i32, y: i32, size: u32, colour: [u8; 3]) {
    register_font();
    let (w, h) = img.dimensions();
    let buf: &mut [u8] = img.as_mut();
    let root = BitMapBackend::with_buffer(buf, (w, h)).into_drawing_area();
    let style = (FONT, size as f64)
        .into_font()
        .color(&RGBColor(colour[0], colour[1], colour[2]));
    // Text that does not fit is clipped by the backend; nothing to report.
    let _ = root.draw_text(text, &style, (x, y));
    let _ = root.present();
}

/// The series colour of the `i`-th curve: twenty that can be told apart.
fn colour(i: usize) -> RGBColor {
    const COLOURS: [RGBColor; 20] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(90, 90, 90),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
        RGBColor(0, 0, 128),
        RGBColor(128, 0, 0),
        RGBColor(0, 100, 0),
        RGBColor(255, 215, 0),
        RGBColor(0, 0, 0),
        RGBColor(255, 0, 255),
        RGBColor(0, 128, 128),
        RGBColor(170, 110, 40),
        RGBColor(128, 128, 0),
        RGBColor(100, 149, 237),
    ];
    COLOURS[i % COLOURS.len()]
}

/// Most entries in a legend; more (a large corpus) are drawn without one.
const MAX_LEGEND: usize = 30;
/// The legend's column right of the chart, px.
const LEGEND_WIDTH: u32 = 280;

#[derive(Clone, Copy)]
enum Marker {
    Dot,
    Triangle,
    Cross,
    None,
}

fn marker_of(codec: &str) -> Marker {
    match codec {
        FACECODEC => Marker::Dot,
        AV1 => Marker::Triangle,
        X264 => Marker::Cross,
        _ => Marker::None,
    }
}

/// Draws `marker` at `p` on any drawing area.
fn mark<DB: DrawingBackend, CT: plotters::coord::CoordTranslate>(
    area: &DrawingArea<DB, CT>,
    p: CT::From,
    marker: Marker,
    c: RGBColor,
) -> Result<(), SweepError> {
    match marker {
        Marker::Dot => area.draw(&Circle::new(p, 5, c.filled())),
        Marker::Triangle => area.draw(&TriangleMarker::new(p, 6, c.filled())),
        Marker::Cross => area.draw(&Cross::new(p, 5, c.stroke_width(2))),
        Marker::None => Ok(()),
    }
    .map_err(plot_error)
}

/// The legend in its own column: a line, the marker, the label, one entry a row.
fn legend(
    area: &DrawingArea<BitMapBackend, Shift>,
    entries: &[(String, RGBColor, u32, Marker)],
) -> Result<(), SweepError> {
    if entries.len() > MAX_LEGEND {
        return area
            .draw_text(
                &format!("{} curves (no legend)", entries.len()),
                &(FONT, 14).into_font().color(&BLACK),
                (8, 60),
            )
            .map_err(plot_error);
    }
    for (i, (label, c, width, marker)) in entries.iter().enumerate() {
        let y = 60 + 22 * i as i32;
        area.draw(&PathElement::new(
            vec![(8, y), (40, y)],
            c.stroke_width(*width),
        ))
        .map_err(plot_error)?;
        mark(area, (24, y), *marker, *c)?;
        area.draw_text(label, &(FONT, 14).into_font().color(&BLACK), (48, y - 8))
            .map_err(plot_error)?;
    }
    Ok(())
}

/// Which rate the x axis of the rate-quality plot shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RateAxis {
    /// Every byte of the stream over the clip: what a short clip costs.
    AllIn,
    /// After facecodec's start-up texture (the others' first frame): what a long call
    /// costs per second once it is under way.
    AfterStartup,
}

/// The rate-quality plot (`sweep.png`, `sweep.after-startup.png`): face PSNR against
/// the bit rate (log axis), one curve per sequence and codec: facecodec thick with
/// dots, libaom-av1 with triangles, libx264 with crosses.
pub fn rate_quality(rows: &[Row], axis: RateAxis, path: &Path) -> Result<(), SweepError> {
    let rate = |r: &Row| match axis {
        RateAxis::AllIn => r.all_in_bps,
        RateAxis::AfterStartup => r.after_startup_bps,
    };
    let ok: Vec<&Row> = rows
        .iter()
        .filter(|r| {
            // A CSV from elsewhere (--merge) may hold anything: plotters' log axis loops
            // forever on a non-finite range.
            r.is_ok()
                && rate(r).is_some_and(|b| b.is_finite() && (1e-3..=1e12).contains(&b))
                && r.face_psnr_db
                    .is_some_and(|v| v.is_finite() && v.abs() <= 1e3)
        })
        .collect();
    let mut sequences: Vec<&str> = ok.iter().map(|r| r.sequence.as_str()).collect();
    sequences.sort();
    sequences.dedup();
    let x = |r: &Row| rate(r).unwrap_or(1.0);
    let face = |r: &Row| r.face_psnr_db.unwrap_or(0.0);
    let (mut x0, mut x1) = (f64::INFINITY, 0.0f64);
    let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
    for r in &ok {
        x0 = x0.min(x(r));
        x1 = x1.max(x(r));
        y0 = y0.min(face(r));
        y1 = y1.max(face(r));
    }
    if ok.is_empty() {
        (x0, x1, y0, y1) = (100.0, 100_000.0, 10.0, 40.0);
    }
    // At least a decade, so that the log axis has labels.
    let (mut x0, mut x1) = (x0 / 1.3, x1 * 1.3);
    if x1 / x0 < 10.0 {
        let middle = (x0 * x1).sqrt();
        (x0, x1) = (middle / 10f64.sqrt(), middle * 10f64.sqrt());
    }
    let (caption, x_desc) = match axis {
        RateAxis::AllIn => (
            "Face PSNR against the all-in rate",
            "all-in bit/s over the clip: every byte of the stream (log scale)",
        ),
        RateAxis::AfterStartup => (
            "Face PSNR against the rate once under way",
            "bit/s after the start-up texture (AV1, x264: after the first frame; log scale)",
        ),
    };
    let img = picture(1200 + LEGEND_WIDTH, 800, |root| {
        root.fill(&WHITE).map_err(plot_error)?;
        let (left, right) = root.split_horizontally(1200);
        let mut chart = ChartBuilder::on(&left)
            .caption(caption, (FONT, 22))
            .margin(16)
            .x_label_area_size(50)
            .y_label_area_size(60)
            .build_cartesian_2d((x0..x1).log_scale(), (y0 - 1.0).floor()..(y1 + 1.0).ceil())
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc("face PSNR, dB (mean over frames with a face)")
            .x_label_formatter(&|v| {
                if *v >= 1000.0 {
                    format!("{}k", v / 1000.0)
                } else {
                    format!("{v}")
                }
            })
            .label_style((FONT, 15))
            .draw()
            .map_err(plot_error)?;
        let mut entries = Vec::new();
        for (i, seq) in sequences.iter().enumerate() {
            let c = colour(i);
            for codec in [FACECODEC, AV1, X264] {
                let mut pts: Vec<(f64, f64)> = ok
                    .iter()
                    .filter(|r| r.sequence == *seq && r.codec == codec)
                    .map(|r| (x(r), face(r)))
                    .collect();
                if pts.is_empty() {
                    continue;
                }
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                let width = if codec == FACECODEC { 3 } else { 1 };
                chart
                    .draw_series(LineSeries::new(pts.clone(), c.stroke_width(width)))
                    .map_err(plot_error)?;
                for p in pts {
                    mark(chart.plotting_area(), p, marker_of(codec), c)?;
                }
                entries.push((format!("{seq} {codec}"), c, width, marker_of(codec)));
            }
        }
        legend(&right, &entries)
    })?;
    img.save(path)?;
    Ok(())
}

/// `SEQ.frames.png`: the face PSNR of every frame, one curve per point (frames without
/// a face leave a gap).
pub fn per_frame(
    sequence: &str,
    curves: &[(String, Vec<FrameQuality>)],
    path: &Path,
) -> Result<(), SweepError> {
    let frames = curves
        .iter()
        .map(|(_, q)| q.len())
        .max()
        .unwrap_or(0)
        .max(2);
    let values = curves
        .iter()
        .flat_map(|(_, q)| q.iter().filter_map(|f| f.face_psnr_db));
    let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        y0 = y0.min(v);
        y1 = y1.max(v);
    }
    if !y0.is_finite() {
        (y0, y1) = (10.0, 40.0);
    }
    let img = picture(1200 + LEGEND_WIDTH, 600, |root| {
        root.fill(&WHITE).map_err(plot_error)?;
        let (left, right) = root.split_horizontally(1200);
        let mut chart = ChartBuilder::on(&left)
            .caption(format!("{sequence}: face PSNR per frame"), (FONT, 22))
            .margin(16)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(
                0f64..(frames - 1) as f64,
                (y0 - 1.0).floor()..(y1 + 1.0).ceil(),
            )
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc("frame")
            .y_desc("face PSNR, dB")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .label_style((FONT, 15))
            .draw()
            .map_err(plot_error)?;
        let mut entries = Vec::new();
        for (i, (label, q)) in curves.iter().enumerate() {
            let c = colour(i);
            let width = if label.starts_with(FACECODEC) { 2 } else { 1 };
            // One line per run of frames with a face.
            let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
            for f in q {
                match f.face_psnr_db.filter(|v| v.is_finite()) {
                    Some(v) => runs
                        .last_mut()
                        .into_iter()
                        .for_each(|r| r.push((f.index as f64, v))),
                    None => runs.push(Vec::new()),
                }
            }
            for run in runs.into_iter().filter(|r| !r.is_empty()) {
                chart
                    .draw_series(LineSeries::new(run, c.stroke_width(width)))
                    .map_err(plot_error)?;
            }
            entries.push((label.clone(), c, width, Marker::None));
        }
        legend(&right, &entries)
    })?;
    img.save(path)?;
    Ok(())
}
