//! Rate control (SPEC.md §6): per frame, a Lagrangian choice among "skip" and "code at
//! knob q" (q = 0..=MAX_Q), each priced by a trial encode on copies of the coder state:
//!
//! ```text
//! minimise  D(option) + λ·R(option)     subject to the hard 2-s window cap
//! ```
//!
//! λ follows a bucket of unspent bits that fills at the target rate and is capped (so
//! unspent bits are lost, never padded: that is the reported undershoot). The hard cap
//! is conservative: it charges the open packet, as if emitted now, against the bits
//! already emitted in the window's other W − 1 frame slots, so every window of
//! W = 2 s · fps frame slots carries at most `tolerance × target × 2 s` bits.

use crate::error::Result;
use crate::params::{FrameControl, FrameKind, ParameterEncoder, PushReport};
use crate::quant::MAX_Q;
use std::collections::VecDeque;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateConfig {
    /// Target parameter bit rate, bits per second (300..2000 is the design range).
    pub target_bps: f64,
    pub fps: f64,
    /// Length of the sliding window of the constraint.
    pub window_seconds: f64,
    /// Allowed excess over the target in any window (1.10 = +10 %).
    pub tolerance: f64,
    /// Seconds between Refresh packets (None: never); they are postponed while they
    /// would break the window cap.
    pub refresh_seconds: Option<f64>,
    /// Coarsest knob the controller may pick.
    pub max_q: u8,
    /// Code the last frame of every packet when the window allows (never skip it): a
    /// skipped frame is shown only once its next anchor arrives, so a packet ending in
    /// skips holds its last frames back a packet interval. For low-delay live streams;
    /// it costs a little quality at the lowest rates (a coded frame where skipping was
    /// cheaper).
    pub anchor_packet_ends: bool,
}

impl RateConfig {
    pub fn new(target_bps: f64, fps: f64) -> RateConfig {
        RateConfig {
            target_bps,
            fps,
            window_seconds: 2.0,
            tolerance: 1.10,
            // A Refresh costs ≈ 25 bytes: every 10 s at the lowest rates (≈ 7 % of 300
            // bit/s), every 5 s above 600 bit/s.
            refresh_seconds: Some(if target_bps < 600.0 { 10.0 } else { 5.0 }),
            max_q: MAX_Q,
            anchor_packet_ends: false,
        }
    }
}

/// What the controller measured.
#[derive(Debug, Clone, PartialEq)]
pub struct RateReport {
    pub frames: u64,
    pub coded_frames: u64,
    pub skipped_frames: u64,
    pub refresh_frames: u64,
    /// All parameter-stream bits emitted (Parameters, Refresh, End).
    pub total_bits: u64,
    pub seconds: f64,
    pub mean_bps: f64,
    /// Largest number of bits emitted in any window of W frame slots.
    pub max_window_bits: u64,
    /// tolerance × target × window.
    pub window_limit_bits: f64,
    /// Windows over the limit (should be 0).
    pub window_violations: u64,
    /// target × seconds − total bits (bits left unused; positive = undershoot).
    pub undershoot_bits: f64,
    /// Mean knob over coded frames.
    pub mean_q: f64,
    /// Budget lost because the bucket was full (the controller found nothing worth the
    /// bits: the main part of the undershoot).
    pub capped_bits: f64,
}

#[derive(Debug, Clone)]
pub struct RateController {
    config: RateConfig,
    window: usize,
    /// Bits emitted per frame slot, the last `window` slots.
    slots: VecDeque<u64>,
    slot_sum: u64,
    /// The window limit in force at each of those slots (it changes when the target
    /// does, [`RateController::set_target_bps`]): a window is held to the highest.
    slot_limits: VecDeque<f64>,
    /// Unspent bits (emitted bits charged at emission).
    bucket: f64,
    bucket_cap: f64,
    log_lambda: f64,
    frames_since_refresh: u64,
    report: RateReport,
    q_sum: f64,
    /// Bits of the last Refresh (or its estimate), reserved ahead of the next one.
    refresh_bits: f64,
    /// A Refresh was asked for (a receiver lost a packet): sent as soon as it fits.
    refresh_wanted: bool,
}

/// Bits kept free under the window limit for the arithmetic coder's rounding and the
/// estimate's error (up to 7 bits of padding; the estimate already has 4 bits of
/// termination).
const SAFETY_BITS: f64 = 12.0;
/// λ changes by a factor e per this many bits of bucket error (proportional term), and
/// its logarithm drifts by `LAMBDA_INTEGRAL_GAIN` per frame and unit of error (integral
/// term). Measured on the synthetic trajectories (examples/rate_table.rs): a scale of a
/// few coded frames lets λ track the budget closely at every rate.
const LAMBDA_SCALE_BITS: f64 = 60.0;
const LAMBDA_INTEGRAL_GAIN: f64 = 0.04;
/// Size of an End packet (type, length, a 2-byte count varint, CRC-16: 6 bytes).
const END_BITS: f64 = 48.0;
/// An upper bound on the bits of one skipped frame in a long skip run (the model
/// adapts to P(skip) ≈ 1 − 1/30 quickly; the first costs ≈ 1 bit).
const SKIP_BITS_BOUND: f64 = 1.0;

impl RateController {
    pub fn new(config: RateConfig) -> RateController {
        let window = (config.window_seconds * config.fps).round().max(1.0) as usize;
        // Savings beyond the window's slack (tolerance − 1)·window could never be spent
        // without breaking the window cap, so the bucket holds no more than that.
        let slack = ((config.tolerance - 1.0) * config.window_seconds).max(0.05);
        let bucket_cap = slack * config.target_bps;
        RateController {
            config,
            window,
            slots: VecDeque::with_capacity(window),
            slot_sum: 0,
            slot_limits: VecDeque::with_capacity(window),
            bucket: 0.5 * bucket_cap,
            bucket_cap,
            log_lambda: 0.0,
            frames_since_refresh: 0,
            report: RateReport {
                frames: 0,
                coded_frames: 0,
                skipped_frames: 0,
                refresh_frames: 0,
                total_bits: 0,
                seconds: 0.0,
                mean_bps: 0.0,
                max_window_bits: 0,
                window_limit_bits: config.tolerance * config.target_bps * config.window_seconds,
                window_violations: 0,
                undershoot_bits: 0.0,
                mean_q: 0.0,
                capped_bits: 0.0,
            },
            q_sum: 0.0,
            // ≈ 7 bytes of framing + 14 levels of 1-2 bytes.
            refresh_bits: 240.0,
            refresh_wanted: false,
        }
    }

    /// Asks for a Refresh at the next frame the 2-s window has room for, closing the
    /// open packet early: a receiver that lost a packet resumes there (SPEC §4.4).
    pub fn request_refresh(&mut self) {
        self.refresh_wanted = true;
    }

    /// A new target from the next frame on (the call's path changed): the window limit
    /// and the bucket follow it.
    pub fn set_target_bps(&mut self, target_bps: f64) {
        self.config.target_bps = target_bps;
        let c = &self.config;
        self.report.window_limit_bits = c.tolerance * c.target_bps * c.window_seconds;
        let slack = ((c.tolerance - 1.0) * c.window_seconds).max(0.05);
        self.bucket_cap = slack * c.target_bps;
        self.bucket = self.bucket.min(self.bucket_cap);
    }

    pub fn config(&self) -> RateConfig {
        self.config
    }

    fn per_frame(&self) -> f64 {
        self.config.target_bps / self.config.fps
    }

    /// Bits already emitted that fall in the window ending `ahead` slots after the
    /// current frame's slot: the slots n − W + 1 + ahead .. n − 1.
    fn history_bits(&self, ahead: usize) -> u64 {
        // `slots` holds n − len .. n − 1; the window wants the last W − 1 − ahead of them.
        let keep = self.window.saturating_sub(1 + ahead);
        let drop = self.slots.len().saturating_sub(keep);
        self.slot_sum - self.slots.iter().take(drop).sum::<u64>()
    }

    /// Picks the frame's control: Refresh when due and affordable, else the option
    /// minimising D + λR among skip and every knob that fits the window cap.
    pub fn decide(&mut self, enc: &ParameterEncoder, x: &[f32]) -> Result<FrameControl> {
        self.decide_with(enc, x, true)
    }

    /// [`Self::decide`], with or without the choice of skipping the frame.
    fn decide_with(
        &mut self,
        enc: &ParameterEncoder,
        x: &[f32],
        may_skip: bool,
    ) -> Result<FrameControl> {
        let open = self.fill_bucket(enc);
        let open_or_new = if open > 0.0 {
            open
        } else {
            enc.new_packet_overhead_bits()
        };
        let limit = self.report.window_limit_bits - SAFETY_BITS;
        // The open packet is emitted `left` frames from now (unless a Refresh comes
        // first, which checks its own window when it does): only the history inside the
        // window ending then counts against it.
        let left = enc.frames_left_in_packet() as usize;
        let later = left as f64 * SKIP_BITS_BOUND;
        let history = self.history_bits(left) as f64;
        // A Refresh due within the window is planned for: its bits are kept free, a
        // growing share of them as it comes closer (the packets of the window it will be
        // emitted in each leave their part), so that it never waits long for room.
        let refresh_reserve = match self.config.refresh_seconds {
            Some(period) => {
                let to_go = period * self.config.fps - self.frames_since_refresh as f64;
                self.refresh_bits * (1.0 - to_go / self.window as f64).clamp(0.0, 1.0)
            }
            None => 0.0,
        };
        let room = limit - history - open_or_new - later - refresh_reserve;
        let level = self.bucket - open;
        let mid = 0.5 * self.bucket_cap;
        let scale = LAMBDA_SCALE_BITS.min(mid.max(1.0));
        let mut error = (mid - level) / scale;
        // With short packets (≥ 4 per window) also push λ up as the window fills (within
        // the last 10 % of the limit), so that the hard cap rarely has to force a skip at
        // a bad moment. With long packets the fill swings by a whole packet by design.
        if enc.config().frames_per_packet as usize * 4 <= self.window {
            let fill = history + open_or_new + later;
            let w_err = (fill - 0.9 * limit) / (0.1 * limit) * 2.0;
            error = error.max(w_err);
        }
        self.log_lambda = (self.log_lambda + LAMBDA_INTEGRAL_GAIN * error).clamp(-12.0, 14.0);
        let lambda = (self.log_lambda + 1.0 * error).clamp(-12.0, 16.0).exp();

        if self.refresh_wanted {
            // The receiver can use no Parameters before the Refresh: skip (a bit a
            // frame) until the window has room for it.
            return Ok(self
                .refresh_that_fits(enc, x, open)?
                .unwrap_or(FrameControl::skip()));
        }
        if let Some(period) = self.config.refresh_seconds {
            let due = self.frames_since_refresh as f64 >= period * self.config.fps;
            // Sent between packets (no open packet), so it does not cut one short.
            if due && open == 0.0 {
                let q = enc.current_q().min(self.config.max_q);
                let t = enc.trial(x, FrameControl::refresh(q))?;
                self.refresh_bits = t.bits;
                if t.bits <= limit - self.history_bits(0) as f64 {
                    return Ok(FrameControl::refresh(q));
                }
            }
        }

        let skip = enc.trial(x, FrameControl::skip())?;
        // Low delay: the last frame of a packet is coded when the window allows.
        let skip_cost = if !may_skip || (left == 0 && self.config.anchor_packet_ends) {
            f64::INFINITY
        } else {
            skip.distortion + lambda * skip.bits
        };
        let mut best = (skip_cost, FrameControl::skip());
        for q in 0..=self.config.max_q {
            let t = enc.trial(x, FrameControl::code(q))?;
            if t.bits > room {
                continue;
            }
            let j = t.distortion + lambda * t.bits;
            if j < best.0 {
                best = (j, FrameControl::code(q));
            }
        }
        Ok(best.1)
    }

    /// A frame slot's share of the budget goes into the bucket; returns the open
    /// packet's bits.
    fn fill_bucket(&mut self, enc: &ParameterEncoder) -> f64 {
        let open = enc.open_packet_bits();
        // The cap applies to the bits not yet committed: those of the open packet are
        // spent already, though charged only when the packet is emitted.
        let filled = self.bucket + self.per_frame();
        self.bucket = filled.min(self.bucket_cap + open);
        self.report.capped_bits += filled - self.bucket;
        open
    }

    /// Codes `x` now, not skipped (its values known at once, which a texture patch
    /// taken at this frame needs), at the knob [`Self::decide`] would choose among the
    /// coded ones; predicted, a fraction of a Refresh's cost. None, and nothing coded,
    /// when no coded frame fits the window's room (the controller's state has moved:
    /// call it on a copy).
    pub fn encode_anchor(
        &mut self,
        enc: &mut ParameterEncoder,
        x: &[f32],
    ) -> Result<Option<PushReport>> {
        let control = self.decide_with(enc, x, false)?;
        if control.kind == FrameKind::Skip {
            return Ok(None);
        }
        let report = enc.push(x, control)?;
        self.record(control, &report);
        Ok(Some(report))
    }

    /// Codes `x` as a Refresh now, whatever the window: a reference texture taken at
    /// this frame's state (SPEC §4.2, codec 2) needs its values known at once. At the
    /// finest knob whose Refresh fits the 2-s window's room, else at the coarsest (about
    /// 100 bits, once per recovery).
    pub fn encode_refresh(&mut self, enc: &mut ParameterEncoder, x: &[f32]) -> Result<PushReport> {
        let open = self.fill_bucket(enc);
        let control = self
            .refresh_that_fits(enc, x, open)?
            .unwrap_or(FrameControl::refresh(self.config.max_q));
        let report = enc.push(x, control)?;
        self.record(control, &report);
        Ok(report)
    }

    /// The finest Refresh of `x` whose bits fit the 2-s window's room now (the open
    /// packet, `open` bits, is closed first and goes out in this slot too): a coarser
    /// knob makes a smaller Refresh.
    fn refresh_that_fits(
        &self,
        enc: &ParameterEncoder,
        x: &[f32],
        open: f64,
    ) -> Result<Option<FrameControl>> {
        let limit = self.report.window_limit_bits - SAFETY_BITS;
        let room = limit - self.history_bits(0) as f64 - open;
        for q in enc.current_q().min(self.config.max_q)..=self.config.max_q {
            if enc.trial(x, FrameControl::refresh(q))?.bits <= room {
                return Ok(Some(FrameControl::refresh(q)));
            }
        }
        Ok(None)
    }

    /// A frame slot with no frame to code (a live source's late frame): skipped, and
    /// booked like any frame. `x` is the last vector sent (a skip carries no values).
    pub fn skip(&mut self, enc: &mut ParameterEncoder, x: &[f32]) -> Result<PushReport> {
        self.fill_bucket(enc);
        let control = FrameControl::skip();
        let report = enc.push(x, control)?;
        self.record(control, &report);
        Ok(report)
    }

    /// Books what `push` did (call once per frame, after it).
    pub fn record(&mut self, control: FrameControl, report: &PushReport) {
        match control.kind {
            FrameKind::Code => {
                self.report.coded_frames += 1;
                self.q_sum += control.q as f64;
            }
            FrameKind::Skip => self.report.skipped_frames += 1,
            FrameKind::Refresh => self.report.refresh_frames += 1,
        }
        if control.kind == FrameKind::Refresh {
            self.frames_since_refresh = 0;
            self.refresh_wanted = false;
        } else {
            self.frames_since_refresh += 1;
        }
        self.report.frames += 1;
        self.advance_slot();
        self.add_bits(report.emitted_bits);
    }

    /// Bits a packet sent outside `push` may have in the current slot without taking the
    /// 2-s window past its limit, once the open Parameters packet is emitted too.
    pub fn room_for_extra(&self, enc: &ParameterEncoder) -> f64 {
        self.report.window_limit_bits - SAFETY_BITS - self.slot_sum as f64 - enc.open_packet_bits()
    }

    /// Books bits emitted outside `push` (End from `finish`, a Recalibration) in the
    /// current frame slot.
    pub fn record_extra(&mut self, bits: u64) {
        if self.slots.is_empty() {
            self.slots.push_back(0);
            self.slot_limits.push_back(self.report.window_limit_bits);
        }
        self.add_bits(bits);
    }

    fn add_bits(&mut self, bits: u64) {
        if let Some(last) = self.slots.back_mut() {
            *last += bits;
        }
        self.slot_sum += bits;
        self.bucket -= bits as f64;
        self.report.total_bits += bits;
        self.report.max_window_bits = self.report.max_window_bits.max(self.slot_sum);
        let limit = self
            .slot_limits
            .iter()
            .copied()
            .fold(self.report.window_limit_bits, f64::max);
        if bits > 0 && self.slot_sum as f64 > limit {
            self.report.window_violations += 1;
        }
    }

    /// Ends the stream (`enc.finish()`) and books the last packet and End at the slot
    /// the open packet was planned for: a live sender sends them at that time (at most
    /// one packet duration after the last frame), so the windows hold.
    pub fn finish(&mut self, enc: &mut ParameterEncoder) -> Result<u64> {
        if enc.open_packet_bits() > 0.0 {
            for _ in 0..=enc.frames_left_in_packet() {
                self.advance_slot();
            }
        }
        // The End packet is optional (SPEC.md §4.6): it is sent only if it fits.
        let with_end = self.slot_sum as f64 + enc.open_packet_bits() + END_BITS + SAFETY_BITS
            <= self.report.window_limit_bits;
        let bits = if with_end {
            enc.finish()?
        } else {
            enc.finish_without_end()?
        };
        self.record_extra(bits);
        Ok(bits)
    }

    fn advance_slot(&mut self) {
        if self.slots.len() >= self.window {
            let old = self.slots.pop_front().unwrap_or(0);
            self.slot_sum -= old;
            self.slot_limits.pop_front();
        }
        self.slots.push_back(0);
        self.slot_limits.push_back(self.report.window_limit_bits);
    }

    /// Decide, push and record one frame.
    pub fn encode(&mut self, enc: &mut ParameterEncoder, x: &[f32]) -> Result<PushReport> {
        let control = self.decide(enc, x)?;
        let report = enc.push(x, control)?;
        self.record(control, &report);
        Ok(report)
    }

    pub fn report(&self) -> RateReport {
        let mut r = self.report.clone();
        r.seconds = r.frames as f64 / self.config.fps;
        r.mean_bps = if r.seconds > 0.0 {
            r.total_bits as f64 / r.seconds
        } else {
            0.0
        };
        r.undershoot_bits = self.config.target_bps * r.seconds - r.total_bits as f64;
        r.mean_q = if r.coded_frames > 0 {
            self.q_sum / r.coded_frames as f64
        } else {
            0.0
        };
        r
    }
}
