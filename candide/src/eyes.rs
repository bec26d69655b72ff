//! Closing eyes as they are drawn (SPEC §4.10, stream version 1.5).
//!
//! Candide closes an eye by moving the upper lid's margin down onto the lower one
//! (AUV6). Drawn by planar texturing alone that shows no lid: the band between the
//! lid's crease and its margin is a strip of lashes one or two pixels high in the
//! reference, stretched over the whole eye, and the eyeball's triangles, which stay
//! where they are, win the depth test through it. A downcast or shut eye came out as
//! an open one (akiyo looks down at her script for 90 of her 150 frames: a third of her
//! face's squared error was the eyes). So two rules:
//! - a stretched band takes its texture from as much of the reference above the margin
//!   as it covers in the frame (its crease vertices' texture positions move up, away
//!   from the margin), so that it shows lid skin with the lashes at its lower edge;
//! - the eyeball's triangles are drawn [`EYEBALL_DEPTH_BIAS`] behind their depth, so
//!   that a lid passing over them covers them.

use crate::model::Model;
use crate::units::Auv;

/// How much taller in the frame than in the reference (the eye's width as the scale) a
/// lid's band must be before it reaches up: a head turned by 50° (the bound of SPEC
/// §5.5) makes an open eye's bands 1.56 times as tall as its narrower width says.
pub const LID_STRETCH_TOLERANCE: f32 = 1.6;

/// How far behind its depth an eyeball triangle is drawn (fraction of the depth; about
/// a tenth of the face's width at a typical distance, more than the 0.03 model units by
/// which the eyeball sits behind the lids, less than the nose stands out of the face).
pub const EYEBALL_DEPTH_BIAS: f32 = 0.01;

/// The eyes of a model, for drawing them closing.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ClosingLids {
    /// Per eye, the upper lid's (margin, crease) vertex pairs, left to right.
    eyes: Vec<Vec<(u16, u16)>>,
    /// Per face: it has an upper lid's margin vertex (its crease sources may move).
    margin_faces: Vec<bool>,
    /// Per face: it has an eyeball vertex (drawn behind its depth).
    eyeball_faces: Vec<bool>,
}

impl ClosingLids {
    /// The eyes of `model`: the margins are the vertices the eyes-closed unit moves down,
    /// each one's crease the neighbour above it that the unit does not move (the nearest
    /// in x), the eyeball the vertices of the units named "eyeball" (FAP 23-28). Nothing for a
    /// model without them.
    pub fn new(model: &Model) -> ClosingLids {
        let Some(unit) = model
            .auv_position(Auv::EyesClosed)
            .and_then(|k| model.animation_units.get(k))
        else {
            return ClosingLids::default();
        };
        let moved: Vec<u16> = unit.displacements.iter().map(|&(v, _)| v).collect();
        let mut left = Vec::new();
        let mut right = Vec::new();
        for &(margin, d) in &unit.displacements {
            let Some(m) = model.vertices.get(margin as usize) else {
                continue;
            };
            if d.y >= 0.0 {
                continue;
            }
            let crease = model
                .faces
                .iter()
                .filter(|f| f.contains(&margin))
                .flatten()
                .copied()
                .filter(|v| !moved.contains(v))
                .filter_map(|v| model.vertices.get(v as usize).map(|p| (v, *p)))
                .filter(|(_, p)| p.y > m.y)
                .min_by(|a, b| (a.1.x - m.x).abs().total_cmp(&(b.1.x - m.x).abs()));
            if let Some((c, _)) = crease {
                let side = if m.x < 0.0 { &mut left } else { &mut right };
                side.push((margin, c, m.x));
            }
        }
        let eyes: Vec<Vec<(u16, u16)>> = [left, right]
            .into_iter()
            .filter(|e| e.len() >= 2)
            .map(|mut e| {
                e.sort_by(|a, b| a.2.total_cmp(&b.2));
                e.into_iter().map(|(m, c, _)| (m, c)).collect()
            })
            .collect();
        let eyeball: Vec<u16> = model
            .animation_units
            .iter()
            .filter(|u| u.name.contains("eyeball"))
            .flat_map(|u| u.displacements.iter().map(|&(v, _)| v))
            .collect();
        let margins: Vec<u16> = eyes.iter().flatten().map(|&(m, _)| m).collect();
        ClosingLids {
            margin_faces: model
                .faces
                .iter()
                .map(|f| f.iter().any(|v| margins.contains(v)))
                .collect(),
            eyeball_faces: model
                .faces
                .iter()
                .map(|f| f.iter().any(|v| eyeball.contains(v)))
                .collect(),
            eyes,
        }
    }

    /// Whether face `face` (by list position) has an upper lid's margin vertex.
    #[inline]
    pub fn is_margin_face(&self, face: usize) -> bool {
        self.margin_faces.get(face).copied().unwrap_or(false)
    }

    /// Whether face `face` has an eyeball vertex: drawn at its depth × (1 +
    /// [`EYEBALL_DEPTH_BIAS`]).
    #[inline]
    pub fn is_eyeball_face(&self, face: usize) -> bool {
        self.eyeball_faces.get(face).copied().unwrap_or(false)
    }

    /// The texture positions of the creases above stretched lid bands, into `out` as
    /// (vertex, position), by SPEC §4.10: a band of height h in the reference and H in
    /// the frame (scaled by the eye's width, reference over frame) reaches up to a height
    /// of H − (τ − 1)·h once H > τ·h, τ = [`LID_STRETCH_TOLERANCE`], along the line from
    /// its margin to its crease. `source` and `target` are every vertex's position in
    /// the reference and in the frame (any units, each consistent).
    pub fn crease_sources(
        &self,
        source: &[[f32; 2]],
        target: &[[f32; 2]],
        out: &mut Vec<(u16, [f32; 2])>,
    ) {
        out.clear();
        // Not f32::hypot: the platform's libm need not round it the same everywhere, and
        // both ends of a stream must draw the same picture.
        let length = |a: [f32; 2], b: [f32; 2]| {
            let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
            (dx * dx + dy * dy).sqrt()
        };
        // The distance between two vertices in the reference and in the frame.
        let spans = |a: u16, b: u16| {
            let (a, b) = (a as usize, b as usize);
            Some((
                length(*source.get(a)?, *source.get(b)?),
                length(*target.get(a)?, *target.get(b)?),
            ))
        };
        for eye in &self.eyes {
            let (Some(&(first, _)), Some(&(last, _))) = (eye.first(), eye.last()) else {
                continue;
            };
            let Some((source_width, target_width)) = spans(first, last) else {
                continue;
            };
            // A degenerate or absurd eye keeps the plain texturing.
            if !(source_width > 0.5 && target_width > 0.5) {
                continue;
            }
            let scale = source_width / target_width;
            for &(margin, crease) in eye {
                let (Some((h, frame_span)), Some(&sm), Some(&sc)) = (
                    spans(margin, crease),
                    source.get(margin as usize),
                    source.get(crease as usize),
                ) else {
                    continue;
                };
                let frame_height = frame_span * scale;
                if !(h > 1e-3 && frame_height > LID_STRETCH_TOLERANCE * h) {
                    continue;
                }
                let k = (frame_height - (LID_STRETCH_TOLERANCE - 1.0) * h) / h;
                let moved = [sm[0] + (sc[0] - sm[0]) * k, sm[1] + (sc[1] - sm[1]) * k];
                if k.is_finite() && moved.iter().all(|v| v.is_finite()) {
                    out.push((crease, moved));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn candide_has_two_eyes_of_three_bands_and_an_eyeball_each() {
        let model = Model::candide3();
        let lids = ClosingLids::new(&model);
        assert_eq!(lids.eyes.len(), 2);
        for eye in &lids.eyes {
            assert_eq!(eye.len(), 3, "{eye:?}");
        }
        // Candide-3.1.6: margins 97 21 105 under creases 95 19 103, mirrored 98 54 106.
        let right: Vec<(u16, u16)> = lids.eyes[1].clone();
        assert_eq!(right, vec![(105, 103), (21, 19), (97, 95)]);
        let left: Vec<(u16, u16)> = lids.eyes[0].clone();
        assert_eq!(left, vec![(98, 96), (54, 52), (106, 104)]);
        let eyeball = lids.eyeball_faces.iter().filter(|&&e| e).count();
        assert!((20..=40).contains(&eyeball), "{eyeball} eyeball faces");
    }

    #[test]
    fn an_open_lid_keeps_its_texture_and_a_shut_one_reaches_up() {
        let model = Model::candide3();
        let lids = ClosingLids::new(&model);
        let source: Vec<[f32; 2]> = model
            .vertices
            .iter()
            .map(|v| [100.0 * v.x as f32, -100.0 * v.y as f32])
            .collect();
        let mut out = Vec::new();
        lids.crease_sources(&source, &source, &mut out);
        assert!(
            out.is_empty(),
            "the reference's own pose moves nothing: {out:?}"
        );
        // The margin 21 moved down by 6 px in a frame twice as large as the reference.
        let mut target: Vec<[f32; 2]> = source.iter().map(|p| [2.0 * p[0], 2.0 * p[1]]).collect();
        target[21][1] += 12.0;
        lids.crease_sources(&source, &target, &mut out);
        assert_eq!(out.len(), 1, "{out:?}");
        let (vertex, moved) = out[0];
        assert_eq!(vertex, 19);
        let (m, c) = (source[21], source[19]);
        let height = c[1] - m[1];
        // The band is 2.1 px high in the reference, 6 + 2.1 in the frame's reference scale:
        // it reaches up to 6 + 2.1 − 0.6 × 2.1.
        assert!((moved[0] - c[0]).abs() < 1e-4);
        let reach = height - 6.0 + (LID_STRETCH_TOLERANCE - 1.0) * height.abs();
        assert!(
            ((moved[1] - m[1]) - reach).abs() < 1e-3,
            "{moved:?} {m:?} {c:?}"
        );
        // A head turned 50° narrows the eye, not its bands: nothing moves.
        let narrow = 50f32.to_radians().cos();
        let turned: Vec<[f32; 2]> = source.iter().map(|p| [p[0] * narrow, p[1]]).collect();
        lids.crease_sources(&source, &turned, &mut out);
        assert!(out.is_empty(), "{out:?}");
    }
}
