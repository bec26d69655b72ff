//! Named landmarks and contours of MediaPipe's 468-point mesh (canonical numbering;
//! "right" = the subject's right = image left, as in MediaPipe).

use glam::{DVec2, DVec3};

/// Outer corner of the subject's right eye.
pub const RIGHT_EYE_OUTER: usize = 33;
/// Inner corner of the subject's right eye.
pub const RIGHT_EYE_INNER: usize = 133;
/// Inner corner of the subject's left eye.
pub const LEFT_EYE_INNER: usize = 362;
/// Outer corner of the subject's left eye.
pub const LEFT_EYE_OUTER: usize = 263;

/// The subject's right eye contour: upper lid outer → inner, then lower lid inner →
/// outer (MediaPipe's `FACEMESH_RIGHT_EYE`), 16 points.
pub const RIGHT_EYE: [u16; 16] = [
    33, 246, 161, 160, 159, 158, 157, 173, 133, 155, 154, 153, 145, 144, 163, 7,
];
/// The subject's left eye contour, same order (`FACEMESH_LEFT_EYE`), 16 points.
pub const LEFT_EYE: [u16; 16] = [
    263, 466, 388, 387, 386, 385, 384, 398, 362, 382, 381, 380, 374, 373, 390, 249,
];
/// Outer lip contour, right corner 61 over the upper lip to the left corner 291 and back
/// under the lower lip.
pub const LIPS_OUTER: [u16; 20] = [
    61, 185, 40, 39, 37, 0, 267, 269, 270, 409, 291, 375, 321, 405, 314, 17, 84, 181, 91, 146,
];
/// Inner lip contour, right inner corner 78 over the upper lip to 308 and back.
pub const LIPS_INNER: [u16; 20] = [
    78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308, 324, 318, 402, 317, 14, 87, 178, 88, 95,
];
/// The subject's right brow: upper edge outer → inner, then lower edge inner → outer.
pub const RIGHT_BROW: [u16; 10] = [70, 63, 105, 66, 107, 55, 65, 52, 53, 46];
/// The subject's left brow, same order.
pub const LEFT_BROW: [u16; 10] = [300, 293, 334, 296, 336, 285, 295, 282, 283, 276];

/// Mean of the listed landmarks' image positions (None if an index is out of range or
/// the list is empty).
pub fn mean_of(landmarks: &[DVec3], indices: &[u16]) -> Option<DVec2> {
    if indices.is_empty() {
        return None;
    }
    let mut sum = DVec2::ZERO;
    for &i in indices {
        sum += landmarks.get(i as usize)?.truncate();
    }
    Some(sum / indices.len() as f64)
}

/// Pupil centres (subject's right, subject's left), each the mean of its eye contour.
pub fn pupil_centres(landmarks: &[DVec3]) -> Option<(DVec2, DVec2)> {
    Some((
        mean_of(landmarks, &RIGHT_EYE)?,
        mean_of(landmarks, &LEFT_EYE)?,
    ))
}

/// Inter-ocular distance in frame pixels: the distance between the two pupil centres.
pub fn inter_ocular_distance(landmarks: &[DVec3]) -> Option<f64> {
    pupil_centres(landmarks).map(|(r, l)| (l - r).length())
}
