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
use facecodec_sweep::point::{
    facecodec, facecodec_setting, work_frames, FacecodecOptions, PointResult,
};
use facecodec_sweep::row::{read_csv, CsvOut, Row, FACECODEC};
use facecodec_sweep::sheet::{render, SheetRow, SHEET_FRAMES};
use facecodec_sweep::{plot, Progress, SweepError};
use facecodec_video::VideoFormat;
use indicatif::{ProgressBar, ProgressStyle};
use schedule::{Job, Points, Schedule, Spec};
use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

fn main() {
    let args = Args::parse();
    exit_with("sweep", run(&args));
}

/// What workers tell the main thread.
enum Message {
    Loaded {
        sequence: usize,
        result: Result<Loaded, SweepError>,
        notices: Vec<String>,
        /// Frames it counted on the progress bar.
        advanced: u64,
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
    points: Vec<PointDone>,
}

/// What a sequence's pictures need of one finished point.
struct PointDone {
    /// Its place among the sequence's points.
    order: usize,
    label: String,
    per_frame: Vec<FrameQuality>,
    /// facecodec's per-frame tracking error (empty for the others).
    tracking: Vec<Option<f64>>,
    sheet: SheetRow,
}

fn label(spec: &Spec) -> String {
    let (codec, setting) = codec_and_setting(spec);
    format!("{codec} {setting}")
}

fn codec_and_setting(spec: &Spec) -> (String, String) {
    match spec {
        Spec::Facecodec(o) => (
            FACECODEC.into(),
            facecodec_setting(o.bitrate_bps, o.texture_share),
        ),
        Spec::Compare(s) => (s.codec().into(), s.label()),
    }
}

/// Options that clap cannot check alone; repeated values are refused (two identical
/// points would be one curve and one picture twice).
fn check_options(args: &Args) -> Result<(), Failure> {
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
    if let Some(share) = args.texture_share {
        if !(0.0..=0.9).contains(&share) {
            return Err(usage(format!(
                "--texture-share: {share} is outside 0..=0.9"
            )));
        }
    }
    if let Some(q) = args.av1_crf.iter().find(|&&q| q > 63) {
        return Err(usage(format!("--av1-crf: {q} is outside libaom's 0..=63")));
    }
    if let Some(list) = &args.x264_kbps {
        if list.contains(&0) {
            return Err(usage("--x264-kbps: 0 kbit/s"));
        }
    }
    if args.jobs == Some(0) {
        return Err(usage("--jobs: at least 1"));
    }
    let repeated = |values: Vec<String>| {
        let mut seen = std::collections::BTreeSet::new();
        values.into_iter().find(|v| !seen.insert(v.clone()))
    };
    let checks = [
        (
            "--rates",
            repeated(args.rates.iter().map(|r| r.to_string()).collect()),
        ),
        (
            "--av1-crf",
            repeated(args.av1_crf.iter().map(|q| q.to_string()).collect()),
        ),
        (
            "--x264-kbps",
            repeated(
                args.x264_kbps
                    .iter()
                    .flatten()
                    .map(|k| k.to_string())
                    .collect(),
            ),
        ),
    ];
    for (option, value) in checks {
        if let Some(v) = value {
            return Err(usage(format!("{option}: {v} is given twice")));
        }
    }
    Ok(())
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
    // By sequence, each one's points in the order its shard wrote them.
    rows.sort_by(|a, b| a.sequence.cmp(&b.sequence));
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
    progress: &dyn Progress,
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
            None => match ffmpeg.x264_min_kbps(original, workdir, progress) {
                Ok(m) => vec![m, 2 * m, 4 * m],
                Err(SweepError::Interrupted) => Vec::new(),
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
        let what = [row.sequence.as_str(), &row.codec, &row.setting]
            .iter()
            .filter(|s| !s.is_empty())
            .copied()
            .collect::<Vec<_>>()
            .join(" ");
        return format!("{what}: {}", row.error);
    }
    let f = |v: Option<f64>, digits: usize| v.map_or("-".into(), |v| format!("{v:.digits$}"));
    let tracking = row
        .tracking_error_p95_pct
        .map_or(String::new(), |p| format!("  tracking p95 {p:.1} % IOD"));
    format!(
        "{:<16} {:<11} {:<27} {:>6} bit/s all-in ({:>5} after start-up)  face {} dB  frame {} dB  <15 dB: {}{tracking}  enc {} fps  dec {} fps",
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
    c.points.sort_by_key(|p| p.order);
    if args.per_frame && !c.points.is_empty() {
        let curves: Vec<(String, Vec<FrameQuality>)> = c
            .points
            .iter()
            .map(|p| (p.label.clone(), p.per_frame.clone()))
            .collect();
        // facecodec's tracking error per frame, after the face PSNR columns.
        let tracking: Vec<(&String, &Vec<Option<f64>>)> = c
            .points
            .iter()
            .filter(|p| !p.tracking.is_empty())
            .map(|p| (&p.label, &p.tracking))
            .collect();
        plot::per_frame(name, &curves, &args.out.join(format!("{name}.frames.png")))?;
        let mut w = csv::Writer::from_path(args.out.join(format!("{name}.frames.csv")))?;
        let mut header = vec!["frame".to_string()];
        header.extend(curves.iter().map(|(l, _)| format!("{l} face_psnr_db")));
        header.extend(
            tracking
                .iter()
                .map(|(l, _)| format!("{l} tracking_error_pct")),
        );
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
            for (_, t) in &tracking {
                record.push(
                    t.get(i)
                        .copied()
                        .flatten()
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
        rows.extend(
            c.points
                .iter_mut()
                .map(|PointDone { sheet: row, .. }| SheetRow {
                    label: std::mem::take(&mut row.label),
                    frames: std::mem::take(&mut row.frames),
                }),
        );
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

/// What every worker shares.
struct Context<'a> {
    args: &'a Args,
    schedule: &'a Schedule,
    bar: &'a ProgressBar,
    model: &'a candide::Model,
    sequences: &'a [PathBuf],
    ffmpeg: Option<&'a Ffmpeg>,
    workdir: &'a Path,
}

/// One job's progress: on the bar, and counted, so that whatever a job that ends early
/// did not do can be settled.
struct Counted<'a> {
    bar: &'a ProgressBar,
    done: AtomicU64,
}

impl Progress for Counted<'_> {
    fn advance(&self, frames: u64) {
        self.done.fetch_add(frames, Ordering::Relaxed);
        self.bar.inc(frames);
    }
    fn stop(&self) -> bool {
        interrupt::interrupted()
    }
}

/// A panic's message, for the row of the job it ended.
fn panic_message(payload: Box<dyn std::any::Any + Send>) -> SweepError {
    let text = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "no message".into());
    SweepError::Panicked(text)
}

impl Context<'_> {
    /// Runs one job and sends what it gave; false: the main thread is gone.
    fn run_job(&self, job: Job, tx: &crossbeam_channel::Sender<Message>) -> bool {
        let progress = Counted {
            bar: self.bar,
            done: AtomicU64::new(0),
        };
        match job {
            Job::Load(i) => {
                let mut notices = Vec::new();
                let loaded =
                    catch_unwind(AssertUnwindSafe(|| self.load(i, &progress, &mut notices)))
                        .unwrap_or_else(|p| Err(panic_message(p)));
                let (result, points) = match loaded {
                    Ok((l, p)) => (Ok(l), Some(p)),
                    Err(e) => (Err(e), None),
                };
                // The main thread hears of the sequence before any of its points.
                let sent = tx
                    .send(Message::Loaded {
                        sequence: i,
                        result,
                        notices,
                        advanced: progress.done.load(Ordering::Relaxed),
                    })
                    .is_ok();
                self.schedule.loaded(i, points);
                sent
            }
            Job::Point {
                sequence,
                original,
                sheet_indices,
                order,
                spec,
            } => {
                let result = catch_unwind(AssertUnwindSafe(|| match (spec, self.ffmpeg) {
                    (Spec::Facecodec(options), _) => {
                        facecodec(&original, self.model, options, &sheet_indices, &progress)
                    }
                    (Spec::Compare(s), Some(f)) => {
                        f.run(&original, s, self.workdir, &sheet_indices, &progress)
                    }
                    (Spec::Compare(_), None) => Err(SweepError::Ffmpeg("no ffmpeg".into())),
                }))
                .unwrap_or_else(|p| Err(panic_message(p)));
                // A point that ended early leaves its share of the bar done all the same.
                let planned = work_frames(original.frames.len() as u64);
                self.bar
                    .inc(planned.saturating_sub(progress.done.load(Ordering::Relaxed)));
                tx.send(Message::Point {
                    sequence,
                    order,
                    spec,
                    result: result.map(Box::new),
                })
                .is_ok()
            }
        }
    }

    /// Reads sequence `i` and plans its points.
    fn load(
        &self,
        i: usize,
        progress: &dyn Progress,
        notices: &mut Vec<String>,
    ) -> Result<(Loaded, Points), SweepError> {
        let o = Original::load(&self.sequences[i], progress)?;
        let indices = if self.args.sheets {
            o.sheet_indices(SHEET_FRAMES)
        } else {
            Vec::new()
        };
        let mut specs: Vec<Spec> = self
            .args
            .rates
            .iter()
            .map(|&bitrate_bps| {
                Spec::Facecodec(FacecodecOptions {
                    bitrate_bps,
                    texture_share: self.args.texture_share,
                })
            })
            .collect();
        if let Some(f) = self.ffmpeg {
            specs.extend(compare_specs(
                self.args,
                f,
                &o,
                self.workdir,
                progress,
                notices,
            ));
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
        Ok((
            loaded,
            Points {
                original: Arc::new(o),
                sheet_indices: Arc::new(indices),
                specs,
            },
        ))
    }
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
    }
    check_options(args)?;
    // The outputs are named by the sequence's file name: two of one name would mix.
    let mut names: BTreeMap<String, &Path> = BTreeMap::new();
    for p in &sequences {
        if let Some(other) = names.insert(name_of(p), p) {
            return Err(usage(format!(
                "{} and {} have the same name: the CSV and the pictures name a sequence by its file name; rename one",
                other.display(),
                p.display()
            )));
        }
    }
    if let (true, Some((k, n))) = (sequences.is_empty(), args.shard) {
        // A batch array larger than the corpus: this shard has nothing to do, which is
        // not a failure; its CSV (a header) still merges.
        create_out(&args.out)?;
        write_sorted(&args.out.join("sweep.csv"), &[])?;
        eprintln!("sweep: shard {k}/{n} has no sequences: an empty sweep.csv");
        return Ok(true);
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
        .min(256);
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

    let context = Context {
        args,
        schedule: &schedule,
        bar: &bar,
        model: &model,
        sequences: &sequences,
        ffmpeg: ffmpeg.as_ref(),
        workdir: &workdir,
    };
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            let tx = tx.clone();
            let context = &context;
            scope.spawn(move || {
                while let Some(job) = context.schedule.next(&interrupt::interrupted) {
                    if !context.run_job(job, &tx) {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for message in rx.iter() {
            // The row's place in the CSV (sequence, point), and the row.
            let (key, row) = match message {
                Message::Loaded {
                    sequence,
                    result,
                    notices,
                    advanced,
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
                        Err(e) => {
                            // What it read stays counted; its points will not run.
                            bar.set_length(
                                (bar.length().unwrap_or(0) + advanced)
                                    .saturating_sub(planned[sequence]),
                            );
                            if matches!(e, SweepError::Interrupted) {
                                continue;
                            }
                            planned_points_total =
                                planned_points_total.saturating_sub(points_per_sequence);
                            bar.set_message(points_message(done_points, planned_points_total));
                            let name = name_of(&sequences[sequence]);
                            ((sequence, 0), Row::failed(&name, "", "", e))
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
                            c.points.push(PointDone {
                                order,
                                label: label(&spec),
                                per_frame: p.per_frame,
                                tracking: p.tracking,
                                sheet,
                            });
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
                    ((sequence, order), row)
                }
            };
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
