//! # facecodec-live: the edges of a live call
//!
//! Everything here touches a device, a clock, a thread or a window; the encoder and
//! decoder libraries stay sans-IO and are driven from here.
//!
//! - [`pixel`]: camera pixel formats (YUYV, UYVY, NV12, NV21, YU12, YV12, MJPEG) → 4:2:0
//!   at their chroma siting. Pure.
//! - [`modes`]: the modes a camera offers and the one chosen for a request (nearest size,
//!   then rate, then the cheapest format). Pure.
//! - [`camera`]: a V4L2 camera as a [`facecodec_video::FrameSource`] (the `v4l` crate):
//!   listing, negotiation, capture with the driver's timestamps, errors naming the device.
//! - [`pacing`]: any frame source delivered at its frame rate, as a camera would.
//! - [`queue`]: the bounded frame queue between threads that drops the oldest frame under
//!   overload (live) or waits (files).
//! - [`playout`]: when to show each decoded frame (bursts of a packet spread at the frame
//!   rate).
//! - [`latency`]: per-frame latency figures (mean, 95th percentile, max).
//! - [`window`]: a preview window (minifb: X11 and Wayland with no system packages).

pub mod camera;
mod error;
pub mod interrupt;
pub mod latency;
pub mod modes;
pub mod pacing;
pub mod pixel;
pub mod playout;
pub mod queue;
pub mod view;
pub mod window;

pub use error::LiveError;
pub use pixel::{PixelFormat, RawImage};

/// Now on CLOCK_MONOTONIC, the clock of V4L2 timestamps (and of `std::time::Instant` on
/// Linux): times taken by two processes on one machine compare.
pub fn monotonic_now() -> std::time::Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec it is given; CLOCK_MONOTONIC always exists.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    std::time::Duration::new(
        ts.tv_sec.max(0) as u64,
        ts.tv_nsec.clamp(0, 999_999_999) as u32,
    )
}

/// CPU time this process has used (user + system), for the live figures.
pub fn cpu_time() -> std::time::Duration {
    // SAFETY: getrusage writes the struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    let tv = |t: libc::timeval| {
        std::time::Duration::new(
            t.tv_sec.max(0) as u64,
            (t.tv_usec.clamp(0, 999_999) * 1000) as u32,
        )
    };
    tv(usage.ru_utime) + tv(usage.ru_stime)
}

/// Resident memory of this process now, bytes (from /proc/self/statm; None elsewhere).
pub fn resident_bytes() -> Option<u64> {
    let statm = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    // SAFETY: sysconf has no preconditions.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    Some(pages * page.max(4096) as u64)
}
