//! Re-initialisation logic as a sans-IO state machine: it never runs a network itself.
//! The driver feeds it what happened (a calibration attempt's result, a loss reported by
//! motion analysis, a face flag) and it says what state the encoder is in and whether a
//! new reference texture must be sent. [`CalibrationMachine::step`] is a convenience
//! driver over any [`Calibrator`].

use super::{Calibration, Calibrator, Result};
use candide::{Frame, Pose};
use serde::{Deserialize, Serialize};

/// When a re-fit may keep the old reference texture: its pose must be close to the
/// reference calibration's pose, so the reference frame's texture still fits the mesh.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ReinitOptions {
    /// Largest difference of each rotation angle, degrees.
    pub max_rotation_deg: f64,
    /// Largest in-plane shift, in model units (the pupils are 0.613 apart).
    pub max_shift: f64,
    /// Largest relative change of scale.
    pub max_scale_change: f64,
    /// Face flag below which a calibrated face counts as lost.
    pub min_face_flag: f32,
    /// Frames from one calibration to the next attempt after a loss: a fit costs a
    /// face-mesh run, and a face that keeps failing must not cost one every frame
    /// (the encoder sets it to one second of frames; 0: try every frame).
    pub min_gap_frames: u64,
    /// A re-fit is accepted only for a frontal face: each rotation angle within this,
    /// degrees (a profile view is no calibration: wait for a frontal one).
    pub max_refit_rotation_deg: f64,
    /// … and a good fit: mean landmark distance at most this, % of the inter-ocular
    /// distance (the first calibration's figure is 2.4-3.0 %).
    pub max_refit_error_percent: f64,
    /// … and the whole face in the frame: at least this fraction of its vertices inside.
    pub min_refit_visible: f64,
    /// A new reference texture only when SPEC §6.1 allows it: counted apart (a recovery
    /// texture: the face lost for over a second, none in the last 10 s), or within the
    /// 10-s windows of all bytes (high targets); otherwise a re-fit keeps the old
    /// texture. False: whenever the pose moved away (a texture then counts in the 10-s
    /// windows and can break them).
    pub texture_only_for_recovery: bool,
}

impl Default for ReinitOptions {
    fn default() -> Self {
        ReinitOptions {
            max_rotation_deg: 5.0,
            max_shift: 0.1,
            max_scale_change: 0.06,
            min_face_flag: 0.5,
            min_gap_frames: 0,
            max_refit_rotation_deg: 20.0,
            max_refit_error_percent: 5.0,
            min_refit_visible: 0.95,
            texture_only_for_recovery: true,
        }
    }
}

impl ReinitOptions {
    /// Whether a pose is close enough to the reference pose to reuse its texture.
    pub fn pose_is_close(&self, reference: &Pose, new: &Pose) -> bool {
        let dr = (new.rotation - reference.rotation)
            .abs()
            .max_element()
            .to_degrees();
        let shift = (new.translation - reference.translation)
            .truncate()
            .length()
            / reference.scale.max(1e-9);
        let scale = (new.scale / reference.scale.max(1e-9) - 1.0).abs();
        dr <= self.max_rotation_deg && shift <= self.max_shift && scale <= self.max_scale_change
    }

    /// Why a re-fit is not good enough to recalibrate on (None: it is), given the
    /// fraction of its vertices inside the frame.
    pub fn refit_rejection(&self, c: &Calibration, visible: f64) -> Option<String> {
        let turn = c.pose().rotation.abs().max_element().to_degrees();
        let error = c.quality.error.mean_percent;
        if turn > self.max_refit_rotation_deg {
            Some(format!(
                "the face is turned {turn:.0}° (over {:.0}°)",
                self.max_refit_rotation_deg
            ))
        } else if error.is_nan() || error > self.max_refit_error_percent {
            Some(format!(
                "the fit is {error:.1} % of the eye distance off the landmarks (over {:.1} %)",
                self.max_refit_error_percent
            ))
        } else if visible < self.min_refit_visible {
            Some(format!(
                "only {:.0} % of the face is in the frame",
                visible * 100.0
            ))
        } else {
            None
        }
    }
}

/// Why the face was lost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum LostReason {
    /// Motion analysis reported it (residual too high, face left the frame, …).
    Analysis { detail: String },
    /// The face mesh's face flag dropped below the threshold (or no face was found).
    FaceFlag { flag: Option<f32> },
    /// The driver asked for a new fit (a re-anchor) while tracking was fine.
    Requested,
}

/// Where the encoder stands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "phase")]
pub enum Phase {
    /// No calibration yet: no face in the frames seen so far.
    WaitingForFace { frames_without_face: usize },
    /// Calibrated; motion analysis runs.
    Calibrated,
    /// Lost after having been calibrated (or a re-fit requested); searching again at
    /// every frame the gap since the last calibration allows.
    Lost {
        reason: LostReason,
        frames_lost: usize,
    },
}

/// What one input did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "event")]
pub enum CalibrationEvent {
    /// Still no face since the start: keep waiting (nothing to encode yet).
    WaitingForFace {
        frame: u64,
        frames_without_face: usize,
    },
    /// The first calibration: send the header and this frame as the reference texture.
    Calibrated {
        frame: u64,
        calibration: Box<Calibration>,
    },
    /// Calibrated and not lost: nothing for calibration to do.
    Tracking { frame: u64 },
    /// The face was just lost.
    Lost { frame: u64, reason: LostReason },
    /// Lost and not found again in this frame.
    Searching { frame: u64, frames_lost: usize },
    /// Lost, then tracked well again by motion analysis alone (no new fit).
    Recovered { frame: u64, frames_lost: usize },
    /// Found and fitted again after a loss. `needs_texture`: the pose differs from the
    /// reference's, so a new reference texture (this frame) must be sent; otherwise the
    /// old reference stays valid and tracking restarts from `calibration`'s state.
    Recalibrated {
        frame: u64,
        calibration: Box<Calibration>,
        needs_texture: bool,
        frames_lost: usize,
    },
}

/// The re-initialisation state machine.
#[derive(Debug, Clone)]
pub struct CalibrationMachine {
    pub options: ReinitOptions,
    phase: Phase,
    /// The calibration whose frame is the current reference texture.
    reference: Option<Calibration>,
    /// The most recent fit (the state tracking restarts from).
    current: Option<Calibration>,
    /// Set on a loss: the calibrator's tracking state must be dropped, or moved to where
    /// the face was last tracked ([`Calibrator::follow`]), before searching.
    reset_pending: bool,
    /// Frame of the last (re)calibration.
    last_calibration: u64,
    /// While lost: the last attempt's frame, and whether it saw a face (fit or not).
    last_search: Option<(u64, bool)>,
}

impl CalibrationMachine {
    pub fn new(options: ReinitOptions) -> CalibrationMachine {
        CalibrationMachine {
            options,
            phase: Phase::WaitingForFace {
                frames_without_face: 0,
            },
            reference: None,
            current: None,
            reset_pending: false,
            last_calibration: 0,
            last_search: None,
        }
    }

    pub fn phase(&self) -> &Phase {
        &self.phase
    }

    /// Whether the face needs a calibration (none yet, or lost).
    pub fn needs_calibration(&self) -> bool {
        !matches!(self.phase, Phase::Calibrated)
    }

    /// Whether frame `frame` should be handed to the calibrator: always while waiting
    /// for the first face. After a loss by analysis: at once, then at every frame while
    /// the attempts see a face (its fit is what the stream shows until one is good enough
    /// to recalibrate on), and [`ReinitOptions::min_gap_frames`] after one that saw
    /// none. A requested re-fit: once that gap has passed since the last calibration.
    pub fn should_attempt(&self, frame: u64) -> bool {
        match &self.phase {
            Phase::WaitingForFace { .. } => true,
            Phase::Lost {
                reason: LostReason::Requested,
                ..
            } => frame >= self.last_calibration + self.options.min_gap_frames,
            Phase::Lost { .. } => match self.last_search {
                None | Some((_, true)) => true,
                Some((last, false)) => frame >= last + self.options.min_gap_frames,
            },
            Phase::Calibrated => false,
        }
    }

    /// The driver's attempt on `frame` while lost saw a face (`seen`), whether or not
    /// its fit was good enough to recalibrate on.
    pub fn note_search(&mut self, frame: u64, seen: bool) {
        self.last_search = Some((frame, seen));
    }

    pub fn reference(&self) -> Option<&Calibration> {
        self.reference.as_ref()
    }

    pub fn current(&self) -> Option<&Calibration> {
        self.current.as_ref()
    }

    /// True once after a loss (or a requested re-fit): the driver must call
    /// [`Calibrator::reset`], or [`Calibrator::follow`] where it knows the face's last
    /// tracked state ([`Self::step`] does not: it resets).
    pub fn take_reset(&mut self) -> bool {
        std::mem::take(&mut self.reset_pending)
    }

    /// The result of a calibration attempt on frame `frame` (None: no face found).
    pub fn on_calibration(&mut self, frame: u64, result: Option<Calibration>) -> CalibrationEvent {
        self.on_refit(frame, result, true)
    }

    /// [`Self::on_calibration`], where the driver says whether a new reference texture
    /// may be sent now (`texture_allowed`; see [`ReinitOptions::texture_only_for_recovery`]):
    /// if not, a re-fit away from the reference pose keeps the old texture.
    pub fn on_refit(
        &mut self,
        frame: u64,
        result: Option<Calibration>,
        texture_allowed: bool,
    ) -> CalibrationEvent {
        match (&mut self.phase, result) {
            (
                Phase::WaitingForFace {
                    frames_without_face,
                },
                None,
            ) => {
                *frames_without_face += 1;
                CalibrationEvent::WaitingForFace {
                    frame,
                    frames_without_face: *frames_without_face,
                }
            }
            (Phase::WaitingForFace { .. }, Some(c)) => {
                self.phase = Phase::Calibrated;
                self.last_calibration = frame;
                self.reference = Some(c.clone());
                self.current = Some(c.clone());
                CalibrationEvent::Calibrated {
                    frame,
                    calibration: Box::new(c),
                }
            }
            (Phase::Lost { frames_lost, .. }, None) => {
                *frames_lost += 1;
                CalibrationEvent::Searching {
                    frame,
                    frames_lost: *frames_lost,
                }
            }
            (Phase::Lost { frames_lost, .. }, Some(c)) => {
                let frames_lost = *frames_lost;
                let needs_texture = match &self.reference {
                    Some(r) => {
                        r.frame_size != c.frame_size
                            || (texture_allowed && !self.options.pose_is_close(r.pose(), c.pose()))
                    }
                    None => true,
                };
                if needs_texture {
                    self.reference = Some(c.clone());
                }
                self.current = Some(c.clone());
                self.phase = Phase::Calibrated;
                self.last_calibration = frame;
                CalibrationEvent::Recalibrated {
                    frame,
                    calibration: Box::new(c),
                    needs_texture,
                    frames_lost,
                }
            }
            // Calibrated already: a fresh fit only updates the current state.
            (Phase::Calibrated, Some(c)) => {
                self.current = Some(c);
                CalibrationEvent::Tracking { frame }
            }
            (Phase::Calibrated, None) => self.lose(frame, LostReason::FaceFlag { flag: None }),
        }
    }

    /// Motion analysis (or anything else) says the face is lost. Ignored unless calibrated.
    pub fn on_lost(&mut self, frame: u64, reason: LostReason) -> Option<CalibrationEvent> {
        matches!(self.phase, Phase::Calibrated).then(|| self.lose(frame, reason))
    }

    /// Motion analysis tracked frame `frame` well: a face that was lost and is tracked
    /// again without a new fit counts as found (nothing is sent for it).
    /// A requested re-fit stays pending until it is made.
    pub fn on_tracking(&mut self, frame: u64) -> Option<CalibrationEvent> {
        let Phase::Lost {
            frames_lost,
            ref reason,
        } = self.phase
        else {
            return None;
        };
        if *reason == LostReason::Requested {
            return None;
        }
        self.phase = Phase::Calibrated;
        Some(CalibrationEvent::Recovered { frame, frames_lost })
    }

    /// The face flag of this frame while calibrated (None: no face found at all).
    pub fn on_face_flag(&mut self, frame: u64, flag: Option<f32>) -> Option<CalibrationEvent> {
        let lost = flag.is_none_or(|f| f < self.options.min_face_flag);
        if lost {
            self.on_lost(frame, LostReason::FaceFlag { flag })
        } else {
            None
        }
    }

    fn lose(&mut self, frame: u64, reason: LostReason) -> CalibrationEvent {
        self.last_search = None;
        self.phase = Phase::Lost {
            reason: reason.clone(),
            frames_lost: 0,
        };
        self.reset_pending = true;
        CalibrationEvent::Lost { frame, reason }
    }

    /// One frame with a calibrator: calibrates when needed (after resetting it on a
    /// loss), else reports `Tracking`. Face-flag watching and analysis losses are the
    /// caller's (`on_face_flag`, `on_lost`).
    pub fn step(
        &mut self,
        frame_index: u64,
        frame: &Frame,
        calibrator: &mut dyn Calibrator,
    ) -> Result<CalibrationEvent> {
        if !self.should_attempt(frame_index) {
            if let Phase::Lost { frames_lost, .. } = &mut self.phase {
                *frames_lost += 1;
                return Ok(CalibrationEvent::Searching {
                    frame: frame_index,
                    frames_lost: *frames_lost,
                });
            }
            return Ok(CalibrationEvent::Tracking { frame: frame_index });
        }
        if self.take_reset() {
            calibrator.reset();
        }
        let result = calibrator.calibrate(frame)?;
        Ok(self.on_calibration(frame_index, result))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::{FitQuality, MappingError, CALIBRATION_FORMAT};
    use candide::Camera;
    use glam::DVec3;

    fn calibration(shift_x: f64, yaw_deg: f64) -> Calibration {
        Calibration {
            format: CALIBRATION_FORMAT,
            model_version: "test".into(),
            model_fingerprint: "0".into(),
            frame_size: [176, 144],
            camera: Camera::for_frame(176, 144, 1.0),
            state: candide::FaceState {
                shape: vec![0.0; 14],
                pose: Pose {
                    rotation: DVec3::new(0.0, yaw_deg.to_radians(), 0.0),
                    translation: DVec3::new(shift_x, 0.0, 0.0),
                    scale: 50.0,
                },
                animation: vec![0.0; 65],
            },
            quality: FitQuality {
                rms_px: 0.0,
                error: MappingError {
                    iod_px: 30.0,
                    mean_percent: 0.0,
                    interior_mean_percent: 0.0,
                    max_percent: 0.0,
                    worst_vertex: 0,
                },
                face_flag: 1.0,
                elapsed_ms: 0.0,
            },
        }
    }

    #[test]
    fn waits_calibrates_loses_and_recalibrates() {
        let mut m = CalibrationMachine::new(ReinitOptions::default());
        assert!(m.needs_calibration());
        assert_eq!(
            m.on_calibration(0, None),
            CalibrationEvent::WaitingForFace {
                frame: 0,
                frames_without_face: 1
            }
        );
        assert!(matches!(
            m.on_calibration(1, Some(calibration(0.0, 0.0))),
            CalibrationEvent::Calibrated { frame: 1, .. }
        ));
        assert!(!m.needs_calibration());
        // A good face flag changes nothing; a low one loses the face.
        assert_eq!(m.on_face_flag(2, Some(0.9)), None);
        assert!(matches!(
            m.on_face_flag(3, Some(0.2)),
            Some(CalibrationEvent::Lost { frame: 3, .. })
        ));
        assert!(m.take_reset());
        assert!(!m.take_reset());
        assert_eq!(
            m.on_calibration(4, None),
            CalibrationEvent::Searching {
                frame: 4,
                frames_lost: 1
            }
        );
        // Found again close to the reference pose: no new texture.
        match m.on_calibration(5, Some(calibration(2.0, 2.0))) {
            CalibrationEvent::Recalibrated {
                needs_texture,
                frames_lost,
                ..
            } => {
                assert!(!needs_texture);
                assert_eq!(frames_lost, 1);
            }
            e => panic!("unexpected {e:?}"),
        }
        assert_eq!(m.reference().map(|r| r.pose().translation.x), Some(0.0));
        assert_eq!(m.current().map(|r| r.pose().translation.x), Some(2.0));
        // Lost by analysis, found turned away: a new texture, and a new reference.
        assert!(m
            .on_lost(
                6,
                LostReason::Analysis {
                    detail: "residual".into()
                }
            )
            .is_some());
        match m.on_calibration(7, Some(calibration(0.0, 15.0))) {
            CalibrationEvent::Recalibrated { needs_texture, .. } => assert!(needs_texture),
            e => panic!("unexpected {e:?}"),
        }
        assert_eq!(
            m.reference()
                .map(|r| r.pose().rotation.y.to_degrees().round()),
            Some(15.0)
        );
    }

    #[test]
    fn attempts_follow_a_seen_face_wait_after_none_and_analysis_can_recover_alone() {
        let mut m = CalibrationMachine::new(ReinitOptions {
            min_gap_frames: 10,
            ..ReinitOptions::default()
        });
        assert!(m.should_attempt(0));
        m.on_calibration(0, Some(calibration(0.0, 0.0)));
        assert!(!m.should_attempt(1));
        // Lost by analysis: an attempt at once.
        m.on_lost(4, LostReason::Analysis { detail: "x".into() });
        assert!(m.needs_calibration());
        assert!(m.should_attempt(4));
        // It saw no face: the next one waits for the gap.
        m.note_search(4, false);
        m.on_calibration(4, None);
        assert!(!m.should_attempt(13), "within the gap");
        assert!(m.should_attempt(14));
        // It saw a face (turned: no calibration): every frame while it is seen.
        m.note_search(14, true);
        m.on_calibration(14, None);
        assert!(m.should_attempt(15));
        assert!(matches!(
            m.on_tracking(15),
            Some(CalibrationEvent::Recovered { frame: 15, .. })
        ));
        assert!(!m.needs_calibration());
        assert_eq!(m.on_tracking(16), None);
        // A new loss starts afresh.
        m.on_lost(20, LostReason::Analysis { detail: "x".into() });
        assert!(m.should_attempt(20));
        assert!(matches!(
            m.on_calibration(20, Some(calibration(0.0, 30.0))),
            CalibrationEvent::Recalibrated {
                needs_texture: true,
                ..
            }
        ));
        // A requested re-fit waits for the gap since the last calibration.
        m.on_lost(21, LostReason::Requested);
        assert!(!m.should_attempt(29));
        assert!(m.should_attempt(30));
    }

    #[test]
    fn losses_are_ignored_before_calibration() {
        let mut m = CalibrationMachine::new(ReinitOptions::default());
        assert_eq!(m.on_face_flag(0, Some(0.1)), None);
        assert!(matches!(m.phase(), Phase::WaitingForFace { .. }));
    }
}
