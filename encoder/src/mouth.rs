//! The colour of an open mouth's interior (SPEC §4.9): what the decoder fills the
//! opening with when the reference's own mouth is shut.
//!
//! The default colour (a dark cavity) suits a wide-open mouth, but most openings the
//! tracker draws are a parting of the lips or a row of teeth: on the shared sequences
//! the original pixels there average 56-101 grey levels against the default's 40, and
//! a flat 100 instead of 40 was worth +1.1 dB of face PSNR on akiyo and +0.55 dB on
//! deadline (and cost carphone 0.18 dB). So the encoder measures the colour the frames
//! show there, the mean of the original pixels the decoder fills, and sends it when it
//! has moved: a few bytes a call.

use candide::Frame;

/// Half-life of the running mean, seconds: the colour follows the call, not a frame.
const HALF_LIFE_SECONDS: f64 = 2.0;
/// Weight (pixels, decayed) the mean needs before it is sent at all: a few frames of
/// an open mouth.
const MIN_WEIGHT_PIXELS: f64 = 60.0;
/// The first colour goes once it differs from the default by this much (grey levels,
/// in any of Y, U, V); later ones once they differ from the one in force by
/// `CHANGE_LEVELS`, at most every `MIN_INTERVAL_SECONDS`: each costs about 70 bits.
const FIRST_CHANGE_LEVELS: f64 = 4.0;
const CHANGE_LEVELS: f64 = 8.0;
const MIN_INTERVAL_SECONDS: f64 = 3.0;

/// The running mean of the original pixels in the decoder's flat mouth fill, and the
/// colour in force at both ends.
#[derive(Debug, Clone)]
pub(crate) struct MouthColour {
    decay: f64,
    min_interval_slots: u64,
    sums: [f64; 3],
    weight: f64,
    in_force: [u8; 3],
    last_sent_slot: Option<u64>,
    pub(crate) updates: u64,
}

impl MouthColour {
    pub(crate) fn new(fps: f64, default: [u8; 3]) -> MouthColour {
        let fps = if fps.is_finite() && fps > 0.0 {
            fps
        } else {
            30.0
        };
        MouthColour {
            decay: 0.5f64.powf(1.0 / (HALF_LIFE_SECONDS * fps)),
            min_interval_slots: (MIN_INTERVAL_SECONDS * fps).round() as u64,
            sums: [0.0; 3],
            weight: 0.0,
            in_force: default,
            last_sent_slot: None,
            updates: 0,
        }
    }

    /// One frame: `pixels` are the luma indices the decoder fills flat (none when the
    /// mouth is shut), `frame` the original.
    pub(crate) fn observe(&mut self, frame: &Frame, pixels: &[usize]) {
        self.sums.iter_mut().for_each(|s| *s *= self.decay);
        self.weight *= self.decay;
        let width = frame.y.width;
        let chroma_width = frame.u.width;
        for &i in pixels {
            let (Some(&y), x, row) = (frame.y.data.get(i), i % width.max(1), i / width.max(1))
            else {
                continue;
            };
            let c = (row / 2) * chroma_width + x / 2;
            let (Some(&u), Some(&v)) = (frame.u.data.get(c), frame.v.data.get(c)) else {
                continue;
            };
            self.sums[0] += y as f64;
            self.sums[1] += u as f64;
            self.sums[2] += v as f64;
            self.weight += 1.0;
        }
    }

    /// The colour to send at frame slot `slot`, if it is due (it is then in force).
    pub(crate) fn due(&self, slot: u64) -> Option<[u8; 3]> {
        if self.weight < MIN_WEIGHT_PIXELS {
            return None;
        }
        let threshold = match self.last_sent_slot {
            None => FIRST_CHANGE_LEVELS,
            Some(last) if slot < last + self.min_interval_slots => return None,
            Some(_) => CHANGE_LEVELS,
        };
        let mean = self.sums.map(|s| s / self.weight);
        let moved = mean
            .iter()
            .zip(self.in_force)
            .any(|(m, c)| (m - c as f64).abs() >= threshold);
        moved.then(|| mean.map(|m| m.round().clamp(0.0, 255.0) as u8))
    }

    /// `colour` was sent at `slot`: both ends draw it from there on.
    pub(crate) fn sent(&mut self, slot: u64, colour: [u8; 3]) {
        self.in_force = colour;
        self.last_sent_slot = Some(slot);
        self.updates += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame_with(value: u8) -> Frame {
        Frame::filled(16, 16, value, 110, 150)
    }

    #[test]
    fn a_steady_colour_is_sent_once_and_a_new_one_after_the_interval() {
        let mut m = MouthColour::new(30.0, [40, 124, 140]);
        let pixels: Vec<usize> = (0..30).collect();
        assert_eq!(m.due(0), None, "nothing seen yet");
        m.observe(&frame_with(100), &pixels);
        assert_eq!(m.due(0), None, "too few pixels yet");
        m.observe(&frame_with(100), &pixels);
        m.observe(&frame_with(100), &pixels);
        assert_eq!(m.due(2), Some([100, 110, 150]));
        m.sent(2, [100, 110, 150]);
        for slot in 3..200 {
            m.observe(&frame_with(100), &pixels);
            assert_eq!(m.due(slot), None, "slot {slot}: the colour has not moved");
        }
        // A darker mouth: not before 3 s after the last colour, then once.
        let mut m2 = m.clone();
        m2.sent(200, [100, 110, 150]);
        let mut sent_at = None;
        for slot in 201..400 {
            m2.observe(&frame_with(60), &pixels);
            if let Some(c) = m2.due(slot) {
                sent_at = Some(slot);
                assert!(c[0] < 92, "{c:?}");
                break;
            }
        }
        assert!(sent_at.is_some_and(|s| s >= 290), "{sent_at:?}");
    }

    #[test]
    fn a_shut_mouth_keeps_the_default() {
        let mut m = MouthColour::new(30.0, [40, 124, 140]);
        for slot in 0..300 {
            m.observe(&frame_with(200), &[]);
            assert_eq!(m.due(slot), None);
        }
    }
}
