//! A window of decoded frames (`decode --view`, `call --view`): each shown at its
//! presentation time ([`crate::playout`]), with the measured bit rate, frame rate and
//! latency in the title.

use crate::latency::LatencyMeter;
use crate::playout::Playout;
use crate::window::PreviewWindow;
use crate::{monotonic_now, LiveError};
use candide::{ChromaSiting, Frame};
use std::collections::VecDeque;
use std::time::Duration;

/// Frames waiting for their time: two seconds' worth, so that a file is not decoded
/// into memory ahead of the screen.
const MAX_WAITING_SECONDS: f64 = 2.0;

pub struct View {
    name: &'static str,
    window: Option<PreviewWindow>,
    playout: Playout,
    waiting: VecDeque<(u64, Frame, Duration, Duration)>,
    max_waiting: usize,
    siting: ChromaSiting,
    size: (usize, usize),
    pub latency: LatencyMeter,
    pub shown: u64,
    /// (arrival, bytes) of the last seconds of input, for the bit rate.
    arrivals: VecDeque<(Duration, usize)>,
    shown_times: VecDeque<Duration>,
    pub closed: bool,
}

impl View {
    /// `name`: the window's title before the figures ("facecodec decode").
    pub fn new(
        name: &'static str,
        width: usize,
        height: usize,
        fps: f64,
        siting: ChromaSiting,
    ) -> View {
        View {
            name,
            window: None,
            playout: Playout::new(fps),
            waiting: VecDeque::new(),
            max_waiting: (fps * MAX_WAITING_SECONDS).ceil().max(2.0) as usize,
            siting,
            size: (width, height),
            latency: LatencyMeter::default(),
            shown: 0,
            arrivals: VecDeque::new(),
            shown_times: VecDeque::new(),
            closed: false,
        }
    }

    /// Opens the window (once).
    pub fn open(&mut self) -> Result<(), LiveError> {
        if self.window.is_none() {
            self.window = Some(PreviewWindow::open(self.name, self.size.0, self.size.1)?);
        }
        Ok(())
    }

    pub fn has_room(&self) -> bool {
        self.waiting.len() < self.max_waiting
    }

    pub fn is_idle(&self) -> bool {
        self.waiting.is_empty()
    }

    pub fn bytes_arrived(&mut self, at: Duration, bytes: usize) {
        self.arrivals.push_back((at, bytes));
    }

    /// Frame `index` (its bytes arrived at `arrived`) joins the queue.
    pub fn add(&mut self, index: u64, frame: Frame, arrived: Duration) {
        let due = self.playout.schedule(index, arrived);
        self.waiting.push_back((index, frame, arrived, due));
    }

    /// How long until the next frame is due (None: nothing waits).
    pub fn next_due_in(&self) -> Option<Duration> {
        self.waiting
            .front()
            .map(|(_, _, _, due)| due.saturating_sub(monotonic_now()))
    }

    /// Shows the frames whose time has come (the latest of them, when several are
    /// late), handles the window's events; `on_shown(index, arrived, shown)` for each.
    pub fn tick(
        &mut self,
        mut on_shown: impl FnMut(u64, Duration, Duration),
    ) -> Result<(), LiveError> {
        self.open()?;
        let now = monotonic_now();
        let mut latest = None;
        while self
            .waiting
            .front()
            .is_some_and(|(_, _, _, due)| *due <= now)
        {
            latest = self.waiting.pop_front();
            if let Some((index, _, arrived, _)) = &latest {
                // A frame skipped over because a later one was also due counts as shown
                // late: its latency is measured all the same.
                self.latency.record(now.saturating_sub(*arrived));
                on_shown(*index, *arrived, now);
                self.shown += 1;
                self.shown_times.push_back(now);
            }
        }
        let title = latest
            .as_ref()
            .map(|(index, _, arrived, _)| self.title(*index, now.saturating_sub(*arrived), now));
        let Some(window) = self.window.as_mut() else {
            return Ok(());
        };
        match (latest, title) {
            (Some((_, frame, _, _)), Some(title)) => {
                window.show(&frame, self.siting)?;
                window.set_title(&title);
            }
            _ => window.pump(),
        }
        if !window.is_open() {
            self.closed = true;
        }
        Ok(())
    }

    fn title(&mut self, index: u64, latency: Duration, now: Duration) -> String {
        let span = Duration::from_secs(5);
        while self
            .arrivals
            .front()
            .is_some_and(|(t, _)| now.saturating_sub(*t) > span)
        {
            self.arrivals.pop_front();
        }
        while self
            .shown_times
            .front()
            .is_some_and(|t| now.saturating_sub(*t) > Duration::from_secs(1))
        {
            self.shown_times.pop_front();
        }
        let bits: usize = self.arrivals.iter().map(|(_, b)| b * 8).sum();
        format!(
            "{}: frame {index}, {:.0} bit/s, {} fps, latency {:.0} ms",
            self.name,
            bits as f64 / span.as_secs_f64(),
            self.shown_times.len(),
            latency.as_secs_f64() * 1000.0
        )
    }
}
