//! Automatic calibration (work in progress).
