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

/// The series colour of the `i`-th sequence.
fn colour(i: usize) -> RGBColor {
    const COLOURS: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    COLOURS[i % COLOURS.len()]
}

/// Most series in a legend; more (a large corpus) are drawn without one.
const MAX_LEGEND: usize = 24;

/// `sweep.png`: face PSNR against the all-in bit rate over the clip (log axis), one
/// curve per sequence and codec: facecodec solid with dots, libaom-av1 dashed-looking
/// with triangles, libx264 with crosses.
pub fn rate_quality(rows: &[Row], path: &Path) -> Result<(), SweepError> {
    let ok: Vec<&Row> = rows
        .iter()
        .filter(|r| r.is_ok() && r.all_in_bps.is_some_and(|b| b > 0.0) && r.face_psnr_db.is_some())
        .collect();
    let mut sequences: Vec<&str> = ok.iter().map(|r| r.sequence.as_str()).collect();
    sequences.sort();
    sequences.dedup();
    let rate = |r: &Row| r.all_in_bps.unwrap_or(1.0);
    let face = |r: &Row| r.face_psnr_db.unwrap_or(0.0);
    let (mut x0, mut x1) = (f64::INFINITY, 0.0f64);
    let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
    for r in &ok {
        x0 = x0.min(rate(r));
        x1 = x1.max(rate(r));
        y0 = y0.min(face(r));
        y1 = y1.max(face(r));
    }
    if ok.is_empty() {
        (x0, x1, y0, y1) = (100.0, 100_000.0, 10.0, 40.0);
    }
    let x_range = (x0 / 1.3)..(x1 * 1.3);
    let y_range = (y0 - 1.0).floor()..(y1 + 1.0).ceil();
    let img = picture(1200, 800, |root| {
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(root)
            .caption(
                "Face PSNR against rate: facecodec (dots), libaom-av1 (triangles), libx264 (crosses)",
                (FONT, 22),
            )
            .margin(16)
            .x_label_area_size(50)
            .y_label_area_size(60)
            .build_cartesian_2d(x_range.log_scale(), y_range)
            .map_err(plot_error)?;
        chart
            .configure_mesh()
            .x_desc("all-in bit/s over the clip (every byte of the stream; log scale)")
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
        let series = sequences.len() * 3;
        for (i, seq) in sequences.iter().enumerate() {
            let c = colour(i);
            for codec in [FACECODEC, AV1, X264] {
                let mut pts: Vec<(f64, f64)> = ok
                    .iter()
                    .filter(|r| r.sequence == *seq && r.codec == codec)
                    .map(|r| (rate(r), face(r)))
                    .collect();
                if pts.is_empty() {
                    continue;
                }
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                let width = if codec == FACECODEC { 3 } else { 1 };
                let line = c.stroke_width(width);
                let drawn = chart
                    .draw_series(LineSeries::new(pts.clone(), line))
                    .map_err(plot_error)?;
                if series <= MAX_LEGEND {
                    let drawn = drawn.label(format!("{seq} {codec}"));
                    let stroke = move |(x, y): (i32, i32)| {
                        EmptyElement::at((x, y)) + PathElement::new(vec![(0, 0), (24, 0)], line)
                    };
                    match codec {
                        FACECODEC => {
                            drawn.legend(move |p| stroke(p) + Circle::new((12, 0), 4, c.filled()))
                        }
                        AV1 => drawn.legend(move |p| {
                            stroke(p) + TriangleMarker::new((12, 0), 5, c.filled())
                        }),
                        _ => drawn
                            .legend(move |p| stroke(p) + Cross::new((12, 0), 4, c.stroke_width(2))),
                    };
                }
                match codec {
                    FACECODEC => chart
                        .draw_series(pts.iter().map(|&p| Circle::new(p, 5, c.filled())))
                        .map(|_| ()),
                    AV1 => chart
                        .draw_series(pts.iter().map(|&p| TriangleMarker::new(p, 6, c.filled())))
                        .map(|_| ()),
                    _ => chart
                        .draw_series(pts.iter().map(|&p| Cross::new(p, 5, c.stroke_width(2))))
                        .map(|_| ()),
                }
                .map_err(plot_error)?;
            }
        }
        if series <= MAX_LEGEND && !ok.is_empty() {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FONT, 14))
                .position(SeriesLabelPosition::LowerRight)
                .draw()
                .map_err(plot_error)?;
        }
        Ok(())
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
    for v in values {
        y0 = y0.min(v);
        y1 = y1.max(v);
    }
    if !y0.is_finite() {
        (y0, y1) = (10.0, 40.0);
    }
    let img = picture(1200, 600, |root| {
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(root)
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
            .label_style((FONT, 15))
            .draw()
            .map_err(plot_error)?;
        for (i, (label, q)) in curves.iter().enumerate() {
            let c = colour(i);
            let line = c.stroke_width(2);
            // One line per run of frames with a face.
            let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
            for f in q {
                match f.face_psnr_db {
                    Some(v) => runs
                        .last_mut()
                        .into_iter()
                        .for_each(|r| r.push((f.index as f64, v))),
                    None => runs.push(Vec::new()),
                }
            }
            let mut labelled = false;
            for run in runs.into_iter().filter(|r| !r.is_empty()) {
                let drawn = chart
                    .draw_series(LineSeries::new(run, line))
                    .map_err(plot_error)?;
                if !labelled {
                    labelled = true;
                    drawn
                        .label(label.clone())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], line));
                }
            }
        }
        if !curves.is_empty() {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((FONT, 14))
                .position(SeriesLabelPosition::LowerLeft)
                .draw()
                .map_err(plot_error)?;
        }
        Ok(())
    })?;
    img.save(path)?;
    Ok(())
}
