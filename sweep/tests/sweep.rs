//! `sweep` as a user runs it, on the committed clip, checked against an independent
//! encode and decode through the libraries (not the sweep's own code) and the quality
//! meter finding the face on every frame itself.

use candide::Model;
use facecodec_decoder::{Decoder, Output};
use facecodec_encoder::calibration::mapping_error;
use facecodec_encoder::{Encoder, EncoderConfig, EncoderOutput};
use facecodec_quality::{FaceRegion, QualityMeter};
use facecodec_sweep::point::TrackingSummary;
use facecodec_sweep::row::{read_csv, Row};
use facecodec_tests::cli::{run, temp_dir};
use facecodec_tests::fixture;
use facecodec_video::read_all;
use std::path::Path;

const SWEEP: &str = env!("CARGO_BIN_EXE_sweep");

/// What the libraries give for one rate, found without the sweep.
struct Independent {
    parameter_bps: f64,
    all_in_bps: f64,
    after_startup_bps: f64,
    startup_bytes: u64,
    windows_over: u64,
    face_psnr_db: f64,
    face_psnr_pooled_db: f64,
    frame_psnr_db: f64,
    face_frames: u64,
    below_15: u64,
    tracking: Option<TrackingSummary>,
}

fn independent(clip: &Path, bitrate: f64) -> Independent {
    let (format, frames) = read_all(clip).unwrap();
    let mut config = EncoderConfig::new(format);
    config.bitrate_bps = bitrate;
    config.frame_count = Some(frames.len() as u64);
    let mut encoder = Encoder::new(Model::candide3(), config).unwrap();
    let mut stream = facecodec_protocol::signature().to_vec();
    for f in &frames {
        encoder.send_frame(f.clone()).unwrap();
        while let Some(o) = encoder.receive() {
            if let EncoderOutput::Packet(p) = o {
                stream.extend(&p.data);
            }
        }
    }
    let stats = encoder.flush().unwrap();
    while let Some(p) = encoder.receive_packet() {
        stream.extend(&p.data);
    }
    assert_eq!(stats.total_bytes, stream.len() as u64);
    let mut decoder = Decoder::new(Model::candide3());
    decoder.send_bytes(&stream);
    decoder.end_of_input();
    let mut meter = QualityMeter::new(&format).unwrap();
    let mut region = FaceRegion::new(&format).unwrap();
    let mut tracking = Vec::new();
    let mut n = 0;
    while let Some(o) = decoder.receive().unwrap() {
        if let Output::Frame(f) = o {
            let original = &frames[f.index as usize];
            meter.add(f.index, &f.frame, original).unwrap();
            let face = region.find(original).unwrap().unwrap();
            let (state, camera) = decoder.state(&f.values).unwrap();
            let e = mapping_error(&Model::candide3(), &camera, &state, &face.landmarks).unwrap();
            tracking.push(Some(e.mean_percent));
            n += 1;
        }
    }
    assert_eq!(n, frames.len());
    let q = meter.summary();
    Independent {
        parameter_bps: stats.parameter_bitrate_bps,
        all_in_bps: stats.total_bitrate_bps,
        after_startup_bps: stats.after_texture_bitrate_bps,
        startup_bytes: stats.texture_bytes,
        windows_over: stats.window_violations + stats.window_10s_violations,
        face_psnr_db: q.face_psnr_db.unwrap(),
        face_psnr_pooled_db: q.face_psnr_pooled_db.unwrap(),
        frame_psnr_db: q.frame_psnr_db,
        face_frames: q.face_psnr_frames,
        below_15: q.face_frames_below_15_db,
        tracking: TrackingSummary::of(&tracking),
    }
}

fn close(a: Option<f64>, b: f64, what: &str) {
    let a = a.unwrap_or_else(|| panic!("{what}: empty"));
    assert!(
        (a - b).abs() <= 1e-9 * b.abs().max(1.0),
        "{what}: sweep {a}, library {b}"
    );
}

fn png_size(path: &Path) -> (u32, u32) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (img.width(), img.height())
}

#[test]
fn sweep_of_the_committed_clip_matches_the_libraries_and_writes_its_pictures() {
    let dir = temp_dir("sweep", "clip");
    let clip = fixture("carphone_clip_qcif.y4m");
    let missing = dir.join("missing.y4m");
    let out = dir.join("out (with a space)");
    let result = run(
        SWEEP,
        &[
            clip.to_str().unwrap(),
            missing.to_str().unwrap(),
            "--rates",
            "300,1000",
            "--out",
            out.to_str().unwrap(),
            "--sheets",
            "--per-frame",
            "-q",
        ],
        b"",
    );
    let stderr = String::from_utf8_lossy(&result.stderr);
    // The missing sequence is a row with its error; the sweep went on, and says so in
    // its exit status.
    assert_eq!(result.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("1 of 3 rows are errors"), "{stderr}");

    let text = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    assert!(text.ends_with('\n'));
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 4, "{text}");
    assert_eq!(
        lines[0],
        "sequence,codec,setting,frames,size,target_bps,parameter_bps,all_in_bps,\
         after_startup_bps,startup_bytes,face_psnr_db,face_psnr_pooled_db,frame_psnr_db,\
         face_frames,frames_below_15_db,encode_fps,decode_fps,windows_over,\
         tracking_error_median_pct,tracking_error_p95_pct,tracking_error_max_pct,\
         tracking_error_worst_frame,tracking_error_tracker_only_median_pct,\
         tracking_error_tracker_only_p95_pct,tracking_error_tracker_only_max_pct,\
         mesh_frames,error"
    );
    let rows = read_csv(&out.join("sweep.csv")).unwrap();
    // In the order asked: the clip at 300 and 1000 bit/s, then the missing sequence.
    assert_eq!(rows[2].sequence, "missing");
    assert_eq!(rows[2].codec, "");
    assert!(rows[2].error.contains("cannot open"), "{:?}", rows[2]);
    assert_eq!(rows[2].face_psnr_db, None);

    for (row, rate) in rows[..2].iter().zip([300.0, 1000.0]) {
        assert!(row.is_ok(), "{row:?}");
        assert_eq!(row.sequence, "carphone_clip_qcif");
        assert_eq!(row.codec, "facecodec");
        assert_eq!(row.setting, format!("{rate} bit/s"));
        assert_eq!(row.frames, Some(30));
        assert_eq!(row.size, "176x144");
        assert_eq!(row.target_bps, Some(rate));
        let lib = independent(&clip, rate);
        close(row.parameter_bps, lib.parameter_bps, "parameter bit/s");
        close(row.all_in_bps, lib.all_in_bps, "all-in bit/s");
        close(
            row.after_startup_bps,
            lib.after_startup_bps,
            "after start-up bit/s",
        );
        assert_eq!(row.startup_bytes, Some(lib.startup_bytes));
        assert_eq!(row.windows_over, Some(lib.windows_over));
        close(row.face_psnr_db, lib.face_psnr_db, "face PSNR");
        close(
            row.face_psnr_pooled_db,
            lib.face_psnr_pooled_db,
            "pooled face PSNR",
        );
        close(row.frame_psnr_db, lib.frame_psnr_db, "frame PSNR");
        assert_eq!(row.face_frames, Some(lib.face_frames));
        assert_eq!(row.frames_below_15_db, Some(lib.below_15));
        let t = lib.tracking.unwrap();
        close(row.tracking_error_median_pct, t.median, "tracking median");
        close(row.tracking_error_p95_pct, t.p95, "tracking p95");
        close(row.tracking_error_max_pct, t.max, "tracking max");
        assert_eq!(row.tracking_error_worst_frame, Some(t.worst_frame));
        // The calibration figure is 2-4 % on a good fit; a tracked clip stays near it.
        assert!(t.median > 0.5 && t.median < 10.0, "{t:?}");
        // A face codec's figures, not zeros.
        assert!(lib.face_psnr_db > 20.0 && lib.face_frames == 30, "{row:?}");
        assert!(row.encode_fps.is_some_and(|f| f > 0.0) && row.decode_fps.is_some_and(|f| f > 0.0));
    }
    assert!(rows[1].parameter_bps > rows[0].parameter_bps);

    assert_eq!(png_size(&out.join("sweep.png")), (1480, 800));
    let (w, h) = png_size(&out.join("carphone_clip_qcif.sheet.png"));
    // A label column and five frames twice their size, three rows (original, two rates).
    assert!(w > 5 * 352 && h >= 3 * 288, "{w}x{h}");
    assert_eq!(
        png_size(&out.join("carphone_clip_qcif.frames.png")),
        (1480, 600)
    );
    let per_frame = std::fs::read_to_string(out.join("carphone_clip_qcif.frames.csv")).unwrap();
    assert_eq!(per_frame.lines().count(), 31);
    // The per-frame mean is the row's mean.
    let mean: f64 = per_frame
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap().parse::<f64>().unwrap())
        .sum::<f64>()
        / 30.0;
    close(rows[1].face_psnr_db, mean, "per-frame mean");

    // Shards merge: two copies of the rows, one header, the plots.
    let merged = dir.join("merged");
    let csv = out.join("sweep.csv");
    let result = run(
        SWEEP,
        &[
            "--merge",
            csv.to_str().unwrap(),
            csv.to_str().unwrap(),
            "--out",
            merged.to_str().unwrap(),
            "-q",
        ],
        b"",
    );
    assert!(
        result.status.success(),
        "{}",
        String::from_utf8_lossy(&result.stderr)
    );
    let both: Vec<Row> = read_csv(&merged.join("sweep.csv")).unwrap();
    // By sequence, each one's rows in the order of the files.
    let mut expected = [rows.clone(), rows].concat();
    expected.sort_by(|a, b| a.sequence.cmp(&b.sequence));
    assert_eq!(both, expected);
    assert_eq!(both[0], both[2]);
    assert_eq!(png_size(&merged.join("sweep.png")), (1480, 800));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_options_are_usage_errors_before_any_work() {
    let clip = fixture("carphone_clip_qcif.y4m");
    let dir = temp_dir("sweep", "usage");
    for (args, says) in [
        (vec!["--rates", "50"], "outside"),
        (vec!["--shard", "3/2"], "K/N"),
        (vec!["--rates", "abc"], "invalid"),
        (vec!["--rates", "300,1000,300"], "300 is given twice"),
        (vec!["--av1-crf", "70"], "outside libaom's 0..=63"),
        (vec!["--jobs", "0"], "at least 1"),
        (vec!["--merge", "--sheets"], "cannot be used with"),
        (
            vec!["--texture-share", "1.5"],
            "--texture-share: 1.5 is outside 0..=0.9",
        ),
        (
            vec!["--merge", "--texture-share", "0"],
            "cannot be used with",
        ),
    ] {
        let mut all = vec![clip.to_str().unwrap(), "--out", dir.to_str().unwrap()];
        all.extend(args.iter().copied());
        let r = run(SWEEP, &all, b"");
        let stderr = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
    assert!(!dir.join("sweep.csv").exists());
    // A CSV that is not a sweep's is refused by --merge, by name.
    let other = dir.join("other.csv");
    std::fs::write(&other, "sequence,codec\na,b\n").unwrap();
    let r = run(
        SWEEP,
        &[
            "--merge",
            other.to_str().unwrap(),
            "--out",
            dir.join("m").to_str().unwrap(),
        ],
        b"",
    );
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("other.csv: not a sweep.csv of this version"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn without_ffmpeg_the_comparison_is_a_notice_and_the_rest_runs() {
    let clip = fixture("carphone_clip_qcif.y4m");
    let dir = temp_dir("sweep", "no-ffmpeg");
    let empty = dir.join("bin");
    std::fs::create_dir_all(&empty).unwrap();
    let out = dir.join("out");
    let result = std::process::Command::new(SWEEP)
        .args([
            clip.to_str().unwrap(),
            "--rates",
            "1000",
            "--compare-ffmpeg",
            "-q",
        ])
        .arg("--out")
        .arg(&out)
        .env("PATH", &empty)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(result.status.success(), "{stderr}");
    assert_eq!(
        stderr.trim(),
        "sweep: no comparison with AV1 and x264: ffmpeg is not on PATH (Debian: apt-get install ffmpeg)"
    );
    let rows = read_csv(&out.join("sweep.csv")).unwrap();
    assert_eq!(rows.len(), 1);
    assert!(
        rows[0].is_ok() && rows[0].codec == "facecodec",
        "{:?}",
        rows[0]
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `.ci/run` skips this where ffmpeg lacks either encoder (CI installs no ffmpeg).
#[test]
#[ignore = "needs ffmpeg with libaom-av1 and libx264 on PATH"]
fn ffmpeg_comparison_points_are_measured_on_the_same_frames() {
    let clip = fixture("carphone_clip_qcif.y4m");
    let dir = temp_dir("sweep", "ffmpeg");
    let out = dir.join("out");
    let result = run(
        SWEEP,
        &[
            clip.to_str().unwrap(),
            "--rates",
            "1000",
            "--compare-ffmpeg",
            "--av1-crf",
            "63,50",
            "--sheets",
            "--out",
            out.to_str().unwrap(),
            "-q",
        ],
        b"",
    );
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(result.status.success(), "{stderr}");
    assert!(stderr.is_empty(), "{stderr}");
    let rows = read_csv(&out.join("sweep.csv")).unwrap();
    let codecs: Vec<(&str, &str)> = rows
        .iter()
        .map(|r| (r.codec.as_str(), r.setting.as_str()))
        .collect();
    // x264's rates: the lowest it accepts for this clip (one above what it says), 2 and 4
    // times it.
    let x264: Vec<f64> = rows
        .iter()
        .filter(|r| r.codec == "libx264")
        .filter_map(|r| r.target_bps)
        .collect();
    assert_eq!(x264.len(), 3, "{codecs:?}");
    assert_eq!((x264[1], x264[2]), (2.0 * x264[0], 4.0 * x264[0]));
    assert_eq!(
        &codecs[..3],
        &[
            ("facecodec", "1000 bit/s"),
            ("libaom-av1", "crf 63"),
            ("libaom-av1", "crf 50")
        ]
    );
    for r in &rows {
        assert!(r.is_ok(), "{r:?}");
        assert_eq!(r.frames, Some(30));
        assert_eq!(
            r.face_frames,
            Some(30),
            "the same masks for every codec: {r:?}"
        );
        let (all, after, startup) = (
            r.all_in_bps.unwrap(),
            r.after_startup_bps.unwrap(),
            r.startup_bytes.unwrap(),
        );
        // All-in is every byte over the clip's 30 frames at 30000/1001 fps: the start-up
        // packet, what comes after it, and for facecodec its signature and Header.
        let seconds = 30.0 * 1001.0 / 30000.0;
        let rest_bytes = (all - after) * seconds / 8.0 - startup as f64;
        if r.codec == "facecodec" {
            assert!(
                rest_bytes > 8.0 && rest_bytes < 1000.0,
                "{rest_bytes}: {r:?}"
            );
        } else {
            assert!(rest_bytes.abs() < 1e-6, "{rest_bytes}: {r:?}");
        }
        assert!(after > 0.0 && startup > 0, "{r:?}");
        assert!(
            r.face_psnr_db.unwrap() > 18.0 && r.face_psnr_db.unwrap() < 60.0,
            "{r:?}"
        );
    }
    let av1 = |setting: &str| rows.iter().find(|r| r.setting == setting).unwrap();
    // A finer quantiser costs more and looks better.
    assert!(av1("crf 50").all_in_bps > av1("crf 63").all_in_bps);
    assert!(av1("crf 50").face_psnr_db > av1("crf 63").face_psnr_db);
    // The sheet has the original and six points.
    let sheet = image::open(out.join("carphone_clip_qcif.sheet.png")).unwrap();
    assert!(sheet.height() >= 7 * 288);
    std::fs::remove_dir_all(&dir).unwrap();
}
