//! Uniform scalar quantisers with one rate knob (SPEC.md §5.1):
//!
//! ```text
//! step_k(q) = base_step_k · 2^(q/4),   q = 0 ..= MAX_Q
//! ```
//!
//! so four knob steps double every step size (≈ 6 dB of parameter SNR). The 2^(q/4)
//! factor comes from a table of literal constants instead of `powf`, so that encoder and
//! decoder compute bit-identical steps on every platform (closed-loop DPCM needs that).

/// The largest quantiser knob value (steps × 2^11.75 ≈ 3444 at the top).
pub const MAX_Q: u8 = 47;

/// Number of global-motion parameters leading every parameter vector (θh θv θr th tv tr).
pub const POSE_COUNT: usize = 6;

/// 2^(r/4) for r = 0..3: the binary64 values nearest to 1, 2^(1/4), √2, 2^(3/4).
#[allow(clippy::excessive_precision)]
const QUARTER_POWERS: [f64; 4] = [
    1.0,
    1.189_207_115_002_721_067,
    std::f64::consts::SQRT_2,
    1.681_792_830_507_429_086,
];

/// 2^(q/4), exact to the last bit on every platform.
pub fn knob_factor(q: u8) -> f64 {
    let q = q.min(MAX_Q);
    QUARTER_POWERS[(q % 4) as usize] * (1u64 << (q / 4)) as f64
}

/// `QuantTable::predictor_alpha8` for the adaptive predictor (SPEC.md §5.2, version 1.7):
/// each parameter's damping learnt from its own past predictions, on both ends.
pub const ADAPTIVE_PREDICTOR: u8 = 9;

/// Per-parameter base steps (the steps at q = 0) and the DPCM predictor (SPEC.md §5.2).
#[derive(Debug, Clone, PartialEq)]
pub struct QuantTable {
    /// One base step per parameter, in the parameter's units (rad, pel, AU value).
    pub base_steps: Vec<f32>,
    /// Predictor damping α in eighths: 0 = first-order (previous value), 8 = full linear
    /// extrapolation, 4 = half the last velocity; [`ADAPTIVE_PREDICTOR`] (the default,
    /// version 1.7) = per parameter, the damping that best predicted its past frames.
    pub predictor_alpha8: u8,
}

impl QuantTable {
    /// Defaults for a frame `width` pels wide and `au_count` animation units, chosen so that
    /// one step of each parameter moves the face's outline by about the same distance
    /// (≈ 0.03 pel at QCIF): a face ≈ 0.17·W wide turns 0.001 rad into ≈ 0.03 pel at its
    /// edge, depth tr moves it ≈ 4× less than th, tv, and an AU value of 1 moves its
    /// vertices by ≈ 8 pels.
    pub fn default_for(width: u32, au_count: usize) -> QuantTable {
        let pel = (width.max(1) as f32) / 176.0;
        let mut base_steps = vec![0.001, 0.001, 0.001, 0.03 * pel, 0.03 * pel, 0.12 * pel];
        base_steps.extend(std::iter::repeat_n(0.004f32, au_count));
        QuantTable {
            base_steps,
            predictor_alpha8: ADAPTIVE_PREDICTOR,
        }
    }

    pub fn parameter_count(&self) -> usize {
        self.base_steps.len()
    }

    /// step_k(q) in f64 (eq. of §5.1); `k` out of range gives step 1.
    pub fn step(&self, k: usize, q: u8) -> f64 {
        self.base_steps.get(k).copied().unwrap_or(1.0) as f64 * knob_factor(q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn knob_doubles_every_four() {
        for q in 0..=MAX_Q - 4 {
            assert_eq!(knob_factor(q + 4), 2.0 * knob_factor(q));
        }
        for q in 0..MAX_Q {
            let ratio = knob_factor(q + 1) / knob_factor(q);
            assert!((ratio - 2f64.powf(0.25)).abs() < 1e-12);
        }
        assert_eq!(knob_factor(200), knob_factor(MAX_Q));
    }
}
