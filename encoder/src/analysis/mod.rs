//! Motion analysis (work in progress).
