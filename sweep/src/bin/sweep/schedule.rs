//! Which work a worker takes next. Points of a sequence already read come first; a new
//! sequence is read only when none is left, so a corpus of any length holds only a
//! few sequences in memory at once.

use facecodec_sweep::ffmpeg::Setting;
use facecodec_sweep::original::Original;
use facecodec_sweep::point::FacecodecOptions;
use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// One point of a sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Spec {
    Facecodec(FacecodecOptions),
    Compare(Setting),
}

pub enum Job {
    Load(usize),
    Point {
        sequence: usize,
        original: Arc<Original>,
        sheet_indices: Arc<Vec<u64>>,
        /// Its place among the sequence's points (for the CSV's order).
        order: usize,
        spec: Spec,
    },
}

/// A sequence read, and the points to run on it.
pub struct Points {
    pub original: Arc<Original>,
    pub sheet_indices: Arc<Vec<u64>>,
    pub specs: Vec<Spec>,
}

enum State {
    Waiting,
    Loading,
    Ready {
        original: Arc<Original>,
        sheet_indices: Arc<Vec<u64>>,
        pending: VecDeque<(usize, Spec)>,
    },
    Done,
}

pub struct Schedule {
    states: Mutex<Vec<State>>,
    changed: Condvar,
}

impl Schedule {
    pub fn new(sequences: usize) -> Schedule {
        Schedule {
            states: Mutex::new((0..sequences).map(|_| State::Waiting).collect()),
            changed: Condvar::new(),
        }
    }

    /// The next job, waiting while only loads are under way; None: nothing is left, or
    /// `stop()` says to stop.
    pub fn next(&self, stop: &dyn Fn() -> bool) -> Option<Job> {
        let mut states = self.states.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            if stop() {
                return None;
            }
            for (i, s) in states.iter_mut().enumerate() {
                if let State::Ready {
                    original,
                    sheet_indices,
                    pending,
                } = s
                {
                    if let Some((order, spec)) = pending.pop_front() {
                        let job = Job::Point {
                            sequence: i,
                            original: original.clone(),
                            sheet_indices: sheet_indices.clone(),
                            order,
                            spec,
                        };
                        if pending.is_empty() {
                            // The workers' handles keep it alive until its last point ends.
                            *s = State::Done;
                        }
                        return Some(job);
                    }
                }
            }
            if let Some(i) = states.iter().position(|s| matches!(s, State::Waiting)) {
                states[i] = State::Loading;
                return Some(Job::Load(i));
            }
            if !states.iter().any(|s| matches!(s, State::Loading)) {
                return None;
            }
            // A timeout, so that Ctrl-C is heard while another worker loads.
            states = self
                .changed
                .wait_timeout(states, Duration::from_millis(200))
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    /// A sequence was read: its points may start (None: it failed, it is done).
    pub fn loaded(&self, sequence: usize, loaded: Option<Points>) {
        let mut states = self.states.lock().unwrap_or_else(|p| p.into_inner());
        states[sequence] = match loaded {
            Some(Points {
                original,
                sheet_indices,
                specs,
            }) if !specs.is_empty() => State::Ready {
                original,
                sheet_indices,
                pending: specs.into_iter().enumerate().collect(),
            },
            _ => State::Done,
        };
        self.changed.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use facecodec_video::VideoFormat;

    fn at(bitrate_bps: f64) -> FacecodecOptions {
        FacecodecOptions {
            bitrate_bps,
            texture_share: None,
        }
    }

    fn original() -> Arc<Original> {
        Arc::new(Original {
            name: "a".into(),
            path: "a.y4m".into(),
            format: VideoFormat::new(8, 8, (30, 1)),
            frames: Vec::new(),
            faces: Vec::new(),
        })
    }

    #[test]
    fn points_of_a_read_sequence_come_before_reading_the_next() {
        let s = Schedule::new(2);
        let go = || false;
        assert!(matches!(s.next(&go), Some(Job::Load(0))));
        // Sequence 0 is being read: the other worker reads sequence 1 meanwhile.
        assert!(matches!(s.next(&go), Some(Job::Load(1))));
        s.loaded(
            0,
            Some(Points {
                original: original(),
                sheet_indices: Arc::new(vec![]),
                specs: vec![Spec::Facecodec(at(300.0)), Spec::Facecodec(at(1000.0))],
            }),
        );
        assert!(matches!(
            s.next(&go),
            Some(Job::Point {
                sequence: 0,
                order: 0,
                ..
            })
        ));
        assert!(matches!(
            s.next(&go),
            Some(Job::Point {
                sequence: 0,
                order: 1,
                ..
            })
        ));
        // A sequence that failed to load has no points; nothing is left after it.
        s.loaded(1, None);
        assert!(s.next(&go).is_none());
        assert!(Schedule::new(3).next(&|| true).is_none());
    }
}
