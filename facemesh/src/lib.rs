//! Face detection and the 468-point face mesh (work in progress).
