//! Coding of the per-frame parameter vectors (SPEC.md §5): closed-loop DPCM with a damped
//! second-order predictor, uniform quantisers with one knob, temporal decimation by skip
//! flags with linear interpolation, and context-modelled binary arithmetic coding of the
//! quantised residuals.
//!
//! Encoder and decoder share [`CodecState`]: the encoder predicts from exactly the values
//! the decoder reconstructs, so quantisation errors never accumulate (closed loop).

use crate::arith::{self, BitModel};
use crate::error::{ProtocolError, Result};
use crate::packet::{
    Header, Packet, Parameters, Recalibration, Refresh, MAX_FRAMES_PER_PACKET, MAX_LEVEL,
};
use crate::quant::{QuantTable, MAX_Q};
use candide::Model;

/// Largest |reconstructed value| a decoder accepts; anything beyond is corrupt data (no
/// angle in radians, pel offset or AU value comes near it).
pub const MAX_ABS_VALUE: f64 = 1.0e6;
/// Largest exponent of the magnitude code: |level| ≤ 2^24 = MAX_LEVEL.
const MAX_EXPONENT: u32 = 24;
/// Unary bins with their own context; later bins share the last one.
const EXPO_BINS: usize = 8;
const QMAG_BINS: usize = 6;

/// The adaptive models (SPEC.md §5.3.2). They persist across Parameters packets and are
/// reset by Refresh, Recalibration and the Header.
#[derive(Debug, Clone)]
struct Contexts {
    /// Skip flag, by the previous frame's skip flag.
    skip: [BitModel; 2],
    q_change: BitModel,
    q_sign: BitModel,
    q_mag: [BitModel; QMAG_BINS],
    /// Per parameter, by the class of the previous coded level: 0, ±1, |·| ≥ 2.
    zero: Vec<[BitModel; 3]>,
    /// Per parameter, by the sign of the previous coded level: 0, +, −.
    sign: Vec<[BitModel; 3]>,
    /// Per parameter, by previous class (|·| ≤ 1 or ≥ 2), per unary bin.
    expo: Vec<[[BitModel; EXPO_BINS]; 2]>,
    prev_level: Vec<i64>,
    prev_skip: bool,
}

impl Contexts {
    fn new(p: usize) -> Contexts {
        Contexts {
            skip: [BitModel::default(); 2],
            // The knob rarely changes: a prior of 4:1 for "no change".
            q_change: BitModel::with_prior(4, 1),
            q_sign: BitModel::default(),
            q_mag: [BitModel::default(); QMAG_BINS],
            zero: vec![[BitModel::default(); 3]; p],
            sign: vec![[BitModel::default(); 3]; p],
            expo: vec![[[BitModel::default(); EXPO_BINS]; 2]; p],
            prev_level: vec![0; p],
            prev_skip: false,
        }
    }
}

fn mag_class(level: i64) -> usize {
    level.unsigned_abs().min(2) as usize
}

fn sign_class(level: i64) -> usize {
    match level.signum() {
        0 => 0,
        1 => 1,
        _ => 2,
    }
}

/// Where binary decisions go: the arithmetic coder, or a meter that only adds up their
/// information content (for the rate controller's trial encodes).
trait Sink {
    fn bit(&mut self, bit: bool, model: &mut BitModel);
    fn raw(&mut self, bit: bool);
}

impl Sink for arith::Encoder {
    fn bit(&mut self, bit: bool, model: &mut BitModel) {
        self.encode(bit, model);
    }
    fn raw(&mut self, bit: bool) {
        self.encode_raw(bit);
    }
}

#[derive(Debug, Default)]
struct Meter {
    bits: f64,
}

impl Sink for Meter {
    fn bit(&mut self, bit: bool, model: &mut BitModel) {
        self.bits += model.cost(bit);
        model.update(bit);
    }
    fn raw(&mut self, _bit: bool) {
        self.bits += arith::RAW_BIT_COST;
    }
}

/// One frame's syntax elements.
#[derive(Debug, Clone, PartialEq, Eq)]
enum FrameSyntax {
    Skip,
    Coded { q: u8, levels: Vec<i64> },
}

/// SPEC.md §5.3.3: skip flag; knob change; per parameter zero flag, sign, unary exponent,
/// raw mantissa.
fn write_frame<S: Sink>(s: &mut S, ctx: &mut Contexts, q_old: u8, frame: &FrameSyntax) {
    let skip = matches!(frame, FrameSyntax::Skip);
    s.bit(skip, &mut ctx.skip[ctx.prev_skip as usize]);
    ctx.prev_skip = skip;
    let FrameSyntax::Coded { q, levels } = frame else {
        return;
    };
    let delta = *q as i32 - q_old as i32;
    s.bit(delta != 0, &mut ctx.q_change);
    if delta != 0 {
        s.bit(delta < 0, &mut ctx.q_sign);
        // |delta| − 1 in unary.
        for i in 0..(delta.unsigned_abs() - 1) as usize {
            s.bit(true, &mut ctx.q_mag[i.min(QMAG_BINS - 1)]);
        }
        if (delta.unsigned_abs() as u8) < MAX_Q {
            let i = (delta.unsigned_abs() - 1) as usize;
            s.bit(false, &mut ctx.q_mag[i.min(QMAG_BINS - 1)]);
        }
    }
    for (k, &level) in levels.iter().enumerate() {
        let (Some(zero), Some(sign), Some(expo), Some(prev)) = (
            ctx.zero.get_mut(k),
            ctx.sign.get_mut(k),
            ctx.expo.get_mut(k),
            ctx.prev_level.get_mut(k),
        ) else {
            return;
        };
        let class = mag_class(*prev);
        s.bit(level != 0, &mut zero[class]);
        if level != 0 {
            s.bit(level < 0, &mut sign[sign_class(*prev)]);
            let m = level.unsigned_abs().min(MAX_LEVEL as u64);
            let e = 63 - m.leading_zeros();
            let bins = &mut expo[(class == 2) as usize];
            for i in 0..e as usize {
                s.bit(true, &mut bins[i.min(EXPO_BINS - 1)]);
            }
            if e < MAX_EXPONENT {
                s.bit(false, &mut bins[(e as usize).min(EXPO_BINS - 1)]);
            }
            for b in (0..e).rev() {
                s.raw((m >> b) & 1 == 1);
            }
        }
        *prev = level;
    }
}

fn read_frame(
    d: &mut arith::Decoder,
    ctx: &mut Contexts,
    q_old: u8,
    p: usize,
) -> Result<FrameSyntax> {
    let skip = d.decode(&mut ctx.skip[ctx.prev_skip as usize]);
    ctx.prev_skip = skip;
    if skip {
        return Ok(FrameSyntax::Skip);
    }
    let mut q = q_old;
    if d.decode(&mut ctx.q_change) {
        let negative = d.decode(&mut ctx.q_sign);
        let mut mag: u32 = 1;
        while (mag as u8) < MAX_Q {
            let i = (mag - 1) as usize;
            if !d.decode(&mut ctx.q_mag[i.min(QMAG_BINS - 1)]) {
                break;
            }
            mag += 1;
        }
        let new = if negative {
            q_old as i32 - mag as i32
        } else {
            q_old as i32 + mag as i32
        };
        if !(0..=MAX_Q as i32).contains(&new) {
            return Err(ProtocolError::CorruptParameters(format!(
                "quantiser knob {new} out of 0..={MAX_Q}"
            )));
        }
        q = new as u8;
    }
    let mut levels = Vec::with_capacity(p);
    for k in 0..p {
        let (Some(zero), Some(sign), Some(expo), Some(prev)) = (
            ctx.zero.get_mut(k),
            ctx.sign.get_mut(k),
            ctx.expo.get_mut(k),
            ctx.prev_level.get_mut(k),
        ) else {
            return Err(ProtocolError::CorruptParameters("parameter count".into()));
        };
        let class = mag_class(*prev);
        let mut level = 0i64;
        if d.decode(&mut zero[class]) {
            let negative = d.decode(&mut sign[sign_class(*prev)]);
            let bins = &mut expo[(class == 2) as usize];
            let mut e = 0u32;
            while e < MAX_EXPONENT && d.decode(&mut bins[(e as usize).min(EXPO_BINS - 1)]) {
                e += 1;
            }
            let mut m: u64 = 1;
            for _ in 0..e {
                m = (m << 1) | d.decode_raw() as u64;
            }
            if m > MAX_LEVEL as u64 {
                return Err(ProtocolError::CorruptParameters(format!(
                    "residual level {m} above {MAX_LEVEL}"
                )));
            }
            level = if negative { -(m as i64) } else { m as i64 };
        }
        *prev = level;
        levels.push(level);
    }
    Ok(FrameSyntax::Coded { q, levels })
}

/// The prediction and reconstruction state both ends keep in lock-step.
#[derive(Debug, Clone)]
struct CodecState {
    quant: QuantTable,
    base: Vec<f64>,
    ctx: Contexts,
    /// Last anchor (coded, refreshed, or the virtual base frame) and the one before.
    last: (i64, Vec<f64>),
    prev: Option<(i64, Vec<f64>)>,
    q: u8,
    /// The adaptive predictor's learning (SPEC.md §5.2), per parameter; empty for a
    /// fixed damping.
    learnt: Vec<LearntDamping>,
    /// The virtual anchor's frame (the base state at frame −1 of the Header, i − 1 of a
    /// Recalibration at i; None after a Refresh): it is no observed motion, so no
    /// prediction from it is learnt from (it is an anchor for two anchors at most).
    virtual_anchor: Option<i64>,
}

/// One parameter's record of its past predictions and moves (SPEC.md §5.2, version
/// 1.7), decayed by λ per anchor: A = Σ d̂·d / s² and B = Σ d̂² / s² of the predicted
/// moves d̂ (undamped) against the moves d that came (s the base step), and M = Σ v²,
/// W = Σ 1 of the moves per frame v.
#[derive(Debug, Clone, Copy, Default)]
struct LearntDamping {
    agreement: f64,
    energy: f64,
    squared_moves: f64,
    moves: f64,
    /// sqrt(M / W), the RMS move per frame (NaN while W = 0): once per anchor, not in
    /// each of a frame's trial codings.
    typical_move: f64,
    /// The damping they give, clamp((A + 1/2) / (B + 1), 0, 1): the least-squares
    /// damping of the past predictions, with the fixed predictor's 1/2 as one more.
    damping: f64,
}

/// SPEC.md §5.2's (n − t1)/(t1 − t2), at most 4: how many of the last anchors' steps the
/// prediction for frame n goes ahead (one formula for the prediction and the learning).
fn prediction_reach(frame: i64, t1: i64, t2: i64) -> f64 {
    ((frame - t1) as f64 / (t1 - t2) as f64).min(4.0)
}

/// The adaptive predictor's forgetting factor λ per anchor (the binary64 nearest 0.995):
/// a memory of about 200 coded frames. Measured (before the move limit) on the shared
/// sequences and the similarity-warped portrait, face PSNR averaged over 250-600 bit/s
/// without patches, against the fixed α = 1/2: 0.97 +0.02 to +0.21 dB but foreman −0.11,
/// 0.99 carphone −0.07, 0.995 +0.06 to +0.22 on all six (the portrait +0.65 / +0.85).
const DAMPING_MEMORY: f64 = 0.995;

/// The damping before any prediction has been seen: the fixed predictor's 1/2.
const PRIOR_DAMPING: f64 = 0.5;

/// A predicted move is at most this many times the RMS of the moves per frame seen
/// (times the frames ahead): a jump (a re-fit, the end of a held face) is not
/// extrapolated. Measured on foreman (the fast turns and re-fits) over 13 rates from 250
/// to 2000 bit/s: frames below 15 dB 49 with the fixed predictor, 56 learning without
/// the limit, 43 with it; face PSNR 20.70 / 20.81 / 20.82 dB on average (4: as none).
const MOVE_LIMIT: f64 = 2.0;

impl LearntDamping {
    fn new() -> LearntDamping {
        LearntDamping {
            damping: PRIOR_DAMPING,
            typical_move: f64::NAN,
            ..LearntDamping::default()
        }
    }
}

impl CodecState {
    fn new(header: &Header) -> CodecState {
        let base: Vec<f64> = header.base.iter().map(|&v| v as f64).collect();
        CodecState {
            quant: header.quant.clone(),
            ctx: Contexts::new(header.parameter_count()),
            last: (-1, base.clone()),
            base,
            prev: None,
            q: default_start_q(),
            virtual_anchor: Some(-1),
            learnt: if header.adapts_prediction() {
                vec![LearntDamping::new(); header.parameter_count()]
            } else {
                Vec::new()
            },
        }
    }

    fn p(&self) -> usize {
        self.base.len()
    }

    /// Restart prediction at `frame` with `values` (Refresh: the frame's; Recalibration:
    /// the base state, `virtual_anchor`).
    fn restart(&mut self, frame: i64, values: Vec<f64>, virtual_anchor: bool) {
        self.ctx = Contexts::new(self.p());
        self.last = (frame, values);
        self.prev = None;
        self.learnt.fill(LearntDamping::new());
        self.virtual_anchor = virtual_anchor.then_some(frame);
    }

    /// SPEC.md §5.2: p = r1 + α·(r1 − r2)·(n − t1)/(t1 − t2), α = alpha8/8, or with the
    /// adaptive predictor each parameter's learnt damping and the move limited; first-order
    /// (p = r1) until two anchors exist.
    fn predict(&self, frame: i64) -> Vec<f64> {
        let (t1, r1) = &self.last;
        match &self.prev {
            Some((t2, r2)) if self.quant.predictor_alpha8 > 0 && t1 > t2 => {
                let reach = prediction_reach(frame, *t1, *t2);
                if !self.learnt.is_empty() {
                    return r1
                        .iter()
                        .zip(r2)
                        .zip(&self.learnt)
                        .map(|((a, b), learnt)| {
                            let moved = learnt.damping * reach * (a - b);
                            let limit = MOVE_LIMIT * learnt.typical_move * (frame - t1) as f64;
                            // No moves seen yet (W = 0: NaN): no limit.
                            if learnt.moves > 0.0 && limit >= 0.0 {
                                a + moved.clamp(-limit, limit)
                            } else {
                                a + moved
                            }
                        })
                        .collect();
                }
                let factor = (self.quant.predictor_alpha8 as f64 / 8.0) * reach;
                r1.iter()
                    .zip(r2)
                    .map(|(a, b)| a + factor * (a - b))
                    .collect()
            }
            _ => r1.clone(),
        }
    }

    fn anchor(&mut self, frame: i64, values: Vec<f64>) {
        self.learn(frame, &values);
        self.shift_anchors(frame, values);
    }

    /// The new anchor takes the last one's place, without learning (the decoder's replay
    /// of a packet's anchors, which only interpolates).
    fn shift_anchors(&mut self, frame: i64, values: Vec<f64>) {
        let old = std::mem::replace(&mut self.last, (frame, values));
        self.prev = Some(old);
    }

    /// The adaptive predictor's update at a new anchor `(frame, values)` (SPEC.md §5.2):
    /// the move the last two anchors predicted for it, undamped, against the move it made.
    fn learn(&mut self, frame: i64, values: &[f64]) {
        let (t1, r1) = &self.last;
        let Some((t2, r2)) = &self.prev else {
            return;
        };
        if self.learnt.is_empty() || t1 <= t2 || frame <= *t1 || self.virtual_anchor == Some(*t2) {
            return;
        }
        let reach = prediction_reach(frame, *t1, *t2);
        for (k, learnt) in self.learnt.iter_mut().enumerate() {
            let (Some(&r0), Some(&a), Some(&b)) = (values.get(k), r1.get(k), r2.get(k)) else {
                continue;
            };
            let predicted = reach * (a - b);
            let moved = r0 - a;
            let step = self.quant.base_steps.get(k).copied().unwrap_or(1.0) as f64;
            // In base steps squared, so that the prior weighs one step's prediction.
            let scale = step * step;
            learnt.agreement = DAMPING_MEMORY * learnt.agreement + predicted * moved / scale;
            learnt.energy = DAMPING_MEMORY * learnt.energy + predicted * predicted / scale;
            let per_frame = moved / (frame - t1) as f64;
            learnt.squared_moves = DAMPING_MEMORY * learnt.squared_moves + per_frame * per_frame;
            learnt.moves = DAMPING_MEMORY * learnt.moves + 1.0;
            learnt.typical_move = (learnt.squared_moves / learnt.moves).sqrt();
            let damping = (learnt.agreement + PRIOR_DAMPING) / (learnt.energy + 1.0);
            // Finite for every stream's values (|x| ≤ MAX_ABS_VALUE); NaN would not clamp.
            learnt.damping = if damping.is_finite() {
                damping.clamp(0.0, 1.0)
            } else {
                PRIOR_DAMPING
            };
        }
    }

    /// Linear interpolation of skipped frame `n` between the last anchor and `next`.
    fn interpolate(&self, n: i64, next: (i64, &[f64])) -> Vec<f32> {
        let (ta, ra) = (&self.last.0, &self.last.1);
        let (tb, rb) = next;
        let w = if tb > *ta {
            (n - ta) as f64 / (tb - ta) as f64
        } else {
            1.0
        };
        ra.iter()
            .zip(rb)
            .map(|(a, b)| (a + w * (b - a)) as f32)
            .collect()
    }

    fn refresh_levels(&self, x: &[f32], q: u8) -> Vec<i64> {
        x.iter()
            .enumerate()
            .map(|(k, &v)| {
                let base = self.base.get(k).copied().unwrap_or(0.0);
                quantise((v as f64 - base) / self.quant.step(k, q))
            })
            .collect()
    }

    fn refresh_values(&self, levels: &[i64], q: u8) -> Vec<f64> {
        levels
            .iter()
            .enumerate()
            .map(|(k, &l)| {
                self.base.get(k).copied().unwrap_or(0.0) + l as f64 * self.quant.step(k, q)
            })
            .collect()
    }
}

/// The knob a stream starts at (before any change is coded).
fn default_start_q() -> u8 {
    16
}

fn quantise(x: f64) -> i64 {
    (x.round() as i64).clamp(-MAX_LEVEL, MAX_LEVEL)
}

/// How a frame is to be coded (the frame-type decision).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    /// DPCM-coded in the open Parameters packet.
    Code,
    /// Not sent; the decoder interpolates it between its coded neighbours.
    Skip,
    /// Sent as an absolute Refresh packet (prediction and contexts restart).
    Refresh,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameControl {
    pub kind: FrameKind,
    /// Quantiser knob 0..=MAX_Q (ignored for skipped frames).
    pub q: u8,
}

impl FrameControl {
    pub fn code(q: u8) -> FrameControl {
        FrameControl {
            kind: FrameKind::Code,
            q,
        }
    }
    pub fn skip() -> FrameControl {
        FrameControl {
            kind: FrameKind::Skip,
            q: 0,
        }
    }
    pub fn refresh(q: u8) -> FrameControl {
        FrameControl {
            kind: FrameKind::Refresh,
            q,
        }
    }
}

/// What a trial encode of one frame would give.
#[derive(Debug, Clone, PartialEq)]
pub struct Trial {
    /// Estimated bits of the frame's symbols (plus the packet it needs, for Refresh).
    pub bits: f64,
    /// Mean over parameters of ((x − x̂)/base_step)²; for a skipped frame, of the
    /// prediction error (an upper-ish guess of the interpolation error).
    pub distortion: f64,
}

/// What one `push` did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushReport {
    /// Estimated bits of this frame's symbols.
    pub estimated_bits: f64,
    /// Bits of the packets this push emitted (a closed Parameters packet, a Refresh).
    pub emitted_bits: u64,
}

/// How parameter frames are put into packets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PacketConfig {
    /// Frames per Parameters packet: longer packets share the ≈ 7-byte packet overhead
    /// among more frames at the price of latency.
    pub frames_per_packet: u32,
    /// Largest Parameters packet, framing included (bytes): a packet that would grow
    /// past it is closed before the frame that would not fit. None: no limit. At least
    /// [`MIN_PACKET_BYTES`], which holds any one frame.
    pub max_packet_bytes: Option<usize>,
}

/// The smallest `max_packet_bytes` accepted: a Parameters packet holding one frame of
/// 17 parameters (6 + the 11 AUs a header may carry) at their largest levels, with
/// every bin at the coder's least likely probability (≈ 320 bits a parameter), stays
/// under it; a Refresh or an End is far smaller.
pub const MIN_PACKET_BYTES: usize = 800;

impl Default for PacketConfig {
    fn default() -> Self {
        PacketConfig {
            frames_per_packet: 15,
            max_packet_bytes: None,
        }
    }
}

impl PacketConfig {
    /// `frames_per_packet` frames a packet, no size limit.
    pub fn frames(frames_per_packet: u32) -> PacketConfig {
        PacketConfig {
            frames_per_packet,
            max_packet_bytes: None,
        }
    }

    /// A packet every second below 500 bit/s, every ½ s up to 1200 bit/s, else every ¼ s
    /// (overhead ≈ 56 bits per packet, i.e. ≤ 20 % of the budget at 300 bit/s).
    pub fn for_rate(target_bps: f64, fps: f64) -> PacketConfig {
        let seconds = if target_bps < 500.0 {
            1.0
        } else if target_bps < 1200.0 {
            0.5
        } else {
            0.25
        };
        PacketConfig {
            frames_per_packet: ((fps * seconds).round() as u32)
                .clamp(1, MAX_FRAMES_PER_PACKET as u32),
            max_packet_bytes: None,
        }
    }
}

#[derive(Debug, Clone)]
struct OpenPacket {
    first: u64,
    count: u32,
    coder: arith::Encoder,
    estimated_bits: f64,
}

/// Sans-IO parameter encoder: push one vector per frame (6 pose values then one per AU of
/// the header, in the header's units) with a [`FrameControl`]; take packets and the
/// reconstructed values the decoder will show.
#[derive(Debug, Clone)]
pub struct ParameterEncoder {
    state: CodecState,
    config: PacketConfig,
    next_frame: u64,
    open: Option<OpenPacket>,
    /// Skipped frames waiting for the next anchor (their reconstruction interpolates).
    skipped: Vec<u64>,
    packets: Vec<Packet>,
    reconstructed: Vec<(u64, Vec<f32>)>,
    finished: bool,
}

impl ParameterEncoder {
    pub fn new(header: &Header, config: PacketConfig) -> Result<ParameterEncoder> {
        header.validate()?;
        if config.frames_per_packet == 0 || config.frames_per_packet as u64 > MAX_FRAMES_PER_PACKET
        {
            return Err(ProtocolError::BadInput(format!(
                "frames per packet {} not in 1..={MAX_FRAMES_PER_PACKET}",
                config.frames_per_packet
            )));
        }
        if let Some(max) = config.max_packet_bytes.filter(|&m| m < MIN_PACKET_BYTES) {
            return Err(ProtocolError::BadInput(format!(
                "maximum packet size {max} bytes is under the {MIN_PACKET_BYTES} bytes one frame may need"
            )));
        }
        Ok(ParameterEncoder {
            state: CodecState::new(header),
            config,
            next_frame: 0,
            open: None,
            skipped: Vec::new(),
            packets: Vec::new(),
            reconstructed: Vec::new(),
            finished: false,
        })
    }

    pub fn parameter_count(&self) -> usize {
        self.state.p()
    }

    /// Index of the next frame `push` takes.
    pub fn next_frame(&self) -> u64 {
        self.next_frame
    }

    /// A new largest packet from the next packet on (a transport's datagram limit
    /// changed); at least [`MIN_PACKET_BYTES`].
    pub fn set_max_packet_bytes(&mut self, max: Option<usize>) {
        self.config.max_packet_bytes = max.map(|m| m.max(MIN_PACKET_BYTES));
    }

    /// The knob the next coded frame is predicted to change from.
    pub fn current_q(&self) -> u8 {
        self.state.q
    }

    pub fn config(&self) -> PacketConfig {
        self.config
    }

    /// Frames after the next one that will still go into the open packet before it is
    /// emitted (the packet closes after `frames_per_packet` frames).
    pub fn frames_left_in_packet(&self) -> u32 {
        let used = self.open.as_ref().map_or(0, |o| o.count);
        self.config.frames_per_packet.saturating_sub(used + 1)
    }

    /// Estimated bits of the open packet if it were closed now, overhead included.
    pub fn open_packet_bits(&self) -> f64 {
        match &self.open {
            Some(o) => o.estimated_bits + packet_overhead_bits(o.first, o.count, o.estimated_bits),
            None => 0.0,
        }
    }

    /// Estimated packet overhead (framing, check, frame index, termination) a new packet
    /// starting at the next frame would pay.
    pub fn new_packet_overhead_bits(&self) -> f64 {
        packet_overhead_bits(self.next_frame, self.config.frames_per_packet, 100.0)
    }

    fn check_input(&self, x: &[f32]) -> Result<()> {
        if self.finished {
            return Err(ProtocolError::BadInput("push after finish".into()));
        }
        if x.len() != self.state.p() {
            return Err(ProtocolError::BadInput(format!(
                "{} parameters, the header declares {}",
                x.len(),
                self.state.p()
            )));
        }
        if let Some(v) = x
            .iter()
            .find(|v| !v.is_finite() || v.abs() as f64 > MAX_ABS_VALUE)
        {
            return Err(ProtocolError::BadInput(format!("parameter value {v}")));
        }
        Ok(())
    }

    fn coded_syntax(&self, x: &[f32], q: u8) -> (FrameSyntax, Vec<f64>) {
        let n = self.next_frame as i64;
        let pred = self.state.predict(n);
        let mut levels = Vec::with_capacity(x.len());
        let mut recon = Vec::with_capacity(x.len());
        for (k, (&v, p)) in x.iter().zip(&pred).enumerate() {
            let step = self.state.quant.step(k, q);
            let l = quantise((v as f64 - p) / step);
            levels.push(l);
            recon.push(p + l as f64 * step);
        }
        (FrameSyntax::Coded { q, levels }, recon)
    }

    fn distortion(&self, x: &[f32], recon: &[f64]) -> f64 {
        let p = x.len().max(1) as f64;
        x.iter()
            .zip(recon)
            .enumerate()
            .map(|(k, (&v, r))| {
                let s = self.state.quant.base_steps.get(k).copied().unwrap_or(1.0) as f64;
                ((v as f64 - r) / s).powi(2)
            })
            .sum::<f64>()
            / p
    }

    /// Bits and distortion `push(x, control)` would give, without changing anything.
    pub fn trial(&self, x: &[f32], control: FrameControl) -> Result<Trial> {
        self.check_input(x)?;
        let q = control.q.min(MAX_Q);
        match control.kind {
            FrameKind::Skip => {
                let mut ctx = self.state.ctx.clone();
                let mut m = Meter::default();
                write_frame(&mut m, &mut ctx, self.state.q, &FrameSyntax::Skip);
                let pred = self.state.predict(self.next_frame as i64);
                Ok(Trial {
                    bits: m.bits,
                    distortion: self.distortion(x, &pred),
                })
            }
            FrameKind::Code => {
                let (syntax, recon) = self.coded_syntax(x, q);
                let mut ctx = self.state.ctx.clone();
                let mut m = Meter::default();
                write_frame(&mut m, &mut ctx, self.state.q, &syntax);
                Ok(Trial {
                    bits: m.bits,
                    distortion: self.distortion(x, &recon),
                })
            }
            FrameKind::Refresh => {
                let levels = self.state.refresh_levels(x, q);
                let recon = self.state.refresh_values(&levels, q);
                let packet = Packet::Refresh(Refresh {
                    frame_index: self.next_frame,
                    q,
                    levels,
                });
                Ok(Trial {
                    bits: packet.to_bytes()?.len() as f64 * 8.0,
                    distortion: self.distortion(x, &recon),
                })
            }
        }
    }

    /// Codes frame `next_frame()`.
    pub fn push(&mut self, x: &[f32], control: FrameControl) -> Result<PushReport> {
        self.check_input(x)?;
        let n = self.next_frame;
        let q = control.q.min(MAX_Q);
        let mut emitted = 0u64;
        let estimated;
        match control.kind {
            FrameKind::Refresh => {
                emitted += self.close_packet()?;
                let levels = self.state.refresh_levels(x, q);
                let recon = self.state.refresh_values(&levels, q);
                self.resolve_skipped(n as i64, &recon);
                let packet = Packet::Refresh(Refresh {
                    frame_index: n,
                    q,
                    levels,
                });
                let bits = packet.to_bytes()?.len() as u64 * 8;
                emitted += bits;
                estimated = bits as f64;
                self.packets.push(packet);
                self.reconstructed
                    .push((n, recon.iter().map(|&v| v as f32).collect()));
                self.state.restart(n as i64, recon, false);
                self.state.q = q;
            }
            FrameKind::Skip | FrameKind::Code => {
                let (syntax, recon) = match control.kind {
                    FrameKind::Skip => (FrameSyntax::Skip, None),
                    _ => {
                        let (s, r) = self.coded_syntax(x, q);
                        (s, Some(r))
                    }
                };
                let mut ctx_meter = self.state.ctx.clone();
                let mut m = Meter::default();
                write_frame(&mut m, &mut ctx_meter, self.state.q, &syntax);
                if self.would_overflow(&syntax)? {
                    emitted += self.close_packet()?;
                }
                let open = self.open.get_or_insert_with(|| OpenPacket {
                    first: n,
                    count: 0,
                    coder: arith::Encoder::new(),
                    estimated_bits: 0.0,
                });
                write_frame(&mut open.coder, &mut self.state.ctx, self.state.q, &syntax);
                open.estimated_bits += m.bits;
                open.count += 1;
                let full = open.count >= self.config.frames_per_packet;
                estimated = m.bits;
                match recon {
                    None => self.skipped.push(n),
                    Some(recon) => {
                        self.resolve_skipped(n as i64, &recon);
                        self.reconstructed
                            .push((n, recon.iter().map(|&v| v as f32).collect()));
                        self.state.anchor(n as i64, recon);
                        self.state.q = q;
                    }
                }
                if full {
                    emitted += self.close_packet()?;
                }
            }
        }
        self.next_frame += 1;
        Ok(PushReport {
            estimated_bits: estimated,
            emitted_bits: emitted,
        })
    }

    fn resolve_skipped(&mut self, n: i64, anchor: &[f64]) {
        for s in std::mem::take(&mut self.skipped) {
            let v = self.state.interpolate(s as i64, (n, anchor));
            self.reconstructed.push((s, v));
        }
    }

    /// Skipped frames with no later anchor hold the last anchor (as the decoder does).
    fn hold_skipped(&mut self) {
        let held: Vec<f32> = self.state.last.1.iter().map(|&v| v as f32).collect();
        for s in std::mem::take(&mut self.skipped) {
            self.reconstructed.push((s, held.clone()));
        }
    }

    /// Whether adding a frame of `syntax` to the open packet would make it larger than
    /// the maximum packet size (measured exactly, on copies of the coder).
    fn would_overflow(&self, syntax: &FrameSyntax) -> Result<bool> {
        let (Some(max), Some(open)) = (self.config.max_packet_bytes, &self.open) else {
            return Ok(false);
        };
        let mut coder = open.coder.clone();
        let mut ctx = self.state.ctx.clone();
        write_frame(&mut coder, &mut ctx, self.state.q, syntax);
        let packet = Packet::Parameters(Parameters {
            first_frame: open.first,
            frame_count: open.count + 1,
            data: coder.finish(),
        });
        Ok(packet.to_bytes()?.len() > max)
    }

    fn close_packet(&mut self) -> Result<u64> {
        let Some(open) = self.open.take() else {
            return Ok(0);
        };
        let packet = Packet::Parameters(Parameters {
            first_frame: open.first,
            frame_count: open.count,
            data: open.coder.finish(),
        });
        let bits = packet.to_bytes()?.len() as u64 * 8;
        self.packets.push(packet);
        Ok(bits)
    }

    /// Emits the open Parameters packet now (e.g. before a texture or at a cut).
    pub fn flush(&mut self) -> Result<u64> {
        self.close_packet()
    }

    /// New calibration from frame `next_frame()` on (after tracking loss): closes the open
    /// packet, emits a Recalibration packet, and restarts prediction from `state`.
    pub fn recalibrate(
        &mut self,
        model_scale: f64,
        shape: &[f32],
        state: &[f32],
        texture_follows: bool,
    ) -> Result<u64> {
        self.check_input(state)?;
        let mut emitted = self.close_packet()?;
        self.hold_skipped();
        let packet = Packet::Recalibration(Recalibration {
            frame_index: self.next_frame,
            texture_follows,
            model_scale,
            shape: shape.to_vec(),
            state: state.to_vec(),
        });
        emitted += packet.to_bytes()?.len() as u64 * 8;
        self.packets.push(packet);
        self.state.base = state.iter().map(|&v| v as f64).collect();
        let base = self.state.base.clone();
        self.state.restart(self.next_frame as i64 - 1, base, true);
        Ok(emitted)
    }

    /// Ends the stream: closes the open packet and emits End. Returns the bits emitted.
    pub fn finish(&mut self) -> Result<u64> {
        self.finish_inner(true)
    }

    /// Ends the stream without the (optional) End packet: the decoder then learns the end
    /// from the end of its input (`ParameterDecoder::finish`).
    pub fn finish_without_end(&mut self) -> Result<u64> {
        self.finish_inner(false)
    }

    fn finish_inner(&mut self, end: bool) -> Result<u64> {
        if self.finished {
            return Ok(0);
        }
        let mut emitted = self.close_packet()?;
        self.hold_skipped();
        if end {
            let packet = Packet::End {
                frame_count: self.next_frame,
            };
            emitted += packet.to_bytes()?.len() as u64 * 8;
            self.packets.push(packet);
        }
        self.finished = true;
        Ok(emitted)
    }

    /// Packets emitted since the last call, in stream order.
    pub fn take_packets(&mut self) -> Vec<Packet> {
        std::mem::take(&mut self.packets)
    }

    /// (frame index, values the decoder will show) for frames whose reconstruction is
    /// known, in frame order; a skipped frame appears once its next anchor is coded.
    pub fn take_reconstructed(&mut self) -> Vec<(u64, Vec<f32>)> {
        let mut v = std::mem::take(&mut self.reconstructed);
        v.sort_by_key(|(n, _)| *n);
        v
    }
}

/// Estimated framing cost of a Parameters packet (SPEC.md §3, §4.5): type, length,
/// CRC-16, first frame and count varints, and ≈ 4 bits of termination and padding.
fn packet_overhead_bits(first: u64, count: u32, payload_bits: f64) -> f64 {
    let varint_len = |v: u64| (64 - v.max(1).leading_zeros()).div_ceil(7).max(1) as f64;
    let payload_bytes = payload_bits / 8.0 + varint_len(first) + varint_len(count as u64);
    8.0 * (1.0
        + varint_len(payload_bytes as u64)
        + 2.0
        + varint_len(first)
        + varint_len(count as u64))
        + 4.0
}

/// How a decoded frame's values came about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameOrigin {
    Coded,
    /// A skipped frame, interpolated between its coded neighbours.
    Interpolated,
    Refresh,
    /// A skipped frame with no later anchor (before a recalibration or the end): held.
    Held,
    /// Lost or undecodable: extrapolated from the last good frames.
    Concealed,
}

/// What the decoder tells its user, in stream order.
#[derive(Debug, Clone, PartialEq)]
pub enum DecoderEvent {
    /// The parameters of one frame; every index appears exactly once, in order (except
    /// inside a gap longer than 300 frames (SPEC §3.2), reported by one Concealed event).
    Frame {
        index: u64,
        values: Vec<f32>,
        origin: FrameOrigin,
    },
    /// Frames `first .. first + count` were concealed (lost packet, corrupt data, joining
    /// mid-stream); decoding resumes at the next Refresh or Recalibration.
    Concealed {
        first: u64,
        count: u64,
        reason: String,
    },
    /// A packet was ignored (stale, duplicate, wrong size); nothing else changed.
    Ignored { reason: String },
    /// A new calibration applies from `frame_index`; render with its shape and scale.
    Recalibrated(Recalibration),
    /// The stream's End packet: `frame_count` frames in all.
    Ended { frame_count: u64 },
}

impl DecoderEvent {
    /// The values of a Frame event.
    pub fn frame_values(&self) -> Option<&[f32]> {
        match self {
            DecoderEvent::Frame { values, .. } => Some(values),
            _ => None,
        }
    }
}

/// Sans-IO parameter decoder: packets in, per-frame parameter vectors and events out.
#[derive(Debug, Clone)]
pub struct ParameterDecoder {
    state: CodecState,
    /// False after a loss until a Refresh or Recalibration restarts prediction.
    synced: bool,
    /// Next frame index to emit.
    next_out: u64,
    /// Decoded skipped frames waiting for their next anchor.
    skipped: Vec<u64>,
    /// The last two emitted vectors (for concealment by damped extrapolation).
    last_out: Vec<f64>,
    velocity: Vec<f64>,
    ended: bool,
    /// Picking a stream up under way ([`ParameterDecoder::join`]).
    joining: bool,
    /// While joining, a Recalibration set the state: Parameters right after it decode.
    joined_by_recalibration: bool,
}

/// Velocity decay per concealed frame: extrapolation fades into a hold.
const CONCEAL_DECAY: f64 = 0.7;

impl ParameterDecoder {
    /// Checks the header against the decoder's model (fingerprint) and starts decoding.
    pub fn new(header: &Header, model: &Model) -> Result<ParameterDecoder> {
        ParameterDecoder::with_fingerprint(header, model.fingerprint())
    }

    /// As [`new`](Self::new), given the model's fingerprint.
    pub fn with_fingerprint(header: &Header, fingerprint: u64) -> Result<ParameterDecoder> {
        header.validate()?;
        if header.model_fingerprint != fingerprint {
            return Err(ProtocolError::ModelMismatch {
                stream: header.model_fingerprint,
                local: fingerprint,
            });
        }
        let state = CodecState::new(header);
        let p = state.p();
        Ok(ParameterDecoder {
            last_out: state.base.clone(),
            velocity: vec![0.0; p],
            state,
            synced: true,
            next_out: 0,
            skipped: Vec::new(),
            ended: false,
            joining: false,
            joined_by_recalibration: false,
        })
    }

    pub fn parameter_count(&self) -> usize {
        self.state.p()
    }

    /// The stream is picked up under way (a receiver that connected to a call in
    /// progress, SPEC §7.4): nothing is concealed for the frames before it joined.
    /// Output starts at the first Refresh, or at a Recalibration whose Parameters follow
    /// it without a gap; packets before that are passed over silently.
    pub fn join(&mut self) {
        self.joining = true;
        self.joined_by_recalibration = false;
        self.synced = false;
        self.skipped.clear();
    }

    /// Whether the decoder is still waiting for the first frame it can show after
    /// [`ParameterDecoder::join`].
    pub fn is_joining(&self) -> bool {
        self.joining
    }

    /// Next frame index that will be emitted.
    pub fn next_frame(&self) -> u64 {
        self.next_out + self.skipped.len() as u64
    }

    pub fn is_synced(&self) -> bool {
        self.synced
    }

    fn emit(
        &mut self,
        out: &mut Vec<DecoderEvent>,
        index: u64,
        values: Vec<f32>,
        origin: FrameOrigin,
    ) {
        let v64: Vec<f64> = values.iter().map(|&v| v as f64).collect();
        if origin != FrameOrigin::Concealed {
            self.velocity = v64.iter().zip(&self.last_out).map(|(a, b)| a - b).collect();
        }
        self.last_out = v64;
        self.next_out = index + 1;
        out.push(DecoderEvent::Frame {
            index,
            values,
            origin,
        });
    }

    /// Conceals every frame up to (not including) `until`, pending skipped ones included.
    fn conceal_until(&mut self, out: &mut Vec<DecoderEvent>, until: u64, reason: &str) {
        self.skipped.clear();
        if until <= self.next_out {
            return;
        }
        let first = self.next_out;
        let count = until - first;
        // A gap longer than MAX_CONCEAL frames is reported as one event without a Frame
        // per index: a hostile index far ahead must not make us emit 2^40 frames.
        if count > MAX_CONCEAL {
            out.push(DecoderEvent::Concealed {
                first,
                count,
                reason: format!("{reason} (gap over {MAX_CONCEAL} frames: no frames output)"),
            });
            self.next_out = until;
            return;
        }
        out.push(DecoderEvent::Concealed {
            first,
            count,
            reason: reason.to_string(),
        });
        for n in first..until {
            for (x, v) in self.last_out.iter_mut().zip(self.velocity.iter_mut()) {
                *v *= CONCEAL_DECAY;
                *x += *v;
            }
            let values = self.last_out.iter().map(|&v| v as f32).collect();
            self.emit(out, n, values, FrameOrigin::Concealed);
        }
    }

    fn hold_skipped(&mut self, out: &mut Vec<DecoderEvent>) {
        let held: Vec<f32> = self.state.last.1.iter().map(|&v| v as f32).collect();
        for s in std::mem::take(&mut self.skipped) {
            self.emit(out, s, held.clone(), FrameOrigin::Held);
        }
    }

    /// A whole stored stream: every packet, then the end of input ([`Self::finish`]).
    pub fn push_all<'p>(
        &mut self,
        packets: impl IntoIterator<Item = &'p Packet>,
    ) -> Vec<DecoderEvent> {
        let mut events: Vec<DecoderEvent> = packets
            .into_iter()
            .flat_map(|p| self.push_packet(p))
            .collect();
        events.extend(self.finish());
        events
    }

    /// Decodes one packet; non-parameter packets other than Recalibration and End are
    /// ignored silently. Never fails: damage becomes Concealed/Ignored events.
    pub fn push_packet(&mut self, packet: &Packet) -> Vec<DecoderEvent> {
        let mut out = Vec::new();
        if self.ended {
            if matches!(packet, Packet::Parameters(_) | Packet::Refresh(_)) {
                out.push(DecoderEvent::Ignored {
                    reason: "packet after End".into(),
                });
            }
            return out;
        }
        if self.joining {
            match packet {
                Packet::Parameters(p)
                    if self.joined_by_recalibration && p.first_frame == self.next_frame() =>
                {
                    self.joining = false;
                }
                Packet::Parameters(_) => return out,
                Packet::Refresh(r) => {
                    self.joining = false;
                    self.next_out = self.next_out.max(r.frame_index);
                }
                Packet::Recalibration(c) => {
                    self.next_out = self.next_out.max(c.frame_index);
                    self.recalibration(c, &mut out);
                    self.joined_by_recalibration = self.synced;
                    return out;
                }
                _ => {}
            }
        }
        match packet {
            Packet::Parameters(p) => self.parameters(p, &mut out),
            Packet::Refresh(r) => self.refresh(r, &mut out),
            Packet::Recalibration(c) => self.recalibration(c, &mut out),
            Packet::End { frame_count } => {
                let expected = self.next_frame();
                if *frame_count > expected {
                    self.hold_skipped(&mut out);
                    self.conceal_until(&mut out, *frame_count, "frames lost before End");
                } else {
                    self.hold_skipped(&mut out);
                }
                self.ended = true;
                out.push(DecoderEvent::Ended {
                    frame_count: *frame_count,
                });
            }
            _ => {}
        }
        out
    }

    fn parameters(&mut self, p: &Parameters, out: &mut Vec<DecoderEvent>) {
        let expected = self.next_frame();
        let end = p.first_frame + p.frame_count as u64;
        if p.first_frame < expected {
            out.push(DecoderEvent::Ignored {
                reason: format!(
                    "Parameters for frames {}..{end} but frame {expected} is next",
                    p.first_frame
                ),
            });
            return;
        }
        if p.first_frame > expected {
            self.synced = false;
            self.conceal_until(out, p.first_frame, "packet lost");
            if self.next_out != p.first_frame {
                return;
            }
        }
        if !self.synced {
            self.conceal_until(out, end, "waiting for a Refresh");
            return;
        }
        // Decode on a copy: a corrupt packet must not leave the state half-updated.
        let mut state = self.state.clone();
        let mut decoder = arith::Decoder::new(&p.data);
        let mut frames = Vec::with_capacity(p.frame_count as usize);
        let p_count = state.p();
        for i in 0..p.frame_count as u64 {
            let n = p.first_frame + i;
            match read_frame(&mut decoder, &mut state.ctx, state.q, p_count) {
                Ok(FrameSyntax::Skip) => frames.push((n, None)),
                Ok(FrameSyntax::Coded { q, levels }) => {
                    let pred = state.predict(n as i64);
                    let recon: Vec<f64> = levels
                        .iter()
                        .zip(&pred)
                        .enumerate()
                        .map(|(k, (&l, p))| p + l as f64 * state.quant.step(k, q))
                        .collect();
                    if recon
                        .iter()
                        .any(|v| !v.is_finite() || v.abs() > MAX_ABS_VALUE)
                    {
                        return self.corrupt(out, end, "reconstructed value out of range");
                    }
                    state.q = q;
                    frames.push((n, Some(recon.clone())));
                    state.anchor(n as i64, recon);
                }
                Err(e) => return self.corrupt(out, end, &e.to_string()),
            }
            if decoder.overran(64) {
                return self.corrupt(out, end, "coded data too short");
            }
        }
        if decoder.unused_bits() > MAX_UNUSED_BITS {
            return self.corrupt(out, end, "coded data longer than its frames");
        }
        // Commit, then emit in order, resolving skipped frames at each anchor. The
        // interpolation uses the anchor before each coded frame, so replay the anchors.
        let mut replay = self.state.clone();
        for (n, recon) in frames {
            match recon {
                None => self.skipped.push(n),
                Some(r) => {
                    for s in std::mem::take(&mut self.skipped) {
                        let v = replay.interpolate(s as i64, (n as i64, &r));
                        self.emit(out, s, v, FrameOrigin::Interpolated);
                    }
                    let values = r.iter().map(|&v| v as f32).collect();
                    self.emit(out, n, values, FrameOrigin::Coded);
                    replay.shift_anchors(n as i64, r);
                }
            }
        }
        self.state = state;
    }

    fn corrupt(&mut self, out: &mut Vec<DecoderEvent>, end: u64, why: &str) {
        self.synced = false;
        self.conceal_until(out, end, &format!("corrupt Parameters packet: {why}"));
    }

    fn refresh(&mut self, r: &Refresh, out: &mut Vec<DecoderEvent>) {
        let expected = self.next_frame();
        if r.frame_index < expected {
            out.push(DecoderEvent::Ignored {
                reason: format!(
                    "Refresh for frame {} but frame {expected} is next",
                    r.frame_index
                ),
            });
            return;
        }
        if r.levels.len() != self.state.p() || r.q > MAX_Q {
            out.push(DecoderEvent::Ignored {
                reason: format!(
                    "Refresh with {} values, the header declares {}",
                    r.levels.len(),
                    self.state.p()
                ),
            });
            return;
        }
        let values = self.state.refresh_values(&r.levels, r.q);
        if values
            .iter()
            .any(|v| !v.is_finite() || v.abs() > MAX_ABS_VALUE)
        {
            out.push(DecoderEvent::Ignored {
                reason: "Refresh value out of range".into(),
            });
            return;
        }
        if r.frame_index > expected {
            self.conceal_until(out, r.frame_index, "packet lost before Refresh");
            if self.next_out != r.frame_index {
                return;
            }
        } else {
            for s in std::mem::take(&mut self.skipped) {
                let v = self
                    .state
                    .interpolate(s as i64, (r.frame_index as i64, &values));
                self.emit(out, s, v, FrameOrigin::Interpolated);
            }
        }
        let f: Vec<f32> = values.iter().map(|&v| v as f32).collect();
        self.emit(out, r.frame_index, f, FrameOrigin::Refresh);
        self.state.restart(r.frame_index as i64, values, false);
        self.state.q = r.q;
        self.synced = true;
    }

    fn recalibration(&mut self, c: &Recalibration, out: &mut Vec<DecoderEvent>) {
        if c.state.len() != self.state.p() {
            out.push(DecoderEvent::Ignored {
                reason: format!(
                    "Recalibration with {} values, the header declares {}",
                    c.state.len(),
                    self.state.p()
                ),
            });
            return;
        }
        let expected = self.next_frame();
        if c.frame_index < expected {
            out.push(DecoderEvent::Ignored {
                reason: format!(
                    "Recalibration for frame {} but frame {expected} is next",
                    c.frame_index
                ),
            });
            return;
        }
        self.hold_skipped(out);
        if c.frame_index > expected {
            self.conceal_until(out, c.frame_index, "packet lost before Recalibration");
            if self.next_out != c.frame_index {
                return;
            }
        }
        self.state.base = c.state.iter().map(|&v| v as f64).collect();
        let base = self.state.base.clone();
        self.state.restart(c.frame_index as i64 - 1, base, true);
        self.synced = true;
        out.push(DecoderEvent::Recalibrated(c.clone()));
    }

    /// End of input without an End packet: pending skipped frames hold.
    pub fn finish(&mut self) -> Vec<DecoderEvent> {
        let mut out = Vec::new();
        self.hold_skipped(&mut out);
        self.ended = true;
        out
    }
}

/// Coded data the frames did not use (SPEC.md §5.3.1: termination ≤ 2 bits + padding).
const MAX_UNUSED_BITS: usize = 16;

/// Longest gap the decoder fills with concealed Frame events (10 s at 30 fps); a longer
/// one is reported as a single Concealed event, so a forged frame index cannot make it
/// output billions of frames.
pub const MAX_CONCEAL: u64 = 300;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::POSE_COUNT;
    use candide::Model;

    /// A state with the adaptive predictor and one parameter of base step `s` (θh).
    fn adaptive_state() -> (CodecState, f64) {
        let header = Header::new(&Model::candide3(), 176, 144, (30, 1), &[]);
        assert!(header.adapts_prediction());
        let s = header.quant.base_steps[0] as f64;
        (CodecState::new(&header), s)
    }

    fn values(x: f64) -> Vec<f64> {
        let mut v = vec![0.0; POSE_COUNT];
        v[0] = x;
        v
    }

    /// SPEC §5.2 worked by hand: the Header's virtual anchor and the first anchor teach
    /// nothing; a steady move of one step a frame learns a damping near 1; a jump of 100
    /// steps after 50 such frames is extrapolated only as far as twice the RMS move.
    #[test]
    fn the_adaptive_predictor_learns_as_the_spec_computes() {
        let (mut state, s) = adaptive_state();
        state.anchor(0, values(0.0));
        state.anchor(1, values(s));
        assert_eq!(
            state.learnt[0].moves, 0.0,
            "nothing learnt from the virtual anchor"
        );
        assert_eq!(state.learnt[0].damping, 0.5);
        // The SPEC's sums, frame by frame: from frame 2 on d̂ = d = s, v = s.
        let (lambda, mut a, mut b, mut m, mut w) = (0.995f64, 0.0, 0.0, 0.0, 0.0);
        for n in 2..=50 {
            state.anchor(n, values(n as f64 * s));
            a = lambda * a + s * s / (s * s);
            b = lambda * b + s * s / (s * s);
            m = lambda * m + s * s;
            w = lambda * w + 1.0;
        }
        let learnt = state.learnt[0];
        assert_eq!((learnt.agreement, learnt.energy), (a, b));
        assert_eq!((learnt.squared_moves, learnt.moves), (m, w));
        let damping = (a + 0.5) / (b + 1.0);
        assert_eq!(learnt.damping, damping);
        assert!(damping > 0.97 && damping < 1.0, "{damping}");
        // A steady move is predicted at the learnt damping: 50 s + damping · s.
        assert_eq!(state.predict(51)[0], 50.0 * s + damping * s);
        // A jump of 100 steps: d̂ = s, d = 100 s.
        state.anchor(51, values(150.0 * s));
        let (a, b) = (lambda * a + 100.0, lambda * b + 1.0);
        let (m, w) = (lambda * m + (100.0 * s) * (100.0 * s), lambda * w + 1.0);
        let damping = ((a + 0.5) / (b + 1.0)).clamp(0.0, 1.0);
        assert_eq!(state.learnt[0].damping, damping);
        let limit = 2.0 * (m / w).sqrt();
        let asked = damping * 100.0 * s;
        assert!(limit < asked, "the jump is limited: {limit} < {asked}");
        assert_eq!(state.predict(52)[0], 150.0 * s + limit);
    }

    /// A Recalibration restarts the learning at its virtual anchor (i − 1) and a Refresh at
    /// its frame, which is a real anchor: the first prediction after a Refresh is learnt
    /// from, the first after a Recalibration's is not.
    #[test]
    fn a_restart_forgets_and_only_a_virtual_anchor_teaches_nothing() {
        let (mut state, s) = adaptive_state();
        for n in 0..20 {
            state.anchor(n, values(n as f64 * s));
        }
        assert!(state.learnt[0].moves > 0.0);
        state.restart(29, values(0.0), true);
        assert_eq!(state.learnt[0].moves, 0.0);
        assert_eq!(state.learnt[0].damping, 0.5);
        state.anchor(30, values(s));
        state.anchor(31, values(2.0 * s));
        assert_eq!(
            state.learnt[0].moves, 0.0,
            "nothing from the virtual anchor 29"
        );
        state.anchor(32, values(3.0 * s));
        assert_eq!(state.learnt[0].moves, 1.0);
        state.restart(40, values(0.0), false);
        assert_eq!(state.learnt[0].moves, 0.0);
        state.anchor(41, values(s));
        state.anchor(42, values(2.0 * s));
        assert_eq!(
            state.learnt[0].moves, 1.0,
            "the Refresh's frame is a real anchor"
        );
    }
}
