//! Which MediaPipe mesh landmarks each mapped Candide-3 vertex corresponds to.
//!
//! Candide numbering: R, Appendix A (`shared/docs/candide3-format.md` §7.3); MediaPipe:
//! the canonical 468-point topology. Both name sides as the subject's: Candide's left
//! (+x) is the image right, and so is MediaPipe's "left" (indices 249..467 mostly).
//! A target is the mean of its landmarks, because Candide places some vertices between
//! two mesh points (eyelid quarter points, brow edges).
//!
//! How the indices were chosen: from MediaPipe's contour lists (eyes, brows, lips, face
//! oval), placed along each contour at the relative position the Candide vertex has on
//! the same contour (e.g. Candide 97 lies halfway between the eye centre and the outer
//! corner, so it is the mean of the 3rd and 4th upper-lid points from the outer corner),
//! then checked on overlays of real frames (`encoder/examples/calibrate.rs --labels`).

/// Where a correspondence lies: outline vertices are less certain (the Candide outline
/// is the skull's silhouette, the mesh's oval is the visible face edge) and get less
/// weight.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Region {
    Eye,
    Brow,
    Nose,
    Mouth,
    /// Forehead and glabella on the midline.
    Midline,
    /// Jaw line, chin, temples and forehead border (on the mesh outline).
    Outline,
}

/// One mapped vertex.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    /// Candide-3 vertex index.
    pub vertex: u16,
    /// MediaPipe landmark indices whose mean is the target.
    pub landmarks: &'static [u16],
    pub region: Region,
    /// What the vertex is (R, Appendix A).
    pub what: &'static str,
}

const fn c(
    vertex: u16,
    landmarks: &'static [u16],
    region: Region,
    what: &'static str,
) -> Correspondence {
    Correspondence {
        vertex,
        landmarks,
        region,
        what,
    }
}

use Region::*;

/// The mapping table: 57 Candide vertices (in left/right pairs the subject's left first).
///
/// Left out on purpose, after measuring: the ear-face contact points 28/61 and 29/62
/// (would be face-oval points 323/93 and 356/127) and the middle hair-forehead border
/// 1/34 (oval 338/109). Candide-3's head is narrower at the ears and its forehead higher
/// than the face oval, and no shape unit widens the head: even a fit without priors left
/// them 12-29 % of the inter-ocular distance from those landmarks on the recorded
/// sequences, so they only pulled the rest of the mesh off the face.
pub const MAPPING: &[Correspondence] = &[
    // Eyes: corners, lid centres and the lid quarter points (the eyelid-edge vertices
    // that the eyes-closed unit moves), on MediaPipe's 16-point eye contours.
    c(20, &[263], Eye, "outer eye corner, left"),
    c(53, &[33], Eye, "outer eye corner, right"),
    c(23, &[362], Eye, "inner eye corner, left"),
    c(56, &[133], Eye, "inner eye corner, right"),
    c(21, &[386], Eye, "upper lid centre, left"),
    c(54, &[159], Eye, "upper lid centre, right"),
    c(22, &[374], Eye, "lower lid centre, left"),
    c(55, &[145], Eye, "lower lid centre, right"),
    c(97, &[387, 388], Eye, "upper lid, outer quarter, left"),
    c(98, &[160, 161], Eye, "upper lid, outer quarter, right"),
    c(105, &[385, 384], Eye, "upper lid, inner quarter, left"),
    c(106, &[158, 157], Eye, "upper lid, inner quarter, right"),
    c(99, &[373, 390], Eye, "lower lid, outer quarter, left"),
    c(100, &[144, 163], Eye, "lower lid, outer quarter, right"),
    c(107, &[380, 381], Eye, "lower lid, inner quarter, left"),
    c(108, &[153, 154], Eye, "lower lid, inner quarter, right"),
    // Brows: outer and inner corners on the lower edge's ends, the top on the upper
    // edge's middle, the lower contour between the lower edge's 2nd and 3rd points.
    c(15, &[276], Brow, "outer brow corner, left"),
    c(48, &[46], Brow, "outer brow corner, right"),
    c(16, &[334], Brow, "brow top, left"),
    c(49, &[105], Brow, "brow top, right"),
    c(18, &[283, 282], Brow, "lower brow contour, left"),
    c(51, &[53, 52], Brow, "lower brow contour, right"),
    c(17, &[285], Brow, "inner brow corner, left"),
    c(50, &[55], Brow, "inner brow corner, right"),
    // Nose.
    c(5, &[1], Nose, "nose tip"),
    c(6, &[2], Nose, "bottom middle edge of nose (subnasale)"),
    c(26, &[294], Nose, "nostril outer border, left"),
    c(59, &[64], Nose, "nostril outer border, right"),
    // Lips: outer contour 61 … 0 … 291 / 17, inner contour 78 … 13 … 308 / 14.
    c(31, &[291], Mouth, "outer lip corner, left"),
    c(64, &[61], Mouth, "outer lip corner, right"),
    c(7, &[0], Mouth, "mid outer upper lip"),
    c(8, &[17], Mouth, "mid outer lower lip"),
    c(
        33,
        &[267],
        Mouth,
        "top of outer upper lip (cupid's bow), left",
    ),
    c(
        66,
        &[37],
        Mouth,
        "top of outer upper lip (cupid's bow), right",
    ),
    c(79, &[269], Mouth, "outer upper-lip midpoint, left"),
    c(80, &[39], Mouth, "outer upper-lip midpoint, right"),
    c(85, &[405], Mouth, "outer lower-lip midpoint, left"),
    c(86, &[181], Mouth, "outer lower-lip midpoint, right"),
    c(87, &[13], Mouth, "mid inner upper lip"),
    c(40, &[14], Mouth, "mid inner lower lip"),
    c(81, &[311], Mouth, "inner upper-lip midpoint, left"),
    c(82, &[81], Mouth, "inner upper-lip midpoint, right"),
    c(83, &[402], Mouth, "inner lower-lip midpoint, left"),
    c(84, &[178], Mouth, "inner lower-lip midpoint, right"),
    c(88, &[308], Mouth, "inner lip corner, left"),
    c(89, &[78], Mouth, "inner lip corner, right"),
    // Midline above the eyes.
    c(3, &[8], Midline, "midpoint between eyebrows"),
    c(2, &[151], Midline, "middle of forehead"),
    // Outline: chin, jaw, cheeks' edge, temples, forehead border (the face oval).
    c(10, &[152], Outline, "bottom of chin"),
    c(32, &[400], Outline, "chin corner, left"),
    c(65, &[176], Outline, "chin corner, right"),
    c(30, &[397], Outline, "jaw-bone corner, left"),
    c(63, &[172], Outline, "jaw-bone corner, right"),
    c(14, &[284], Outline, "side of skull (temple), left"),
    c(47, &[54], Outline, "side of skull (temple), right"),
    c(13, &[332], Outline, "hair-forehead border, left"),
    c(46, &[103], Outline, "hair-forehead border, right"),
];

#[cfg(test)]
mod tests {
    use super::*;
    use candide::Model;
    use std::collections::HashSet;

    #[test]
    fn mapping_is_complete_unique_and_mirror_symmetric() {
        let model = Model::candide3();
        assert!(MAPPING.len() >= 30);
        let vertices: HashSet<u16> = MAPPING.iter().map(|c| c.vertex).collect();
        assert_eq!(vertices.len(), MAPPING.len(), "a vertex is mapped twice");
        for c in MAPPING {
            assert!(
                model.used_vertices[c.vertex as usize],
                "vertex {} unused",
                c.vertex
            );
            assert!(!c.landmarks.is_empty());
            assert!(c.landmarks.iter().all(|&l| l < 468));
            // Subject's left (x > 0) maps to MediaPipe's left and vice versa: every
            // off-midline vertex has its mirror partner in the table.
            let v = model.vertices[c.vertex as usize];
            if v.x.abs() > 1e-6 {
                let partner = MAPPING.iter().find(|o| {
                    let w = model.vertices[o.vertex as usize];
                    (w.x + v.x).abs() < 1e-6 && (w.y - v.y).abs() < 1e-6 && (w.z - v.z).abs() < 1e-6
                });
                assert!(
                    partner.is_some(),
                    "vertex {} has no mirrored partner",
                    c.vertex
                );
            }
        }
    }
}
