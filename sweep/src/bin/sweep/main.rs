//! `sweep`: sequences × bit rates through the facecodec library in-process (and through
//! ffmpeg's libaom-av1 and libx264 beside it), in parallel over the cores, into a CSV, a
//! rate-quality plot, per-frame plots and contact sheets.

mod args;
mod schedule;

use args::Args;
use candide::Frame;
use clap::Parser;
use facecodec_cli::{exit_with, load_model, usage, Failure};
use facecodec_encoder::{MAX_BITRATE_BPS, MIN_BITRATE_BPS};
use facecodec_live::interrupt;
use facecodec_quality::FrameQuality;
use facecodec_sweep::ffmpeg::{Ffmpeg, Setting};
use facecodec_sweep::original::{name_of, probe, Original};
use facecodec_sweep::plot::RateAxis;
use facecodec_sweep::point::{facecodec, facecodec_setting, work_frames, PointResult};
use facecodec_sweep::row::{read_csv, CsvOut, Row, FACECODEC};
use facecodec_sweep::sheet::{render, SheetRow, SHEET_FRAMES};
use facecodec_sweep::{plot, Progress, SweepError};
use facecodec_video::VideoFormat;
use indicatif::{ProgressBar, ProgressStyle};
use schedule::{Job, Points, Schedule, Spec};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

fn main() {
    let args = Args::parse();
    exit_with("sweep", run(&args));
}

/// Progress on the bar; Ctrl-C stops.
struct Bar(ProgressBar);

impl Progress for Bar {
    fn advance(&self, frames: u64) {
        self.0.inc(frames);
    }
    fn stop(&self) -> bool {
        interrupt::interrupted()
    }
}

/// What workers tell the main thread.
enum Message {
    Loaded {
        sequence: usize,
        result: Result<Loaded, SweepError>,
        notices: Vec<String>,
    },
    Point {
        sequence: usize,
        order: usize,
        spec: Spec,
        result: Result<Box<PointResult>, SweepError>,
    },
}

struct Loaded {
    format: VideoFormat,
    frames: u64,
    /// The original's frames at the sheet's indices.
    sheet: Vec<(u64, Frame)>,
    points: usize,
}

/// What the main thread keeps of a sequence until its last point is in.
#[derive(Default)]
struct Collected {
    format: Option<VideoFormat>,
    outstanding: usize,
    original_sheet: Vec<(u64, Frame)>,
    /// (order, label, per-frame figures, sheet row)
    points: Vec<(usize, String, Vec<FrameQuality>, SheetRow)>,
}

fn label(spec: &Spec) -> String {
    match spec {
        Spec::Facecodec(b) => format!("{FACECODEC} {}", facecodec_setting(*b)),
        Spec::Compare(s) => format!("{} {}", s.codec(), s.label()),
    }
}

fn codec_and_setting(spec: &Spec) -> (String, String) {
    match spec {
        Spec::Facecodec(b) => (FACECODEC.into(), facecodec_setting(*b)),
        Spec::Compare(s) => (s.codec().into(), s.label()),
    }
}

/// Folders become their .y4m and .yuv files, sorted by name; files stay as given (a
/// missing one becomes a row with its error).
fn expand(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, Failure> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|e| format!("cannot read folder {}: {e}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| {
                    f.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                        e.eq_ignore_ascii_case("y4m") || e.eq_ignore_ascii_case("yuv")
                    })
                })
                .collect();
            found.sort();
            if found.is_empty() {
                return Err(usage(format!(
                    "{}: no .y4m or .yuv files in it",
                    p.display()
                )));
            }
            out.extend(found);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

fn merge(args: &Args) -> Result<bool, Failure> {
    let mut rows = Vec::new();
    for p in &args.inputs {
        rows.extend(read_csv(p).map_err(|e| format!("{}: {e}", p.display()))?);
    }
    create_out(&args.out)?;
    let csv = args.out.join("sweep.csv");
    write_sorted(&csv, &rows)?;
    let png = plots(&args.out, &rows)?;
    if !args.quiet {
        eprintln!(
            "sweep: {} rows of {} files: {}, {}",
            rows.len(),
            args.inputs.len(),
            csv.display(),
            png.display()
        );
    }
    Ok(true)
}

/// `sweep.png` (all-in rate) and `sweep.after-startup.png`; returns the first's path.
fn plots(dir: &Path, rows: &[Row]) -> Result<PathBuf, Failure> {
    let png = dir.join("sweep.png");
    plot::rate_quality(rows, RateAxis::AllIn, &png)
        .map_err(|e| format!("{}: {e}", png.display()))?;
    let after = dir.join("sweep.after-startup.png");
    plot::rate_quality(rows, RateAxis::AfterStartup, &after)
        .map_err(|e| format!("{}: {e}", after.display()))?;
    Ok(png)
}

fn create_out(dir: &Path) -> Result<(), Failure> {
    std::fs::create_dir_all(dir)
        .map_err(|e| Failure::from(format!("cannot create {}: {e}", dir.display())))
}

/// Writes the rows to `path` through a temporary file (a reader never sees half a CSV).
fn write_sorted(path: &Path, rows: &[Row]) -> Result<(), Failure> {
    let tmp = path.with_extension("csv.partial");
    let mut out = CsvOut::create(&tmp).map_err(|e| format!("{}: {e}", tmp.display()))?;
    for r in rows {
        out.write(r)
            .map_err(|e| format!("{}: {e}", tmp.display()))?;
    }
    drop(out);
    std::fs::rename(&tmp, path)
        .map_err(|e| Failure::from(format!("cannot write {}: {e}", path.display())))
}

/// The comparison points of a sequence of `format`.
fn compare_specs(
    args: &Args,
    ffmpeg: &Ffmpeg,
    original: &Original,
    workdir: &Path,
    notices: &mut Vec<String>,
) -> Vec<Spec> {
    let mut specs = Vec::new();
    if ffmpeg.av1 {
        specs.extend(
            args.av1_crf
                .iter()
                .map(|&q| Spec::Compare(Setting::Av1Crf(q))),
        );
    }
    if ffmpeg.x264 {
        let kbps = match &args.x264_kbps {
            Some(list) => list.clone(),
            None => match ffmpeg.x264_min_kbps(original, workdir) {
                Ok(m) => vec![m, 2 * m, 4 * m],
                Err(e) => {
                    notices.push(format!(
                        "{}: x264 did not say its lowest rate ({e}): no x264 points (give --x264-kbps)",
                        original.name
                    ));
                    Vec::new()
                }
            },
        };
        specs.extend(
            kbps.into_iter()
                .map(|k| Spec::Compare(Setting::X264Kbps(k))),
        );
    }
    specs
}

fn planned_points(args: &Args, ffmpeg: Option<&Ffmpeg>) -> u64 {
    let mut n = args.rates.len();
    if let Some(f) = ffmpeg {
        if f.av1 {
            n += args.av1_crf.len();
        }
        if f.x264 {
            n += args.x264_kbps.as_ref().map_or(3, Vec::len);
        }
    }
    n as u64
}

fn summary_line(row: &Row) -> String {
    if !row.is_ok() {
        return format!(
            "{} {} {}: {}",
            row.sequence, row.codec, row.setting, row.error
        );
    }
    let f = |v: Option<f64>, digits: usize| v.map_or("-".into(), |v| format!("{v:.digits$}"));
    format!(
        "{:<16} {:<11} {:<17} {:>6} bit/s all-in ({:>5} after start-up)  face {} dB  frame {} dB  <15 dB: {}  enc {} fps  dec {} fps",
        row.sequence,
        row.codec,
        row.setting,
        f(row.all_in_bps, 0),
        f(row.after_startup_bps, 0),
        f(row.face_psnr_db, 2),
        f(row.frame_psnr_db, 2),
        row.frames_below_15_db.map_or("-".into(), |v| v.to_string()),
        f(row.encode_fps, 0),
        f(row.decode_fps, 0),
    )
}

/// The per-frame outputs and the contact sheet of a sequence whose points are all in.
fn finish_sequence(args: &Args, name: &str, c: &mut Collected) -> Result<(), SweepError> {
    c.points.sort_by_key(|p| p.0);
    if args.per_frame && !c.points.is_empty() {
        let curves: Vec<(String, Vec<FrameQuality>)> = c
            .points
            .iter()
            .map(|(_, l, q, _)| (l.clone(), q.clone()))
            .collect();
        plot::per_frame(name, &curves, &args.out.join(format!("{name}.frames.png")))?;
        let mut w = csv::Writer::from_path(args.out.join(format!("{name}.frames.csv")))?;
        let mut header = vec!["frame".to_string()];
        header.extend(curves.iter().map(|(l, _)| format!("{l} face_psnr_db")));
        w.write_record(&header)?;
        let frames = curves.iter().map(|(_, q)| q.len()).max().unwrap_or(0);
        for i in 0..frames {
            let mut record = vec![i.to_string()];
            for (_, q) in &curves {
                record.push(
                    q.get(i)
                        .and_then(|f| f.face_psnr_db)
                        .map_or(String::new(), |v| v.to_string()),
                );
            }
            w.write_record(&record)?;
        }
        w.flush()?;
    }
    if let (true, Some(format)) = (args.sheets, &c.format) {
        let mut rows = vec![SheetRow {
            label: vec!["original".into(), name.into()],
            frames: std::mem::take(&mut c.original_sheet),
        }];
        rows.extend(c.points.iter_mut().map(|(_, _, _, row)| SheetRow {
            label: std::mem::take(&mut row.label),
            frames: std::mem::take(&mut row.frames),
        }));
        render(format, &rows).save(args.out.join(format!("{name}.sheet.png")))?;
    }
    c.points.clear();
    Ok(())
}

fn sheet_label(spec: &Spec, row: &Row) -> Vec<String> {
    let rate = row.all_in_bps.map_or("-".into(), |b| {
        if b >= 10_000.0 {
            format!("{:.1} kbit/s all-in", b / 1000.0)
        } else {
            format!("{b:.0} bit/s all-in")
        }
    });
    vec![
        label(spec),
        rate,
        format!(
            "face {}",
            row.face_psnr_db
                .map_or("-".into(), |v| format!("{v:.2} dB"))
        ),
    ]
}

fn run(args: &Args) -> Result<bool, Failure> {
    if args.merge {
        return merge(args);
    }
    let started = Instant::now();
    let mut sequences = expand(&args.inputs)?;
    if let Some((k, n)) = args.shard {
        sequences = sequences
            .into_iter()
            .enumerate()
            .filter(|(i, _)| i % n == k - 1)
            .map(|(_, p)| p)
            .collect();
        if sequences.is_empty() {
            return Err(usage(format!("shard {k}/{n} has no sequences")));
        }
    }
    if args.rates.is_empty() && !args.compare_ffmpeg {
        return Err(usage("--rates: give at least one bit rate"));
    }
    for &r in &args.rates {
        if !(MIN_BITRATE_BPS..=MAX_BITRATE_BPS).contains(&r) {
            return Err(usage(format!(
                "--rates: {r} bit/s is outside {MIN_BITRATE_BPS}..={MAX_BITRATE_BPS}"
            )));
        }
    }
    let model = load_model(args.model.as_deref())?;
    create_out(&args.out)?;
    let ffmpeg = if args.compare_ffmpeg {
        match Ffmpeg::find() {
            Ok(f) => {
                for n in f.notices() {
                    eprintln!("sweep: {n}");
                }
                Some(f)
            }
            Err(notice) => {
                eprintln!("sweep: {notice}");
                None
            }
        }
    } else {
        None
    };
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, 256);
    interrupt::install();

    // Progress in frames: reading each sequence (its face masks), then each point's
    // encode and decode.
    let points_per_sequence = planned_points(args, ffmpeg.as_ref());
    let planned: Vec<u64> = sequences
        .iter()
        .map(|p| probe(p).ok().and_then(|(_, n)| n).unwrap_or(0))
        .map(|frames| frames + points_per_sequence * work_frames(frames))
        .collect();
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(planned.iter().sum())
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {percent:>3}% {msg} (eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let sequence_count = sequences.len();
    let points_message = |done: usize, planned: u64| {
        format!("{done} of {planned} points, {sequence_count} sequences, {jobs} at once")
    };
    let mut planned_points_total = points_per_sequence * sequence_count as u64;
    let mut done_points = 0usize;
    bar.set_message(points_message(0, planned_points_total));
    let progress = Bar(bar.clone());
    let say = |line: String| {
        if !args.quiet {
            bar.suspend(|| eprintln!("{line}"));
        }
    };

    let workdir = std::env::temp_dir().join(format!("facecodec-sweep-{}", std::process::id()));
    if ffmpeg.is_some() {
        std::fs::create_dir_all(&workdir)
            .map_err(|e| format!("cannot create {}: {e}", workdir.display()))?;
    }
    let csv_path = args.out.join("sweep.csv");
    let mut csv = CsvOut::create(&csv_path).map_err(|e| format!("{}: {e}", csv_path.display()))?;
    let schedule = Schedule::new(sequences.len());
    let (tx, rx) = crossbeam_channel::unbounded::<Message>();
    let mut rows: BTreeMap<(usize, usize), Row> = BTreeMap::new();
    let mut collected: Vec<Collected> =
        (0..sequences.len()).map(|_| Collected::default()).collect();
    let mut failure: Option<Failure> = None;

    std::thread::scope(|scope| {
        for _ in 0..jobs {
            let tx = tx.clone();
            let (schedule, progress, model, sequences, ffmpeg, workdir) =
                (&schedule, &progress, &model, &sequences, &ffmpeg, &workdir);
            scope.spawn(move || {
                while let Some(job) = schedule.next(&interrupt::interrupted) {
                    let message = match job {
                        Job::Load(i) => {
                            let mut notices = Vec::new();
                            let result = Original::load(&sequences[i], progress).map(|o| {
                                let indices = if args.sheets {
                                    o.sheet_indices(SHEET_FRAMES)
                                } else {
                                    Vec::new()
                                };
                                let mut specs: Vec<Spec> =
                                    args.rates.iter().map(|&b| Spec::Facecodec(b)).collect();
                                if let Some(f) = ffmpeg {
                                    specs.extend(compare_specs(args, f, &o, workdir, &mut notices));
                                }
                                let sheet = indices
                                    .iter()
                                    .map(|&k| (k, o.frames[k as usize].clone()))
                                    .collect();
                                let loaded = Loaded {
                                    format: o.format,
                                    frames: o.frames.len() as u64,
                                    sheet,
                                    points: specs.len(),
                                };
                                (loaded, Arc::new(o), Arc::new(indices), specs)
                            });
                            let result = match result {
                                Ok((loaded, original, indices, specs)) => {
                                    schedule.loaded(
                                        i,
                                        Some(Points {
                                            original,
                                            sheet_indices: indices,
                                            specs,
                                        }),
                                    );
                                    Ok(loaded)
                                }
                                Err(e) => {
                                    schedule.loaded(i, None);
                                    Err(e)
                                }
                            };
                            Message::Loaded {
                                sequence: i,
                                result,
                                notices,
                            }
                        }
                        Job::Point {
                            sequence,
                            original,
                            sheet_indices,
                            order,
                            spec,
                        } => {
                            let result = match (spec, ffmpeg) {
                                (Spec::Facecodec(b), _) => {
                                    facecodec(&original, model, b, &sheet_indices, progress)
                                }
                                (Spec::Compare(s), Some(f)) => {
                                    f.run(&original, s, workdir, &sheet_indices, progress)
                                }
                                (Spec::Compare(_), None) => {
                                    Err(SweepError::Ffmpeg("no ffmpeg".into()))
                                }
                            };
                            Message::Point {
                                sequence,
                                order,
                                spec,
                                result: result.map(Box::new),
                            }
                        }
                    };
                    if tx.send(message).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for message in rx.iter() {
            let (sequence, row) = match message {
                Message::Loaded {
                    sequence,
                    result,
                    notices,
                } => {
                    for n in notices {
                        say(format!("sweep: {n}"));
                    }
                    let c = &mut collected[sequence];
                    match result {
                        Ok(l) => {
                            let actual = l.frames + l.points as u64 * work_frames(l.frames);
                            bar.set_length(
                                (bar.length().unwrap_or(0) + actual)
                                    .saturating_sub(planned[sequence]),
                            );
                            c.format = Some(l.format);
                            c.outstanding = l.points;
                            planned_points_total = (planned_points_total + l.points as u64)
                                .saturating_sub(points_per_sequence);
                            bar.set_message(points_message(done_points, planned_points_total));
                            c.original_sheet = l.sheet;
                            continue;
                        }
                        Err(SweepError::Interrupted) => continue,
                        Err(e) => {
                            bar.set_length(
                                bar.length().unwrap_or(0).saturating_sub(planned[sequence]),
                            );
                            planned_points_total =
                                planned_points_total.saturating_sub(points_per_sequence);
                            bar.set_message(points_message(done_points, planned_points_total));
                            let name = name_of(&sequences[sequence]);
                            (sequence, ((sequence, 0), Row::failed(&name, "", "", e)))
                        }
                    }
                }
                Message::Point {
                    sequence,
                    order,
                    spec,
                    result,
                } => {
                    let c = &mut collected[sequence];
                    c.outstanding = c.outstanding.saturating_sub(1);
                    done_points += 1;
                    bar.set_message(points_message(done_points, planned_points_total));
                    let row = match result {
                        Ok(p) => {
                            let sheet = SheetRow {
                                label: sheet_label(&spec, &p.row),
                                frames: p.sheet,
                            };
                            c.points.push((order, label(&spec), p.per_frame, sheet));
                            p.row
                        }
                        Err(SweepError::Interrupted) => continue,
                        Err(e) => {
                            let (codec, setting) = codec_and_setting(&spec);
                            Row::failed(&name_of(&sequences[sequence]), &codec, &setting, e)
                        }
                    };
                    if c.outstanding == 0 {
                        let name = name_of(&sequences[sequence]);
                        if let Err(e) = finish_sequence(args, &name, c) {
                            say(format!("sweep: {name}: pictures: {e}"));
                        }
                    }
                    (sequence, ((sequence, order), row))
                }
            };
            let _ = sequence;
            let (key, row) = row;
            say(summary_line(&row));
            if let Err(e) = csv.write(&row) {
                failure.get_or_insert(Failure::from(format!("{}: {e}", csv_path.display())));
            }
            rows.insert(key, row);
        }
    });
    bar.finish_and_clear();
    let _ = std::fs::remove_dir_all(&workdir);
    if let Some(f) = failure {
        return Err(f);
    }
    // The rows in the order asked (sequences as given, points as listed), not as they
    // finished.
    let rows: Vec<Row> = rows.into_values().collect();
    write_sorted(&csv_path, &rows)?;
    let png = plots(&args.out, &rows)?;
    let interrupted = interrupt::interrupted();
    let errors = rows.iter().filter(|r| !r.is_ok()).count();
    if !args.quiet {
        eprintln!(
            "sweep: {} row{} in {:.1} s with {jobs} worker{}: {}, {}",
            rows.len(),
            if rows.len() == 1 { "" } else { "s" },
            started.elapsed().as_secs_f64(),
            if jobs == 1 { "" } else { "s" },
            csv_path.display(),
            png.display()
        );
    }
    if interrupted {
        return Err(Failure {
            code: 130,
            message: format!(
                "interrupted: the {} finished rows are in {}",
                rows.len(),
                csv_path.display()
            ),
        });
    }
    if errors > 0 {
        eprintln!(
            "sweep: {errors} of {} rows are errors (their error column says why)",
            rows.len()
        );
        return Ok(false);
    }
    Ok(true)
}
