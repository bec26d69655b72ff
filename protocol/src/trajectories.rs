//! Synthetic parameter trajectories for tests and rate measurements (not part of the
//! bitstream): 6 pose parameters (rad, rad, rad, pel, pel, pel) and `aus` AU values at a
//! given frame rate, deterministic from a seed.

use std::f64::consts::TAU;

/// The deterministic generator of the candide crate's synthetic sequences (SplitMix64).
pub use candide::synthetic::SplitMix64 as SplitMix;

/// Typical amplitude of each parameter (for scaling motion and noise): rad, pel, AU.
fn amplitude(k: usize) -> f64 {
    match k {
        0..=2 => 0.08,
        3 | 4 => 6.0,
        5 => 8.0,
        _ => 0.3,
    }
}

/// Tracker-like noise σ per parameter: 0.0015 rad, 0.06 pel (0.15 in depth), 0.008 AU.
fn noise(k: usize) -> f64 {
    match k {
        0..=2 => 0.0015,
        3 | 4 => 0.06,
        5 => 0.15,
        _ => 0.008,
    }
}

/// Smooth head motion: per parameter a sum of three sinusoids with periods of 1.5-8 s
/// and random phases, plus white tracker noise; AU values stay in 0..1.
pub fn smooth(frames: usize, fps: f64, aus: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = SplitMix::new(seed);
    let p = 6 + aus;
    let waves: Vec<[(f64, f64, f64); 3]> = (0..p)
        .map(|_| {
            [0, 1, 2].map(|_| {
                let period = 1.5 + 6.5 * rng.uniform();
                (TAU / period, TAU * rng.uniform(), 0.3 + 0.7 * rng.uniform())
            })
        })
        .collect();
    (0..frames)
        .map(|n| {
            let t = n as f64 / fps;
            (0..p)
                .map(|k| {
                    let s: f64 = waves[k]
                        .iter()
                        .map(|(w, ph, a)| a * (w * t + ph).sin())
                        .sum::<f64>()
                        / 2.0;
                    let mut v = amplitude(k) * s + noise(k) * rng.normal();
                    if k >= 6 {
                        v = (0.35 + v).clamp(0.0, 1.0);
                    }
                    v as f32
                })
                .collect()
        })
        .collect()
}

/// Jerky motion: sudden head turns and translations (steps with 2-frame ramps every
/// 0.4-1.5 s), blinks (eyes-closed AU to 1 for 4 frames), fast speech-like jaw and lip
/// movement at 3-5 Hz, and twice the smooth trajectory's noise.
pub fn jerky(frames: usize, fps: f64, aus: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = SplitMix::new(seed);
    let p = 6 + aus;
    let mut target = vec![0.0f64; p];
    let mut current = vec![0.0f64; p];
    let mut next_jump = vec![0usize; p];
    let mut out = Vec::with_capacity(frames);
    let mut blink_until = 0usize;
    for n in 0..frames {
        let t = n as f64 / fps;
        for k in 0..p {
            if n >= next_jump[k] {
                target[k] = amplitude(k) * (2.0 * rng.uniform() - 1.0) * 1.5;
                next_jump[k] = n + (fps * (0.4 + 1.1 * rng.uniform())) as usize;
            }
            // Two-frame ramps: most of a jump happens between two frames.
            current[k] += 0.6 * (target[k] - current[k]);
        }
        if n >= blink_until + (fps * 2.0) as usize && rng.uniform() < 0.1 {
            blink_until = n + 4;
        }
        let frame = (0..p)
            .map(|k| {
                let mut v = current[k] + 2.0 * noise(k) * rng.normal();
                if k >= 6 {
                    v = match k - 6 {
                        // Jaw drop and upper lip: speech at 3-5 Hz.
                        0 => {
                            0.3 + 0.3 * (TAU * 4.0 * t).sin() * (TAU * 0.3 * t).sin().abs()
                                + 0.5 * v
                        }
                        1 => 0.2 + 0.2 * (TAU * 3.1 * t + 1.0).sin() + 0.5 * v,
                        // Eyes closed: blinks.
                        3 if n < blink_until => 1.0,
                        _ => 0.35 + v,
                    };
                    v = v.clamp(0.0, 1.0);
                }
                v as f32
            })
            .collect();
        out.push(frame);
    }
    out
}
