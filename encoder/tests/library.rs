//! The encoder library as a program drives it: timestamps mapped onto frame slots, a
//! wait for a face, re-fits on request, the maximum packet size.

use candide::{Frame, Model};
use facecodec_encoder::calibration::{Calibration, Calibrator};
use facecodec_encoder::{
    EncodedPacket, Encoder, EncoderConfig, EncoderOutput, FrameReport, Notice, PacketKind,
};
use facecodec_tests::{fixture, moved_left};
use facecodec_video::read_all;
use std::time::Duration;

fn clip() -> (facecodec_video::VideoFormat, Vec<Frame>, Calibration) {
    let (format, frames) = read_all(fixture("carphone_clip_qcif.y4m")).unwrap();
    let cal = Calibration::read(
        &fixture("carphone_clip_qcif.calibration.json"),
        &Model::candide3(),
    )
    .unwrap();
    (format, frames, cal)
}

/// A calibrator that finds no face in a flat frame, and the committed fit elsewhere.
struct Scripted(Calibration);

impl Calibrator for Scripted {
    fn calibrate(
        &mut self,
        frame: &Frame,
    ) -> Result<Option<Calibration>, facecodec_encoder::EncoderError> {
        let flat = frame.y.data.iter().all(|&v| v == frame.y.data[0]);
        Ok((!flat).then(|| self.0.clone()))
    }
}

/// What the encoder asked of a calibrator, in order.
#[derive(Debug, Clone, PartialEq)]
enum Call {
    Calibrate,
    Reset,
    /// The pose of the state to follow (3 rotations, 3 translations).
    Follow([f64; 6]),
}

/// [`Scripted`], keeping the calls it gets.
struct Recording(Scripted, std::sync::Arc<std::sync::Mutex<Vec<Call>>>);

impl Calibrator for Recording {
    fn calibrate(
        &mut self,
        frame: &Frame,
    ) -> Result<Option<Calibration>, facecodec_encoder::EncoderError> {
        self.1.lock().unwrap().push(Call::Calibrate);
        self.0.calibrate(frame)
    }

    fn reset(&mut self) {
        self.1.lock().unwrap().push(Call::Reset);
    }

    fn follow(&mut self, state: &candide::FaceState, _camera: &candide::Camera) {
        self.1
            .lock()
            .unwrap()
            .push(Call::Follow(state.pose.to_array()));
    }
}

struct Run {
    packets: Vec<EncodedPacket>,
    notices: Vec<Notice>,
    reports: Vec<FrameReport>,
}

impl Run {
    /// The slots the reports came for, in order.
    fn slots(&self) -> Vec<u64> {
        self.reports.iter().map(|r| r.frame).collect()
    }
}

fn drain(encoder: &mut Encoder, run: &mut Run) {
    while let Some(o) = encoder.receive() {
        match o {
            EncoderOutput::Packet(p) => run.packets.push(p),
            EncoderOutput::Notice(n) => run.notices.push(n),
            EncoderOutput::Report(r) => run.reports.push(*r),
        }
    }
}

fn new_run() -> Run {
    Run {
        packets: Vec::new(),
        notices: Vec::new(),
        reports: Vec::new(),
    }
}

/// Every frame of `input` through the encoder, and what came out, to the flush.
fn run_through(encoder: &mut Encoder, input: &[Frame]) -> Run {
    let mut run = new_run();
    for f in input {
        encoder.send_frame(f.clone()).unwrap();
        drain(encoder, &mut run);
    }
    encoder.flush().unwrap();
    drain(encoder, &mut run);
    run
}

/// Frames at their capture times: a late frame leaves skipped slots, an early one is
/// not used, a clock jump skips at most 10 s, and waiting for a face keeps every frame.
#[test]
fn timestamps_map_frames_onto_slots() {
    let (format, frames, cal) = clip();
    let fps = format.fps_f64();
    let at = |slot: f64| Duration::from_secs_f64(100.0 + slot / fps);
    let mut config = EncoderConfig::new(format);
    config.frame_reports = true;
    // Two flat frames first: the face is found in the third, at slot 2.
    let blank = Frame::filled(format.width, format.height, 60, 128, 128);
    let mut encoder =
        Encoder::with_calibrator(Model::candide3(), config, Box::new(Scripted(cal))).unwrap();
    let mut run = new_run();
    let mut times = vec![0.0, 1.0];
    let mut inputs = vec![blank.clone(), blank];
    // Frames 0..10 on time, then slots 10 and 11 missed, a frame early (in slot 12's
    // place twice), then a 60-s jump of the clock.
    for k in 0..10 {
        times.push(2.0 + k as f64);
        inputs.push(frames[k].clone());
    }
    times.extend([14.0, 14.2, 15.0, 15.0 + 60.0 * fps, 16.0 + 60.0 * fps]);
    inputs.extend(frames[10..15].iter().cloned());
    for (t, f) in times.iter().zip(inputs) {
        encoder.send_frame_at(f, at(*t)).unwrap();
        drain(&mut encoder, &mut run);
    }
    let stats = encoder.flush().unwrap();
    drain(&mut encoder, &mut run);
    assert!(run.notices.contains(&Notice::WaitingForFace { input: 0 }));
    assert!(
        run.notices.contains(&Notice::FaceFound {
            input: 2,
            copies: 2
        }),
        "{:?}",
        run.notices
    );
    // Slots 0..=11 from the wait and the frames on time, no frame dropped after the face.
    assert_eq!(&run.slots()[..12], &(0..12).collect::<Vec<u64>>()[..]);
    assert!(run.notices.contains(&Notice::MissingFrames {
        first: 12,
        count: 2
    }));
    assert!(run.notices.contains(&Notice::EarlyFrame { input: 13 }));
    let max_gap = (10.0 * fps).round() as u64;
    assert!(
        run.notices.contains(&Notice::MissingFrames {
            first: 16,
            count: max_gap
        }),
        "a clock jump skips at most 10 s: {:?}",
        run.notices
    );
    // After the jump the frames keep their spacing.
    assert_eq!(
        &run.slots()[12..],
        &[14, 15, 16 + max_gap, 17 + max_gap],
        "{:?}",
        run.notices
    );
    let last = *run.slots().last().unwrap();
    assert_eq!(stats.frames, last + 1);
    assert_eq!(stats.missing_frames, 2 + max_gap);
    assert_eq!(stats.frames_before_face, 2);
}

/// A live camera's stream starts at the face: the wait before it is not sent as a
/// burst of copies (which would arrive at once and delay the call by the wait).
#[test]
fn without_backfill_timed_frames_start_the_stream_at_the_face() {
    let (format, frames, cal) = clip();
    let fps = format.fps_f64();
    let at = |slot: f64| Duration::from_secs_f64(100.0 + slot / fps);
    let mut config = EncoderConfig::new(format);
    config.frame_reports = true;
    config.backfill_before_face = false;
    let blank = Frame::filled(format.width, format.height, 60, 128, 128);
    let mut encoder =
        Encoder::with_calibrator(Model::candide3(), config, Box::new(Scripted(cal))).unwrap();
    let mut run = new_run();
    // 45 flat frames (1.5 s without a face), then 10 frames on time.
    for k in 0..45 {
        encoder.send_frame_at(blank.clone(), at(k as f64)).unwrap();
        drain(&mut encoder, &mut run);
    }
    for k in 0..10 {
        encoder
            .send_frame_at(frames[k].clone(), at(45.0 + k as f64))
            .unwrap();
        drain(&mut encoder, &mut run);
    }
    let stats = encoder.flush().unwrap();
    drain(&mut encoder, &mut run);
    assert_eq!(run.slots(), (0..10).collect::<Vec<u64>>());
    assert_eq!(stats.frames, 10);
    assert_eq!(stats.frames_before_face, 45);
    assert!(!run
        .notices
        .iter()
        .any(|n| matches!(n, Notice::FaceFound { .. } | Notice::MissingFrames { .. })));
}

/// After a loss the search for the face starts where it was last tracked (a face
/// leaving the frame is found from there, not by searching the whole frame): the
/// calibrator is told to follow the held state before it is asked again.
#[test]
fn the_search_after_a_loss_follows_the_face_from_where_it_was_held() {
    let (format, frames, cal) = clip();
    let mut config = EncoderConfig::new(format);
    config.frame_reports = true;
    let calls = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let calibrator = Recording(Scripted(cal), calls.clone());
    let mut encoder =
        Encoder::with_calibrator(Model::candide3(), config, Box::new(calibrator)).unwrap();
    let flat = Frame::filled(frames[0].width(), frames[0].height(), 128, 128, 128);
    let mut input: Vec<Frame> = frames[..10].to_vec();
    input.extend(std::iter::repeat_n(flat, 6));
    input.extend(frames.iter().cloned());
    let run = run_through(&mut encoder, &input);
    let calls = calls.lock().unwrap().clone();
    let lost = run
        .reports
        .iter()
        .find(|r| r.analysis.event.is_some())
        .expect("the flat frames lose the face");
    // The frame calibration of slot 0, then the loss's first search, told where to look.
    assert_eq!(calls.first(), Some(&Call::Calibrate), "{calls:?}");
    let follows: Vec<[f64; 6]> = calls
        .iter()
        .filter_map(|c| match c {
            Call::Follow(pose) => Some(*pose),
            _ => None,
        })
        .collect();
    assert!(!calls.contains(&Call::Reset), "{calls:?}");
    assert_eq!(follows.len(), 1, "one loss, one follow: {calls:?}");
    let at = calls.iter().position(|c| matches!(c, Call::Follow(_)));
    assert_eq!(
        at.and_then(|k| calls.get(k + 1)),
        Some(&Call::Calibrate),
        "{calls:?}"
    );
    // Where the decoder holds the face: the lost frame's parameters (the last good ones).
    for (k, (&followed, &held)) in follows[0].iter().zip(&lost.parameters).enumerate() {
        assert!(
            (followed - held as f64).abs() < 1e-4,
            "pose {k}: followed {followed}, held {held}"
        );
    }
}

/// A face whose light fell to 40 % (a lamp switched off) is still a face: only a frame
/// without the face's contrast (covered, blank) is a loss for want of contrast.
#[test]
fn a_dimmed_face_is_tracked_and_a_flat_frame_is_not() {
    let (format, frames, cal) = clip();
    let config = EncoderConfig::new(format);
    let mut encoder =
        Encoder::with_calibrator(Model::candide3(), config, Box::new(Scripted(cal))).unwrap();
    let dimmed: Vec<Frame> = frames
        .iter()
        .map(|f| {
            let mut d = f.clone();
            d.y.data
                .iter_mut()
                .for_each(|v| *v = 16 + ((*v as f32 - 16.0) * 0.4).round() as u8);
            d
        })
        .collect();
    let flat = Frame::filled(frames[0].width(), frames[0].height(), 128, 128, 128);
    let mut input: Vec<Frame> = frames[..10].to_vec();
    input.extend(dimmed.iter().cloned());
    input.push(flat);
    let run = run_through(&mut encoder, &input);
    let lost: Vec<&Notice> = run
        .notices
        .iter()
        .filter(|n| matches!(n, Notice::TrackingLost { .. }))
        .collect();
    let flat_slot = input.len() as u64 - 1;
    assert!(
        matches!(lost.first(), Some(Notice::TrackingLost { frame, reason })
            if *frame == flat_slot && reason.contains("contrast")),
        "{lost:?}"
    );
}

/// While the face is lost, a face the mesh sees (but that is no frontal, whole face to
/// recalibrate on) is where the frame's analysis starts: a face back 40 pels from where
/// it was held is tracked at once, not shown as the mesh's fit.
#[test]
fn a_face_seen_while_lost_is_where_the_analysis_starts() {
    let (format, frames, _) = clip();
    let mut config = EncoderConfig::new(format);
    config.frame_reports = true;
    config.reinit.min_gap_frames = 1;
    // Every re-fit is turned too far to recalibrate on: the mesh's fits are only seen.
    config.reinit.max_refit_rotation_deg = 0.0;
    let mut encoder = Encoder::new(Model::candide3(), config).unwrap();
    let flat = Frame::filled(frames[0].width(), frames[0].height(), 128, 128, 128);
    let mut input: Vec<Frame> = frames[..10].to_vec();
    input.extend(std::iter::repeat_n(flat, 6));
    input.extend(frames[10..].iter().map(|f| moved_left(f, 40)));
    let Run {
        reports, notices, ..
    } = run_through(&mut encoder, &input);
    let back = reports.iter().find(|r| r.frame == 16).expect("slot 16");
    assert!(back.consulted_mesh, "the mesh looked at the face's return");
    assert!(
        back.analysis.event.is_none(),
        "tracked at its return: {:?}, {notices:?}",
        back.analysis.event
    );
    assert!(
        !notices
            .iter()
            .any(|n| matches!(n, Notice::Recalibrated { .. })),
        "{notices:?}"
    );
}

/// No texture patch goes out within a second of a lost frame: a patch becomes the
/// picture later frames are drawn from, and a fit that has not settled would paint its
/// misfit into all of them. (In this clip, without the rule, one goes 28 frames after
/// the loss.)
#[test]
fn no_patch_is_made_while_the_track_settles_after_a_loss() {
    let (format, frames, cal) = clip();
    let mut config = EncoderConfig::new(format);
    config.frame_reports = true;
    let mut encoder =
        Encoder::with_calibrator(Model::candide3(), config, Box::new(Scripted(cal))).unwrap();
    let flat = Frame::filled(frames[0].width(), frames[0].height(), 128, 128, 128);
    // A still face for 3 s (the patch budget fills), 6 flat frames, then the clip's
    // moving face three times over, forwards and back.
    let mut input: Vec<Frame> = std::iter::repeat_n(frames[0].clone(), 90).collect();
    input.extend(std::iter::repeat_n(flat, 6));
    for _ in 0..3 {
        input.extend(frames.iter().cloned());
        input.extend(frames.iter().rev().cloned());
    }
    let run = run_through(&mut encoder, &input);
    let patches: Vec<u64> = run
        .packets
        .iter()
        .filter_map(|p| match &p.packet {
            facecodec_protocol::Packet::ReferenceTexture(t)
                if t.codec == facecodec_protocol::texture_codec::RESIDUAL_PATCH =>
            {
                Some(t.frame_index)
            }
            _ => None,
        })
        .collect();
    let lost: Vec<u64> = run
        .reports
        .iter()
        .filter(|r| r.analysis.event.is_some())
        .map(|r| r.frame)
        .collect();
    // One second of the clip's 29.97 fps.
    let settle = 30;
    assert!(!lost.is_empty(), "the flat frames lose the face");
    assert!(
        patches.iter().any(|&p| p > lost[lost.len() - 1] + settle),
        "patches again once settled: {patches:?}, lost {lost:?}"
    );
    for &p in &patches {
        assert!(
            !lost.iter().any(|&l| l < p && p < l + settle),
            "a patch at {p}, lost at {lost:?}"
        );
    }
}

/// A calibrator whose first fit is the committed one and whose later fits draw the face
/// 1.4 times larger (as the mesh's fit of a turned head can).
struct Enlarging(Calibration, usize);

impl Calibrator for Enlarging {
    fn calibrate(
        &mut self,
        frame: &Frame,
    ) -> Result<Option<Calibration>, facecodec_encoder::EncoderError> {
        if frame.y.data.iter().all(|&v| v == frame.y.data[0]) {
            return Ok(None);
        }
        self.1 += 1;
        let mut fit = self.0.clone();
        if self.1 > 1 {
            fit.state.pose.scale *= 1.4;
        }
        Ok(Some(fit))
    }
}

/// The first analysis after a recalibration is not held to the fit as to a tracked
/// frame: where the fit's size is off, the analysis corrects it at once, and that is
/// no loss of the face.
#[test]
fn the_analysis_may_correct_a_recalibrated_fit_at_once() {
    let (format, frames, cal) = clip();
    let mut config = EncoderConfig::new(format);
    config.frame_reports = true;
    // A search at every frame: the re-fit comes as soon as the face is back.
    config.reinit.min_gap_frames = 1;
    let camera = cal.camera;
    let mut encoder =
        Encoder::with_calibrator(Model::candide3(), config, Box::new(Enlarging(cal, 0))).unwrap();
    let flat = Frame::filled(frames[0].width(), frames[0].height(), 128, 128, 128);
    let mut input: Vec<Frame> = frames[..10].to_vec();
    input.extend(std::iter::repeat_n(flat, 6));
    input.extend(frames.iter().cloned());
    let run = run_through(&mut encoder, &input);
    // The face's projected size: its scale over its distance from the camera.
    let size = |s: &candide::FaceState| s.pose.scale / (camera.d - s.pose.translation.z);
    let sizes: Vec<(u64, f64)> = run
        .reports
        .iter()
        .map(|r| (r.frame, size(&r.analysis.state)))
        .collect();
    let recalibrated = run
        .notices
        .iter()
        .find_map(|n| match n {
            Notice::Recalibrated { frame, .. } => Some(*frame),
            _ => None,
        })
        .unwrap_or_else(|| panic!("a recalibration: {:?}", run.notices));
    let lost_after: Vec<&Notice> = run
        .notices
        .iter()
        .filter(|n| matches!(n, Notice::TrackingLost { frame, .. } if *frame >= recalibrated))
        .collect();
    assert!(
        lost_after.is_empty(),
        "recalibrated at {recalibrated}: {lost_after:?}"
    );
    // The analysis of the re-fit's frame drew the face at its size before the loss, not
    // the fit's 1.4 times.
    let at = |frame: u64| sizes.iter().find(|s| s.0 == frame).map(|s| s.1).unwrap();
    let ratio = at(recalibrated) / at(9);
    assert!(
        (0.9..1.1).contains(&ratio),
        "size {ratio:.2} of the tracked one"
    );
}

/// A re-fit asked for within a second of the last calibration waits for the gap and
/// then happens; it is not forgotten when tracking is fine meanwhile.
#[test]
fn a_requested_refit_waits_for_the_gap_and_happens() {
    let (format, frames, cal) = clip();
    let mut config = EncoderConfig::new(format);
    config.reinit.min_gap_frames = 20;
    let mut encoder =
        Encoder::with_calibrator(Model::candide3(), config, Box::new(Scripted(cal.clone())))
            .unwrap();
    let mut run = new_run();
    for (k, f) in frames.iter().enumerate() {
        if k == 5 {
            encoder.request_recalibration();
        }
        encoder.send_frame(f.clone()).unwrap();
        drain(&mut encoder, &mut run);
    }
    encoder.flush().unwrap();
    drain(&mut encoder, &mut run);
    let refits: Vec<&Notice> = run
        .notices
        .iter()
        .filter(|n| matches!(n, Notice::Recalibrated { .. }))
        .collect();
    assert_eq!(refits.len(), 1, "{:?}", run.notices);
    assert!(
        matches!(refits[0], Notice::Recalibrated { frame: 20, .. }),
        "{refits:?}"
    );
    assert!(!run
        .notices
        .iter()
        .any(|n| matches!(n, Notice::Recovered { .. })));
}

/// With the smallest maximum packet size, every datagram packet fits it, the textures
/// are marked reliable, and the stream still decodes to every frame.
#[test]
fn packets_fit_the_maximum_size() {
    let (format, frames, cal) = clip();
    let mut config = EncoderConfig::new(format);
    config.calibration = Some(cal);
    config.bitrate_bps = 100_000.0;
    config.max_packet_bytes = facecodec_protocol::MIN_PACKET_BYTES;
    let mut encoder = Encoder::new(Model::candide3(), config.clone()).unwrap();
    let mut run = new_run();
    for f in &frames {
        encoder.send_frame(f.clone()).unwrap();
        drain(&mut encoder, &mut run);
    }
    let stats = encoder.flush().unwrap();
    drain(&mut encoder, &mut run);
    for p in &run.packets {
        if p.kind.must_arrive() || p.data.len() > config.max_packet_bytes {
            assert!(p.reliable, "{:?} {}", p.kind, p.data.len());
        } else {
            assert!(!p.reliable);
        }
        if !p.reliable {
            assert!(p.data.len() <= config.max_packet_bytes);
        }
    }
    assert!(run
        .packets
        .iter()
        .any(|p| p.kind == PacketKind::ReferenceTexture && p.reliable));
    assert!(stats.largest_packet_bytes > config.max_packet_bytes as u64);
    assert_eq!(stats.frames, 30);
    // A limit under what one frame may need is refused.
    config.max_packet_bytes = 100;
    assert!(Encoder::new(Model::candide3(), config).is_err());
}

/// The face leaves (flat frames in the middle of the clip): analysis loses it, the
/// decoder is told by a Tracking packet (SPEC §4.7) at the first lost frame, the frames
/// hold the last good face, and once the face is back and tracked for 10 frames a
/// second Tracking packet says so. No Recalibration packet is sent for the re-fit.
#[test]
fn a_lost_face_is_held_and_signalled() {
    let (format, frames, cal) = clip();
    let mut config = EncoderConfig::new(format);
    config.frame_reports = true;
    let mut encoder =
        Encoder::with_calibrator(Model::candide3(), config, Box::new(Scripted(cal.clone())))
            .unwrap();
    let mut run = new_run();
    let flat = Frame::filled(frames[0].width(), frames[0].height(), 128, 128, 128);
    // 10 face frames, 6 flat, then the face again (the clip's frames 0..30 once more).
    let mut input: Vec<Frame> = frames[..10].to_vec();
    input.extend(std::iter::repeat_n(flat, 6));
    input.extend(frames.iter().cloned());
    let mut reconstructed = Vec::new();
    encoder.keep_reconstructed(true);
    for f in &input {
        encoder.send_frame(f.clone()).unwrap();
        drain(&mut encoder, &mut run);
        reconstructed.extend(encoder.take_reconstructed());
    }
    encoder.flush().unwrap();
    drain(&mut encoder, &mut run);
    let signals: Vec<(u64, bool)> = run
        .packets
        .iter()
        .filter_map(|p| match p.packet {
            facecodec_protocol::Packet::Tracking { frame_index, lost } => Some((frame_index, lost)),
            _ => None,
        })
        .collect();
    let lost_at = run
        .notices
        .iter()
        .find_map(|n| match n {
            Notice::TrackingLost { frame, .. } => Some(*frame),
            _ => None,
        })
        .expect("the flat frames lose the face");
    // At the first flat frame: its face has no contrast for the lighting gain to explain
    // (fitted with the gain at its bound, its residual was under the limit).
    assert_eq!(lost_at, 10, "{:?}", run.notices);
    assert_eq!(signals.first(), Some(&(lost_at, true)), "{signals:?}");
    assert!(
        signals.iter().any(|&(f, lost)| !lost && f > lost_at),
        "found again: {signals:?}"
    );
    assert!(!run
        .packets
        .iter()
        .any(|p| p.kind == PacketKind::Recalibration));
}
