//! The face oval of the mesh and its filled mask: the project's official "face region".

use glam::{DVec2, DVec3};

/// The face oval (jaw line and forehead), in order around the face, MediaPipe numbering.
pub const FACE_OVAL: [u16; 36] = [
    10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 361, 288, 397, 365, 379, 378, 400, 377, 152,
    148, 176, 149, 150, 136, 172, 58, 132, 93, 234, 127, 162, 21, 54, 103, 67, 109,
];

/// The face-oval polygon in frame pixels (None if the landmarks lack an oval index).
pub fn face_oval_polygon(landmarks: &[DVec3]) -> Option<Vec<DVec2>> {
    FACE_OVAL
        .iter()
        .map(|&i| landmarks.get(i as usize).map(|p| p.truncate()))
        .collect()
}

/// The face region as a luma-sized mask (row-major, `width` x `height`): 255 for every
/// pixel whose centre lies inside the face-oval polygon, 0 elsewhere. Landmarks that do
/// not form a mesh (fewer than 468 points, non-finite) give an empty (all-zero) mask.
pub fn face_oval_mask(landmarks: &[DVec3], width: usize, height: usize) -> Vec<u8> {
    let mut mask = vec![0u8; width * height];
    let Some(polygon) = face_oval_polygon(landmarks) else {
        return mask;
    };
    if polygon.iter().any(|p| !p.is_finite()) {
        return mask;
    }
    fill_polygon(&polygon, width, height, &mut mask);
    mask
}

/// Even-odd scanline fill at pixel centres.
fn fill_polygon(polygon: &[DVec2], width: usize, height: usize, mask: &mut [u8]) {
    let mut crossings = Vec::new();
    for row in 0..height {
        let y = row as f64;
        crossings.clear();
        for k in 0..polygon.len() {
            let a = polygon[k];
            let b = polygon[(k + 1) % polygon.len()];
            // Half-open in y so that a vertex on the scanline counts once.
            if (a.y <= y) != (b.y <= y) {
                crossings.push(a.x + (y - a.y) * (b.x - a.x) / (b.y - a.y));
            }
        }
        crossings.sort_by(f64::total_cmp);
        for pair in crossings.chunks_exact(2) {
            // Columns whose centre x satisfies pair[0] <= x < pair[1].
            let start = pair[0].ceil().max(0.0);
            let end = pair[1].ceil().min(width as f64);
            if end > start {
                let line = &mut mask[row * width..(row + 1) * width];
                line[start as usize..end as usize].fill(255);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_oval_fills_exactly_its_pixel_centres() {
        // Put the 36 oval points on the border of the square [2.5, 7.5]².
        let mut lm = vec![DVec3::ZERO; 468];
        let n = FACE_OVAL.len();
        for (k, &i) in FACE_OVAL.iter().enumerate() {
            let t = k as f64 / n as f64 * 4.0;
            let (side, f) = (t.floor() as usize, t.fract());
            let p = match side {
                0 => DVec2::new(2.5 + 5.0 * f, 2.5),
                1 => DVec2::new(7.5, 2.5 + 5.0 * f),
                2 => DVec2::new(7.5 - 5.0 * f, 7.5),
                _ => DVec2::new(2.5, 7.5 - 5.0 * f),
            };
            lm[i as usize] = p.extend(0.0);
        }
        let mask = face_oval_mask(&lm, 10, 9);
        for y in 0..9 {
            for x in 0..10 {
                let inside = (3..=7).contains(&x) && (3..=7).contains(&y);
                assert_eq!(mask[y * 10 + x] == 255, inside, "pixel ({x}, {y})");
            }
        }
    }

    #[test]
    fn too_few_landmarks_give_an_empty_mask() {
        assert!(face_oval_mask(&[DVec3::ONE; 10], 4, 4)
            .iter()
            .all(|&m| m == 0));
    }
}
