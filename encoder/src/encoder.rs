//! The encoder: frames in, packets out, sans-IO (no clock, file, socket or thread of its
//! own), in the manner of rav1e's `Context`: [`Encoder::send_frame`], then
//! [`Encoder::receive`] until it returns None; [`Encoder::flush`] at the end of input.
//!
//! It owns the whole pipeline: the wait for a face, calibration, the re-initialisation
//! state machine ([`CalibrationMachine`]: the one its tests check is the one that
//! runs), the recalibration policy, motion analysis, rate control and packetisation.

use crate::analysis::FrameAnalysis;
use crate::calibration::{
    Calibration, CalibrationEvent, CalibrationMachine, Calibrator, LostReason, MeshCalibrator,
};
use crate::config::EncoderConfig;
use crate::packet::EncodedPacket;
use crate::stats::EncodeStats;
use crate::stream::{same_camera, Stream};
use crate::EncoderError;
use candide::{FaceState, Frame, Model};
use facecodec_protocol::Header;
use std::collections::VecDeque;
use std::time::Duration;

/// The longest run of slots a timed source may leave without frames before it counts
/// as a jump of its clock (seconds).
pub const MAX_MISSING_SECONDS: f64 = 10.0;

/// What one analysed frame slot gave (queued when [`EncoderConfig::frame_reports`]):
/// a report, not a picture.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameReport {
    /// The stream's frame slot.
    pub frame: u64,
    /// The input frame analysed (the frames before the first face are copies of it).
    pub input: u64,
    /// The state found, the fit's residual, a tracking-loss event.
    pub analysis: FrameAnalysis,
    /// The parameter vector sent for this frame, before quantisation.
    pub parameters: Vec<f32>,
    /// Whether the encoder ran the face mesh on this frame (a calibration or a re-fit
    /// after a loss): tracking-error figures over the other frames show the tracker
    /// alone.
    pub consulted_mesh: bool,
}

/// Something the user should hear about; none of it is an error.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Notice {
    /// No face in the first input frame: the encoder waits for one.
    WaitingForFace { input: u64 },
    /// The first face, in input frame `input`: the `copies` frames before it are sent
    /// as copies of it (the stream needs a reference with a face).
    FaceFound { input: u64, copies: u64 },
    /// Motion analysis lost the face at this slot.
    TrackingLost { frame: u64, reason: String },
    /// A re-fit after a loss was not good enough to recalibrate on (a turned or
    /// half-visible face): the last good face is held, and the search goes on.
    RefitRejected { frame: u64, reason: String },
    /// Tracked well again without a new fit.
    Recovered { frame: u64 },
    /// A new calibration from this slot on, with or without a new reference texture.
    Recalibrated { frame: u64, new_texture: bool },
    /// Slots that no frame arrived for (a live source's late frames): sent as skipped.
    MissingFrames { first: u64, count: u64 },
    /// An input frame whose timestamp falls in a slot already coded: not used.
    EarlyFrame { input: u64 },
}

impl std::fmt::Display for Notice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Notice::WaitingForFace { input } => {
                write!(f, "no face in frame {input}: waiting for one")
            }
            Notice::FaceFound { input, copies } => write!(
                f,
                "face found in frame {input}; frames 0..{} are sent as copies of it",
                copies.saturating_sub(1)
            ),
            Notice::TrackingLost { frame, reason } => {
                write!(f, "tracking lost at frame {frame}: {reason}")
            }
            Notice::RefitRejected { frame, reason } => {
                write!(f, "no recalibration at frame {frame}: {reason}")
            }
            Notice::Recovered { frame } => write!(f, "tracking recovered at frame {frame}"),
            Notice::Recalibrated { frame, new_texture } => write!(
                f,
                "recalibrated at frame {frame}{}",
                if *new_texture {
                    " (new reference texture)"
                } else {
                    " (the reference texture stays)"
                }
            ),
            Notice::MissingFrames { first, count } => write!(
                f,
                "{count} frame slots from {first} got no frame: sent as skipped"
            ),
            Notice::EarlyFrame { input } => {
                write!(
                    f,
                    "input frame {input} came too early for its slot: not used"
                )
            }
        }
    }
}

/// What [`Encoder::receive`] yields, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum EncoderOutput {
    Packet(EncodedPacket),
    Report(Box<FrameReport>),
    Notice(Notice),
}

/// The encoder of one stream.
pub struct Encoder {
    model: Model,
    config: EncoderConfig,
    calibrator: Option<Box<dyn Calibrator>>,
    machine: CalibrationMachine,
    stream: Option<Stream>,
    /// Input frames without a face before the stream opened.
    waited: u64,
    inputs: u64,
    /// Timestamp of slot 0.
    origin: Option<Duration>,
    outputs: VecDeque<EncoderOutput>,
    packets: VecDeque<EncodedPacket>,
    finished: Option<EncodeStats>,
    keep_reconstructed: bool,
    initial: Option<Calibration>,
    /// Slot where the face was lost (until it is found again).
    lost_since: Option<u64>,
    /// Slots where the face mesh ran (the first calibration's, re-fits).
    mesh_frames: u64,
    /// The loss (its `lost_since`) a rejected re-fit was last reported for.
    rejection_said: Option<u64>,
    /// A Tracking packet (SPEC §4.7) said the face is lost, and the well-tracked frames
    /// since the last lost one.
    signalled_lost: bool,
    tracked_run: u64,
}

/// Well-tracked frames in a row before the decoder is told the face is found again.
const FOUND_AFTER_FRAMES: u64 = 10;

impl Encoder {
    /// An encoder for Candide-3 frames of `config.format`. The face networks are loaded
    /// when first needed (at the first frame, unless a calibration is given).
    pub fn new(model: Model, config: EncoderConfig) -> Result<Encoder, EncoderError> {
        config.validate()?;
        if let Some(c) = &config.calibration {
            c.check_model(&model)?;
        }
        let reinit = config.reinit;
        Ok(Encoder {
            model,
            calibrator: None,
            machine: CalibrationMachine::new(reinit),
            stream: None,
            waited: 0,
            inputs: 0,
            origin: None,
            outputs: VecDeque::new(),
            packets: VecDeque::new(),
            finished: None,
            keep_reconstructed: false,
            initial: None,
            lost_since: None,
            mesh_frames: 0,
            rejection_said: None,
            signalled_lost: false,
            tracked_run: 0,
            config,
        })
    }

    /// With a calibrator of the caller's (a test's synthetic one, say) instead of the
    /// face networks.
    pub fn with_calibrator(
        model: Model,
        config: EncoderConfig,
        calibrator: Box<dyn Calibrator>,
    ) -> Result<Encoder, EncoderError> {
        let mut e = Encoder::new(model, config)?;
        e.calibrator = Some(calibrator);
        Ok(e)
    }

    pub fn config(&self) -> &EncoderConfig {
        &self.config
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The calibration the stream started from (its frame is the first reference
    /// texture), once the face is found.
    pub fn initial_calibration(&self) -> Option<&Calibration> {
        self.initial.as_ref()
    }

    /// The stream header, once the face is calibrated.
    pub fn header(&self) -> Option<&Header> {
        self.stream.as_ref().map(Stream::header)
    }

    /// Keep the values the decoder will show (for tests and checksums).
    pub fn keep_reconstructed(&mut self, keep: bool) {
        self.keep_reconstructed = keep;
        if let Some(s) = &mut self.stream {
            s.keep_reconstructed(keep);
        }
    }

    /// (slot, values the decoder shows), in slot order, since the last call.
    pub fn take_reconstructed(&mut self) -> Vec<(u64, Vec<f32>)> {
        self.stream
            .as_mut()
            .map(Stream::take_reconstructed)
            .unwrap_or_default()
    }

    /// (frame, picture) of each new reference since the last call (a patched frame's
    /// picture, or a new texture as the decoder decodes it): what the decoder shows
    /// at that frame and draws the next ones from. Kept when
    /// [`Self::keep_reconstructed`] is on.
    pub fn take_reference_pictures(&mut self) -> Vec<(u64, Frame)> {
        self.stream
            .as_mut()
            .map(Stream::take_reference_pictures)
            .unwrap_or_default()
    }

    /// Asks for a new fit as if tracking had been lost: at the next frame the
    /// re-initialisation policy allows ([`crate::calibration::ReinitOptions`]), the
    /// face is fitted again and a Recalibration sent (with a new reference texture
    /// when the pose has moved away from the reference's).
    pub fn request_recalibration(&mut self) {
        let next = self.stream.as_ref().map_or(0, Stream::frames);
        if self.machine.on_lost(next, LostReason::Requested).is_some() {
            self.lost_since = Some(next);
        }
    }

    /// Asks for a Refresh as soon as the rate allows (the next frame, usually), with a
    /// restart (SPEC §4.8): a receiver that joins, or whose state is unknown, resumes
    /// there, on the start-up texture.
    pub fn request_refresh(&mut self) {
        if let Some(s) = &mut self.stream {
            s.request_refresh(true);
        }
    }

    /// [`Self::request_refresh`] for a receiver that lost a packet: the restart only if a
    /// texture patch was made in the last [`crate::LOSS_REPORT_SECONDS`] (the receiver
    /// may have skipped it); else both ends keep their references, patches and all.
    pub fn request_refresh_after_loss(&mut self) {
        if let Some(s) = &mut self.stream {
            s.request_refresh(false);
        }
    }

    /// A new target rate from the next frame on (a call's path changed; within
    /// [`crate::MIN_BITRATE_BPS`]..=[`crate::MAX_BITRATE_BPS`]). The packet interval
    /// stays the one chosen at the start.
    pub fn set_bitrate(&mut self, bps: f64) {
        let bps = bps.clamp(crate::MIN_BITRATE_BPS, crate::MAX_BITRATE_BPS);
        self.config.bitrate_bps = bps;
        if let Some(s) = &mut self.stream {
            s.set_bitrate(bps);
        }
    }

    /// A new largest datagram packet (a transport's limit changed): from the next
    /// packet on; at least [`facecodec_protocol::MIN_PACKET_BYTES`].
    pub fn set_max_packet_bytes(&mut self, bytes: usize) {
        let bytes = bytes.max(facecodec_protocol::MIN_PACKET_BYTES);
        self.config.max_packet_bytes = bytes;
        if let Some(s) = &mut self.stream {
            s.set_max_packet_bytes(bytes);
        }
    }

    /// Loads the face networks now (they load at the first frame otherwise), so that a
    /// live source's first frames do not wait for them. Nothing to do when a calibration
    /// was given.
    pub fn prepare(&mut self) -> Result<(), EncoderError> {
        if self.config.calibration.is_none() {
            self.calibrator()?;
        }
        Ok(())
    }

    /// The slot the next frame goes into (frames coded so far); 0 before the stream.
    pub fn next_slot(&self) -> u64 {
        self.stream.as_ref().map_or(0, Stream::frames)
    }

    /// The next frame, in the next frame slot.
    pub fn send_frame(&mut self, frame: Frame) -> Result<(), EncoderError> {
        self.send(frame, None)
    }

    /// A frame captured at `time` (any clock, the same for every frame): it goes into
    /// the slot of that time (slot 0 is the first frame's time; slots are
    /// 1/fps long). Slots that got no frame are sent as skipped, a frame whose slot is
    /// already coded is not used; both are reported as notices.
    pub fn send_frame_at(&mut self, frame: Frame, time: Duration) -> Result<(), EncoderError> {
        self.send(frame, Some(time))
    }

    /// End of input: the last packets (End among them) are queued, and the stats final.
    pub fn flush(&mut self) -> Result<EncodeStats, EncoderError> {
        if let Some(s) = &self.finished {
            return Ok(s.clone());
        }
        let Some(stream) = &mut self.stream else {
            return Err(if self.waited > 0 {
                EncoderError::NoFace {
                    frames: self.waited,
                }
            } else {
                EncoderError::NoFrames
            });
        };
        let mut stats = stream.finish(&mut self.packets)?;
        stats.frames_before_face = self.waited;
        stats.mesh_frames = self.mesh_frames;
        self.move_packets();
        self.finished = Some(stats.clone());
        Ok(stats)
    }

    /// The figures so far (final after [`Encoder::flush`]); None before the stream opened.
    pub fn stats(&self) -> Option<EncodeStats> {
        if let Some(s) = &self.finished {
            return Some(s.clone());
        }
        self.stream.as_ref().map(|s| {
            let mut stats = s.stats();
            stats.frames_before_face = self.waited;
            stats.mesh_frames = self.mesh_frames;
            stats
        })
    }

    /// The next output (packets, frame reports, notices, in order), or None when the
    /// frames sent so far have given everything they will.
    pub fn receive(&mut self) -> Option<EncoderOutput> {
        self.outputs.pop_front()
    }

    /// The next packet; reports and notices queued before it are dropped.
    pub fn receive_packet(&mut self) -> Option<EncodedPacket> {
        while let Some(o) = self.outputs.pop_front() {
            if let EncoderOutput::Packet(p) = o {
                return Some(p);
            }
        }
        None
    }

    fn send(&mut self, frame: Frame, time: Option<Duration>) -> Result<(), EncoderError> {
        if self.finished.is_some() {
            return Err(EncoderError::Finished);
        }
        let f = &self.config.format;
        if !f.fits(&frame) {
            return Err(EncoderError::FrameSize {
                index: self.inputs,
                got: (frame.width(), frame.height()),
                expected: (f.width, f.height),
            });
        }
        let input = self.inputs;
        self.inputs += 1;
        if self.stream.is_none() && !self.config.backfill_before_face && time.is_some() {
            // No copies before the face: slot 0 is this frame's time, if it has one.
            self.origin = time;
        }
        let slot = time.map(|t| self.slot_of(t));
        let Some(next) = self.stream.as_ref().map(Stream::frames) else {
            return self.start(frame, input, slot);
        };
        if let Some(slot) = slot {
            if slot < next {
                self.outputs
                    .push_back(EncoderOutput::Notice(Notice::EarlyFrame { input }));
                return Ok(());
            }
            if slot > next {
                self.skip_slots(next, slot)?;
            }
        }
        self.encode_slot(&frame, input)
    }

    /// The slot of a capture time: slot 0 is the first timed frame's time (or, when
    /// timing starts after untimed frames, the time that puts this frame in the next
    /// slot); slots are 1/fps long.
    fn slot_of(&mut self, time: Duration) -> u64 {
        let fps = self.config.format.fps_f64();
        let next = self.stream.as_ref().map_or(self.waited, Stream::frames);
        let origin = *self
            .origin
            .get_or_insert_with(|| time.saturating_sub(Duration::from_secs_f64(next as f64 / fps)));
        (time.saturating_sub(origin).as_secs_f64() * fps).round() as u64
    }

    /// Slots `next..slot` got no frame: sent as skipped. A gap of more than
    /// [`MAX_MISSING_SECONDS`] is a jump of the source's clock: only that much is
    /// skipped, and later frames keep their spacing from this one.
    fn skip_slots(&mut self, next: u64, slot: u64) -> Result<(), EncoderError> {
        let fps = self.config.format.fps_f64();
        let max_gap = (MAX_MISSING_SECONDS * fps).round() as u64;
        let gap = slot - next;
        let skipped = gap.min(max_gap);
        if gap > skipped {
            if let Some(origin) = &mut self.origin {
                *origin += Duration::from_secs_f64((gap - skipped) as f64 / fps);
            }
        }
        if let Some(stream) = &mut self.stream {
            for _ in 0..skipped {
                stream.skip_slot(&mut self.packets)?;
            }
        }
        self.outputs
            .push_back(EncoderOutput::Notice(Notice::MissingFrames {
                first: next,
                count: skipped,
            }));
        self.move_packets();
        Ok(())
    }

    fn calibrator(&mut self) -> Result<&mut Box<dyn Calibrator>, EncoderError> {
        if self.calibrator.is_none() {
            self.calibrator = Some(Box::new(MeshCalibrator::for_video(
                self.model.clone(),
                &self.config.format,
            )?));
        }
        self.calibrator
            .as_mut()
            .ok_or_else(|| EncoderError::Settings("no calibrator".into()))
    }

    /// Before the stream: a face is needed (or the given calibration is used). The
    /// slots before the face's (the faceless frames', or before its timestamp) are
    /// copies of it.
    fn start(&mut self, frame: Frame, input: u64, slot: Option<u64>) -> Result<(), EncoderError> {
        let calibration: Calibration = match self.config.calibration.clone() {
            Some(c) => c,
            None => match self.calibrator()?.calibrate(&frame)? {
                Some(c) => c,
                None => {
                    self.machine.on_calibration(input, None);
                    if self.waited == 0 {
                        self.outputs
                            .push_back(EncoderOutput::Notice(Notice::WaitingForFace { input }));
                    }
                    self.waited += 1;
                    return Ok(());
                }
            },
        };
        // The face frame becomes slot 0 of the stream.
        self.machine.on_calibration(0, Some(calibration.clone()));
        self.initial = Some(calibration.clone());
        let mut stream = Stream::new(
            self.model.clone(),
            self.config.clone(),
            calibration.camera,
            &calibration.state,
            &frame,
            &mut self.packets,
        )?;
        stream.keep_reconstructed(self.keep_reconstructed);
        self.stream = Some(stream);
        self.move_packets();
        let copies = slot.unwrap_or(self.waited);
        if copies > 0 {
            self.outputs
                .push_back(EncoderOutput::Notice(Notice::FaceFound { input, copies }));
        }
        for _ in 0..=copies {
            self.encode_slot(&frame, input)?;
        }
        Ok(())
    }

    /// One frame into the next slot: a re-fit first when the face was lost (the
    /// machine decides when), then analysis and coding.
    fn encode_slot(&mut self, frame: &Frame, input: u64) -> Result<(), EncoderError> {
        let Some(index) = self.stream.as_ref().map(Stream::frames) else {
            return Ok(());
        };
        let slot = index;
        let mut consulted_mesh = slot == 0 && self.config.calibration.is_none();
        let mut seen = None;
        if self.machine.needs_calibration() && self.machine.should_attempt(slot) {
            seen = self.refit(frame, slot)?;
            consulted_mesh = true;
        }
        let Some(stream) = &mut self.stream else {
            return Ok(());
        };
        let (analysis, parameters) = stream.push(frame, seen.as_ref(), &mut self.packets)?;
        // The decoder hears of a loss at once, and of the face found again once it has
        // been tracked for a while (so that a face lost and found frame by frame costs
        // one packet, not one a frame).
        if analysis.event.is_some() {
            self.tracked_run = 0;
            if !self.signalled_lost {
                stream.signal_tracking(slot, true, &mut self.packets)?;
                self.signalled_lost = true;
            }
        } else if self.signalled_lost {
            self.tracked_run += 1;
            if self.tracked_run >= FOUND_AFTER_FRAMES {
                stream.signal_tracking(slot + 1 - self.tracked_run, false, &mut self.packets)?;
                self.signalled_lost = false;
            }
        }
        if consulted_mesh {
            self.mesh_frames += 1;
        }
        match &analysis.event {
            Some(e) => {
                let reason = LostReason::Analysis {
                    detail: format!("{e:?}"),
                };
                if self.machine.on_lost(slot, reason).is_some() {
                    self.lost_since = Some(slot);
                    self.outputs
                        .push_back(EncoderOutput::Notice(Notice::TrackingLost {
                            frame: index,
                            reason: describe_event(e),
                        }));
                }
            }
            None => {
                if self.machine.on_tracking(slot).is_some() {
                    self.lost_since = None;
                    self.outputs
                        .push_back(EncoderOutput::Notice(Notice::Recovered { frame: index }));
                }
            }
        }
        self.move_packets();
        if self.config.frame_reports {
            self.outputs
                .push_back(EncoderOutput::Report(Box::new(FrameReport {
                    frame: index,
                    input,
                    analysis,
                    parameters,
                    consulted_mesh,
                })));
        }
        Ok(())
    }

    /// A calibration attempt after a loss; a fit with another camera than the stream's
    /// is no fit (a Recalibration does not carry a camera). Returns the fit of a face it
    /// saw, good enough to recalibrate on or not: what the stream shows for this frame
    /// if analysis cannot track it.
    fn refit(&mut self, frame: &Frame, slot: u64) -> Result<Option<FaceState>, EncoderError> {
        let reset = self.machine.take_reset();
        let camera = self.stream.as_ref().map(|s| s.header().camera);
        let last_good = reset
            .then(|| self.stream.as_ref().map(Stream::last_good_state))
            .flatten();
        let calibrator = self.calibrator()?;
        if reset {
            // From where the face was last tracked (after a loss, or the tracked face
            // itself for a requested re-fit): a face leaving the frame is found there,
            // where a search of the whole frame finds none (foreman_cif 183-186).
            match (&last_good, &camera) {
                (Some(state), Some(camera)) => calibrator.follow(state, camera),
                _ => calibrator.reset(),
            }
        }
        let mut result = calibrator.calibrate(frame)?;
        if let (Some(c), Some(camera)) = (&result, camera) {
            if !same_camera(&c.camera, &camera) {
                result = None;
                calibrator.reset();
            }
        }
        self.machine.note_search(slot, result.is_some());
        let seen = result.as_ref().map(|c| c.state.clone());
        if let Some(c) = &result {
            let visible = match c.project(&self.model) {
                Ok(points) => crate::analysis::visible_fraction(
                    &points,
                    &self.model.used_vertices,
                    frame.width(),
                    frame.height(),
                ),
                Err(_) => 0.0,
            };
            if let Some(why) = self.machine.options.refit_rejection(c, visible) {
                // Said once a loss: while the face stays turned, every frame is tried.
                if self.rejection_said != self.lost_since {
                    self.rejection_said = self.lost_since;
                    self.outputs
                        .push_back(EncoderOutput::Notice(Notice::RefitRejected {
                            frame: slot,
                            reason: why,
                        }));
                }
                result = None;
            }
        }
        let lost_frames = slot - self.lost_since.unwrap_or(slot);
        let texture_allowed = !self.machine.options.texture_only_for_recovery
            || self.stream.as_ref().is_some_and(|s| {
                s.recovery_texture_allowed(lost_frames) || s.texture_fits_window()
            });
        if let CalibrationEvent::Recalibrated {
            calibration,
            needs_texture,
            ..
        } = self.machine.on_refit(slot, result, texture_allowed)
        {
            self.lost_since = None;
            if let Some(stream) = &mut self.stream {
                stream.recalibrate(&calibration.state, needs_texture, lost_frames)?;
            }
            self.move_packets();
            self.outputs
                .push_back(EncoderOutput::Notice(Notice::Recalibrated {
                    frame: slot,
                    new_texture: needs_texture,
                }));
        }
        Ok(seen)
    }

    fn move_packets(&mut self) {
        self.outputs
            .extend(self.packets.drain(..).map(EncoderOutput::Packet));
    }
}

fn describe_event(e: &crate::analysis::TrackingEvent) -> String {
    match e {
        crate::analysis::TrackingEvent::ResidualTooHigh { residual, limit } => {
            format!("the fit's residual {residual:.1} is over {limit:.1}")
        }
        crate::analysis::TrackingEvent::FaceLeftFrame { visible_fraction } => format!(
            "only {:.0} % of the face is inside the frame",
            visible_fraction * 100.0
        ),
        crate::analysis::TrackingEvent::Implausible { what } => {
            format!("the fit is no plausible face: {what}")
        }
        crate::analysis::TrackingEvent::NoContrast { contrast } => format!(
            "the frame shows {:.0} % of the face's contrast (a covered camera?)",
            contrast * 100.0
        ),
    }
}
