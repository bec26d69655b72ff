//! The textured renderer: the paper's planar texturing.
//!
//! Each triangle maps affinely from its projection in the reference frame (the
//! texture) to its projection in the frame being synthesised; pixels are sampled
//! bilinearly from the reference, a z-buffer keeps the nearest surface, and triangles
//! are drawn two-sided (Candide's winding is not consistent). Everything outside the
//! face is the reference frame itself, so a rendered frame is the whole picture. Y is
//! drawn at full resolution and U/V at half resolution on the chroma grid, each with
//! its own z-buffer.
//!
//! The mouth is a slit in the mesh. When it opens, the renderer fills the opening
//! with a fan of triangles from the slit's centroid, slightly behind the lips so
//! that the lips win the depth test. If the reference frame's mouth is itself open
//! (its opening has at least 30 % of the target's area and 4 px²), the fan is
//! textured from the reference like any triangle; otherwise it is a flat dark
//! mouth-interior colour, which is what an open mouth mostly looks like at these sizes.

use crate::camera::ImagePoint;
use crate::error::{CandideError, Result};
use crate::eyes::{ClosingLids, EYEBALL_DEPTH_BIAS};
use crate::frame::truncate_coordinate;
use crate::frame::{ChromaSiting, Frame, Plane};
use crate::model::Model;
use crate::texels::{DepthSpan, QuadPlane, Texture};
use glam::DVec2;

/// Colour of an open mouth's interior when the reference has none to copy (Y, U, V),
/// until [`Renderer::set_mouth_interior`] sets another.
pub const MOUTH_INTERIOR_YUV: [u8; 3] = [40, 124, 140];

/// Depth bias of the mouth interior behind the slit (fraction of the depth).
const MOUTH_DEPTH_BIAS: f32 = 0.005;

/// A coverage mask over the luma grid: 255 where the face (or mouth fill) was drawn.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mask {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl Mask {
    pub fn new(width: usize, height: usize) -> Mask {
        Mask {
            width,
            height,
            data: vec![0; width * height],
        }
    }

    /// Number of covered pixels.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&m| m != 0).count()
    }
}

#[derive(Clone, Copy)]
struct Vertex {
    x: f32,
    y: f32,
    z: f32,
    sx: f32,
    sy: f32,
}

/// Reusable renderer for one frame size: holds the z-buffers between calls.
#[derive(Debug, Clone)]
pub struct Renderer {
    width: usize,
    height: usize,
    siting: ChromaSiting,
    faces: Vec<[u16; 3]>,
    mouth: Vec<u16>,
    /// How the eyes close (SPEC §4.10), and whether to draw them so (streams of 1.5 on).
    lids: ClosingLids,
    closing_lids: bool,
    /// Scratch of the lids' rule: every vertex in the reference and the frame, and the
    /// moved creases.
    lid_source: Vec<[f32; 2]>,
    lid_target: Vec<[f32; 2]>,
    creases: Vec<(u16, [f32; 2])>,
    outline: Vec<u16>,
    skirt: bool,
    sharp: bool,
    /// Only the luma inside this rectangle (x0, y0, x1, y1, inclusive) is wanted.
    luma_region: Option<[usize; 4]>,
    /// The flat colour of an open mouth the reference cannot texture (Y, U, V).
    mouth_interior: [u8; 3],
    depth_luma: Vec<f32>,
    depth_chroma: Vec<f32>,
}

/// A plane's look-up quads, and the second chroma plane's.
type Quads<'a> = (&'a QuadPlane, Option<&'a QuadPlane>);

#[derive(Clone, Copy)]
enum Fill<'a> {
    /// Bilinear look-ups; with the planes' quads where the reference was prepared
    /// ([`Texture`]).
    Texture(&'a Plane, Option<&'a Plane>, Option<Quads<'a>>),
    /// The same, Catmull-Rom sampled ([`Renderer::set_sharp`]).
    Cubic(&'a Plane, Option<&'a Plane>),
    Flat(u8, u8),
}

impl Renderer {
    pub fn new(model: &Model, width: usize, height: usize, siting: ChromaSiting) -> Renderer {
        let (cw, ch) = crate::frame::chroma_size(width, height);
        Renderer {
            width,
            height,
            siting,
            faces: model.faces.clone(),
            mouth: model.mouth_loop().map(<[u16]>::to_vec).unwrap_or_default(),
            lids: ClosingLids::new(model),
            closing_lids: true,
            lid_source: Vec::new(),
            lid_target: Vec::new(),
            creases: Vec::new(),
            outline: model.boundary_loops.first().cloned().unwrap_or_default(),
            skirt: true,
            sharp: false,
            luma_region: None,
            mouth_interior: MOUTH_INTERIOR_YUV,
            depth_luma: vec![f32::INFINITY; width * height],
            depth_chroma: vec![f32::INFINITY; cw * ch],
        }
    }

    /// Where the chroma samples of the frames it draws sit.
    pub fn siting(&self) -> ChromaSiting {
        self.siting
    }

    /// Whether to draw the skirt: two rings of triangles around the mesh outline, behind
    /// the face, that drag the surroundings (hair, ears, neck, the face edge Candide
    /// does not cover) along with the head and fade to the still reference. Without
    /// it, a moving head leaves its old outline in the picture. On by default.
    pub fn set_skirt(&mut self, on: bool) {
        self.skirt = on;
    }

    /// Whether to sample the texture by Catmull-Rom instead of bilinear: slower, for
    /// a picture that becomes a new reference (each generation resampled once more).
    pub fn set_sharp(&mut self, on: bool) {
        self.sharp = on;
    }

    /// Whether a closing upper lid shows lid skin over the eyeball (SPEC §4.10: streams
    /// of version 1.5 on); off, the plain planar texturing of earlier streams. On by
    /// default.
    pub fn set_closing_lids(&mut self, on: bool) {
        self.closing_lids = on;
    }

    /// Draws only what the luma inside `region` (x0, y0, x1, y1, pels, inclusive)
    /// needs: luma only (the chroma planes stay the reference's), and only the triangles
    /// that reach into the region, each clipped to it. Inside it the luma is exactly that
    /// of a whole render (a pixel is only ever drawn by triangles that cover it, each of
    /// them reaches into the region, and a clipped row steps its values from the same
    /// first pixel): for a look at the face's box at a fraction of the cost. A mask, if
    /// asked for, is then meaningful only inside the region too. None: whole frames
    /// again.
    pub fn set_luma_region(&mut self, region: Option<[usize; 4]>) {
        self.luma_region = region;
    }

    /// The colour (Y, U, V) of an open mouth's interior where the reference has no open
    /// mouth to texture it from (the stream's MouthInterior packets).
    pub fn set_mouth_interior(&mut self, colour: [u8; 3]) {
        self.mouth_interior = colour;
    }

    /// The luma pixels (indices y·width + x) that [`Renderer::render`] would fill with
    /// the flat mouth-interior colour for these vertices, before the depth test (the
    /// lips may cover a few of them); empty when the mouth is shut or the reference's
    /// own open mouth textures it.
    pub fn mouth_interior_pixels(
        &self,
        source: &[DVec2],
        target: &[ImagePoint],
        pixels: &mut Vec<usize>,
    ) {
        pixels.clear();
        let Some(vertices) = self.mouth_vertices(source, target) else {
            return;
        };
        let Some((fan, false)) = self.mouth_fan(&vertices) else {
            return;
        };
        let (w, h) = (self.width, self.height);
        for tri in &fan {
            let corners = tri.map(|v| (v.x, v.y));
            scan_spans(corners, w, h, |span| {
                let start = span.y * w;
                pixels.extend(start + span.first..=start + span.last);
            });
        }
        pixels.sort_unstable();
        pixels.dedup();
    }

    /// Every vertex as [`Renderer::render`] draws it, or None when the mouth's ring is
    /// not among them.
    fn mouth_vertices(&self, source: &[DVec2], target: &[ImagePoint]) -> Option<Vec<Vertex>> {
        let needed = self.mouth.iter().map(|&i| i as usize + 1).max()?;
        if source.len() < needed || target.len() < needed {
            return None;
        }
        Some(drawn_vertices(source, target))
    }

    /// Renders the face at `target` (projected vertices in this frame), textured from
    /// `reference` where the vertices were at `source`. `out` becomes the whole frame:
    /// the reference outside the face. `mask`, if given, receives the face coverage.
    pub fn render(
        &mut self,
        reference: &Frame,
        source: &[DVec2],
        target: &[ImagePoint],
        out: &mut Frame,
        mask: Option<&mut Mask>,
    ) -> Result<()> {
        self.render_from(reference, None, source, target, out, mask)
    }

    /// [`Self::render`] from a prepared reference: the same picture, faster (for a
    /// reference drawn from many times).
    pub fn render_texture(
        &mut self,
        texture: &Texture,
        source: &[DVec2],
        target: &[ImagePoint],
        out: &mut Frame,
        mask: Option<&mut Mask>,
    ) -> Result<()> {
        self.render_from(texture.frame(), Some(texture), source, target, out, mask)
    }

    fn render_from(
        &mut self,
        reference: &Frame,
        prepared: Option<&Texture>,
        source: &[DVec2],
        target: &[ImagePoint],
        out: &mut Frame,
        mut mask: Option<&mut Mask>,
    ) -> Result<()> {
        let (w, h) = (self.width, self.height);
        if reference.width() != w || reference.height() != h {
            return Err(CandideError::FrameSize(format!(
                "reference is {}x{}, renderer is {w}x{h}",
                reference.width(),
                reference.height()
            )));
        }
        if source.len() != target.len() {
            return Err(CandideError::Dimension {
                what: "target vertices",
                expected: source.len(),
                got: target.len(),
            });
        }
        let max_index = self
            .faces
            .iter()
            .flatten()
            .chain(self.mouth.iter())
            .copied()
            .max()
            .map_or(0, |m| m as usize + 1);
        if source.len() < max_index {
            return Err(CandideError::Dimension {
                what: "projected vertices",
                expected: max_index,
                got: source.len(),
            });
        }
        let vertices = drawn_vertices(source, target);
        let (skirt, ring_2_follows) = if self.skirt {
            self.skirt_triangles(&vertices)
        } else {
            (Vec::new(), false)
        };
        // Only where ring 2 follows the head can the reference's face show behind it:
        // everywhere else the picture starts from the reference itself.
        if !ring_2_follows {
            out.clone_from(reference);
        } else {
            let ring: Vec<(f32, f32)> = self
                .outline
                .iter()
                .filter_map(|&i| source.get(i as usize))
                .map(|p| (p.x as f32, p.y as f32))
                .collect();
            match prepared {
                Some(texture) => {
                    // The cleared planes depend on the outline's place and the chroma siting.
                    let (ox, oy) = self.siting.offset();
                    let key: Vec<f32> = ring
                        .iter()
                        .flat_map(|&(x, y)| [x, y])
                        .chain([ox, oy])
                        .collect();
                    let background = texture
                        .cleared_background(&key, || self.cleared_background(reference, &ring));
                    out.clone_from(&background);
                }
                // Drawn from a frame, not a prepared texture: nothing to keep it in.
                None => *out = self.cleared_background(reference, &ring),
            }
        }
        if let Some(m) = mask.as_deref_mut() {
            if m.width != w || m.height != h {
                *m = Mask::new(w, h);
            } else {
                m.data.fill(0);
            }
        }
        match self.luma_region {
            // Only the region's depths are read (every row is clipped to it).
            Some([x0, y0, x1, y1]) => {
                for row in self
                    .depth_luma
                    .chunks_exact_mut(w.max(1))
                    .take(y1.saturating_add(1))
                    .skip(y0)
                {
                    let end = x1.saturating_add(1).min(w);
                    if let Some(inside) = row.get_mut(x0.min(end)..end) {
                        inside.fill(f32::INFINITY);
                    }
                }
            }
            None => {
                self.depth_luma.fill(f32::INFINITY);
                self.depth_chroma.fill(f32::INFINITY);
            }
        }

        self.creases.clear();
        if self.closing_lids {
            self.lid_source.clear();
            self.lid_source
                .extend(vertices.iter().map(|v| [v.sx, v.sy]));
            self.lid_target.clear();
            self.lid_target.extend(vertices.iter().map(|v| [v.x, v.y]));
            self.lids
                .crease_sources(&self.lid_source, &self.lid_target, &mut self.creases);
        }
        let lids = self.closing_lids.then_some(&self.lids);
        let creases = &self.creases;
        let mouth = self.mouth_fan(&vertices);

        // Chroma grid coordinates: c = (luma − offset) / 2.
        let (ox, oy) = self.siting.offset();
        let to_chroma = |v: &Vertex| Vertex {
            x: (v.x - ox) * 0.5,
            y: (v.y - oy) * 0.5,
            z: v.z,
            sx: (v.sx - ox) * 0.5,
            sy: (v.sy - oy) * 0.5,
        };

        let (luma_fill, chroma_fill) = if self.sharp {
            (
                Fill::Cubic(&reference.y, None),
                Fill::Cubic(&reference.u, Some(&reference.v)),
            )
        } else {
            // The chroma pair shares its quads' indices: both planes of one size (as
            // `Plane::sample_pair` pairs them).
            let pair = prepared.and_then(|t| {
                let same = (t.u.width, t.u.height) == (t.v.width, t.v.height);
                same.then_some((&t.u, Some(&t.v)))
            });
            (
                Fill::Texture(&reference.y, None, prepared.map(|t| (&t.y, None))),
                Fill::Texture(&reference.u, Some(&reference.v), pair),
            )
        };
        let Frame {
            y: out_y,
            u: out_u,
            v: out_v,
        } = out;
        let region = self.luma_region;
        // Every triangle is drawn twice: Y at full resolution, U and V on the chroma grid.
        let mut draw = |tri: &[Vertex; 3], luma: Fill, chroma: Fill, mask: Option<&mut Mask>| {
            if let Some(clip) = region {
                let [x0, y0, x1, y1] = clip.map(|v| v as f32);
                let reaches = tri.iter().any(|v| v.x >= x0)
                    && tri.iter().any(|v| v.x <= x1)
                    && tri.iter().any(|v| v.y >= y0)
                    && tri.iter().any(|v| v.y <= y1);
                if reaches {
                    raster(
                        tri,
                        luma,
                        &mut self.depth_luma,
                        out_y,
                        None,
                        mask,
                        Some(clip),
                    );
                }
                return;
            }
            raster(tri, luma, &mut self.depth_luma, out_y, None, mask, None);
            let ctri = tri.map(|v| to_chroma(&v));
            raster(
                &ctri,
                chroma,
                &mut self.depth_chroma,
                out_u,
                Some(&mut *out_v),
                None,
                None,
            );
        };
        for (f, face) in self.faces.iter().enumerate() {
            let mut tri = face.map(|i| vertices[i as usize]);
            if let Some(lids) = lids {
                if lids.is_margin_face(f) {
                    for (v, i) in tri.iter_mut().zip(face) {
                        if let Some((_, [sx, sy])) = creases.iter().find(|c| c.0 == *i) {
                            (v.sx, v.sy) = (*sx, *sy);
                        }
                    }
                }
                if lids.is_eyeball_face(f) {
                    tri.iter_mut().for_each(|v| v.z *= 1.0 + EYEBALL_DEPTH_BIAS);
                }
            }
            draw(&tri, luma_fill, chroma_fill, mask.as_deref_mut());
        }
        for tri in &skirt {
            draw(tri, luma_fill, chroma_fill, None);
        }
        if let Some((fan, textured)) = mouth {
            let [my, mu, mv] = self.mouth_interior;
            let (lf, cf) = if textured {
                (luma_fill, chroma_fill)
            } else {
                (Fill::Flat(my, 0), Fill::Flat(mu, mv))
            };
            for tri in &fan {
                draw(tri, lf, cf, mask.as_deref_mut());
            }
        }
        Ok(())
    }

    /// `reference` with its face and hair (up to halfway from the skirt's ring 1 to its
    /// ring 2; `ring`: the outline's positions in it) filled in from the background
    /// around them: what a head that moved far from its reference pose uncovers, where
    /// the reference's own face must not show a second time.
    fn cleared_background(&self, reference: &Frame, ring: &[(f32, f32)]) -> Frame {
        let mut background = reference.clone();
        let n = self.outline.len();
        if n < 3 || ring.len() != n || ring.iter().any(|p| !(p.0.is_finite() && p.1.is_finite())) {
            return background;
        }
        let (cx, cy) = mean(ring.iter().copied());
        let reach = 1.0 + BACKGROUND_REACH;
        let polygon: Vec<(f32, f32)> = ring
            .iter()
            .map(|p| (cx + reach * (p.0 - cx), cy + reach * (p.1 - cy)))
            .collect();
        let (ox, oy) = self.siting.offset();
        let Frame { y, u, v } = &mut background;
        fill_polygon(y, &polygon, (0.0, 0.0, 1.0));
        fill_polygon(u, &polygon, (ox, oy, 0.5));
        fill_polygon(v, &polygon, (ox, oy, 0.5));
        background
    }

    /// The skirt's triangles: ring 1 at 20 % beyond the outline (about the mesh's
    /// centre in the reference) moves with the outline (the hairline, ears and jaw
    /// line go with the head: a still portrait moved by a similarity warp decodes at
    /// its frame 0's face PSNR, where following by 70 % lost 5 dB at CIF), ring 2 at 80 %
    /// stays still (see below for a head far from its reference pose); both sit behind
    /// the face so the face wins the depth test. Also whether ring 2 follows the head.
    fn skirt_triangles(&self, vertices: &[Vertex]) -> (Vec<[Vertex; 3]>, bool) {
        let n = self.outline.len();
        if n < 3 {
            return (Vec::new(), false);
        }
        let ring: Vec<Vertex> = self.outline.iter().map(|&i| vertices[i as usize]).collect();
        let (cx, cy) = mean(ring.iter().map(|v| (v.sx, v.sy)));
        let expand = |v: &Vertex, reach: f32, follow: f32, depth: f32| {
            let (sx, sy) = (v.sx + reach * (v.sx - cx), v.sy + reach * (v.sy - cy));
            Vertex {
                x: sx + follow * (v.x - v.sx),
                y: sy + follow * (v.y - v.sy),
                z: v.z * depth,
                sx,
                sy,
            }
        };
        let inner: Vec<Vertex> = ring
            .iter()
            .map(|v| expand(v, SKIRT_INNER, 1.0, 1.01))
            .collect();
        // Ring 2 stays still while the head moves less than SKIRT_SLACK of the band
        // between the rings; beyond, it follows the excess, so that the band is never
        // folded over (nor stretched past 1 + SKIRT_SLACK times its width). A ring 2
        // held still under a head far from its reference pose dragged the background
        // across the frame; where the following ring uncovers the reference's own face,
        // the picture starts from the background with it cleared (`render_from`).
        let mut follows = false;
        let outer: Vec<Vertex> = ring
            .iter()
            .map(|v| {
                // Square roots, not `hypot` (libm's, which may round otherwise elsewhere):
                // both ends must take the same branch and draw the same ring.
                let moved = ((v.x - v.sx) * (v.x - v.sx) + (v.y - v.sy) * (v.y - v.sy)).sqrt();
                let reach = ((v.sx - cx) * (v.sx - cx) + (v.sy - cy) * (v.sy - cy)).sqrt();
                let slack = SKIRT_SLACK * (SKIRT_OUTER - SKIRT_INNER) * reach;
                let follow = if moved > slack {
                    follows = true;
                    1.0 - slack / moved
                } else {
                    0.0
                };
                expand(v, SKIRT_OUTER, follow, 1.02)
            })
            .collect();
        let mut tris = Vec::with_capacity(4 * n);
        for k in 0..n {
            let m = (k + 1) % n;
            tris.push([ring[k], ring[m], inner[k]]);
            tris.push([ring[m], inner[m], inner[k]]);
            tris.push([inner[k], inner[m], outer[k]]);
            tris.push([inner[m], outer[m], outer[k]]);
        }
        (tris, follows)
    }

    /// The fan that fills the mouth slit, and whether to texture it from the reference.
    fn mouth_fan(&self, vertices: &[Vertex]) -> Option<(Vec<[Vertex; 3]>, bool)> {
        if self.mouth.len() < 3 {
            return None;
        }
        let ring: Vec<Vertex> = self.mouth.iter().map(|&i| vertices[i as usize]).collect();
        let n = ring.len() as f32;
        let mut centre = Vertex {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            sx: 0.0,
            sy: 0.0,
        };
        for v in &ring {
            centre.x += v.x / n;
            centre.y += v.y / n;
            centre.z += v.z / n;
            centre.sx += v.sx / n;
            centre.sy += v.sy / n;
        }
        let polygon_area = |px: &dyn Fn(&Vertex) -> (f32, f32)| {
            let mut a = 0.0;
            for k in 0..ring.len() {
                let (x0, y0) = px(&ring[k]);
                let (x1, y1) = px(&ring[(k + 1) % ring.len()]);
                a += x0 * y1 - x1 * y0;
            }
            (a * 0.5).abs()
        };
        let target_area = polygon_area(&|v| (v.x, v.y));
        if target_area < 0.25 {
            return None;
        }
        let source_area = polygon_area(&|v| (v.sx, v.sy));
        let textured = source_area >= 4.0 && source_area >= 0.3 * target_area;
        let behind = |mut v: Vertex| {
            v.z *= 1.0 + MOUTH_DEPTH_BIAS;
            v
        };
        centre = behind(centre);
        let fan = (0..ring.len())
            .map(|k| [behind(ring[k]), behind(ring[(k + 1) % ring.len()]), centre])
            .collect();
        Some((fan, textured))
    }
}

/// The vertices to draw: where each is in the frame (`target`) and in the texture.
fn drawn_vertices(source: &[DVec2], target: &[ImagePoint]) -> Vec<Vertex> {
    source
        .iter()
        .zip(target)
        .map(|(s, t)| Vertex {
            x: t.position.x as f32,
            y: t.position.y as f32,
            z: t.depth as f32,
            sx: s.x as f32,
            sy: s.y as f32,
        })
        .collect()
}

/// The skirt's rings, beyond the outline by these fractions of its reach from the
/// mesh's centre.
const SKIRT_INNER: f32 = 0.2;
const SKIRT_OUTER: f32 = 0.8;
/// How far (a fraction of the band between the rings) the head moves before ring 2
/// follows it. At most 1, or the band folds over before ring 2 moves.
const SKIRT_SLACK: f32 = 1.0;
/// The cleared background reaches halfway from ring 1 to ring 2: past the hair.
const BACKGROUND_REACH: f32 = (SKIRT_INNER + SKIRT_OUTER) / 2.0;

/// The mean of points, summed as each one's share (x / n) in order: the skirt's
/// centre and the cleared background's are the same to the bit.
fn mean(points: impl ExactSizeIterator<Item = (f32, f32)>) -> (f32, f32) {
    let n = points.len() as f32;
    points.fold((0.0, 0.0), |(x, y), p| (x + p.0 / n, y + p.1 / n))
}

/// Fills the inside of `polygon` (luma pels, mapped to this plane by (x − ox)·scale)
/// from the plane around it. The inside is the fan of triangles from the corners' mean:
/// the polygon itself where it is star-shaped about it (the outline is), more where not.
fn fill_polygon(plane: &mut Plane, polygon: &[(f32, f32)], (ox, oy, scale): (f32, f32, f32)) {
    let (w, h) = (plane.width, plane.height);
    let corners: Vec<(f32, f32)> = polygon
        .iter()
        .map(|&(x, y)| ((x - ox) * scale, (y - oy) * scale))
        .collect();
    let centre = mean(corners.iter().copied());
    let mut hole = vec![false; w * h];
    for (k, &a) in corners.iter().enumerate() {
        let b = corners[(k + 1) % corners.len()];
        scan_triangle([centre, a, b], w, h, |x, y, _, _| hole[y * w + x] = true);
    }
    fill_holes(plane, &hole);
}

/// Push-pull: each hole pixel takes the mean of the known pixels around it, coarser
/// and coarser until there are some (a smooth fill, in a few passes over the plane).
fn fill_holes(plane: &mut Plane, hole: &[bool]) {
    let (w, h) = (plane.width, plane.height);
    if w == 0 || h == 0 || !hole.contains(&true) {
        return;
    }
    if !hole.contains(&false) {
        // A face over the whole frame leaves nothing around it: mid-grey, not the face.
        plane.data.fill(128);
        return;
    }
    // Level 0: each pixel's value and weight (1 known, 0 a hole); each level above,
    // the weighted mean of its 2 × 2 children.
    let mut levels: Vec<(usize, usize, Vec<f32>, Vec<f32>)> = vec![(
        w,
        h,
        plane.data.iter().map(|&v| v as f32).collect(),
        hole.iter()
            .map(|&in_hole| if in_hole { 0.0 } else { 1.0 })
            .collect(),
    )];
    while let Some((lw, lh, values, weights)) = levels.last() {
        if weights.iter().all(|&wt| wt > 0.0) || (*lw == 1 && *lh == 1) {
            break;
        }
        let (pw, ph) = (lw.div_ceil(2), lh.div_ceil(2));
        let mut pv = vec![0.0f32; pw * ph];
        let mut pwt = vec![0.0f32; pw * ph];
        for y in 0..*lh {
            for x in 0..*lw {
                let (i, p) = (y * lw + x, (y / 2) * pw + x / 2);
                pv[p] += weights[i] * values[i];
                pwt[p] += weights[i];
            }
        }
        for (v, &wt) in pv.iter_mut().zip(&pwt) {
            if wt > 0.0 {
                *v /= wt;
            }
        }
        levels.push((pw, ph, pv, pwt));
    }
    // Down again: a pixel without weight takes its parent level's value there,
    // interpolated bilinearly (a parent covers 2 × 2 pixels: no blocks).
    for l in (0..levels.len() - 1).rev() {
        let (upper, lower) = levels.split_at_mut(l + 1);
        let (lw, lh, values, weights) = &mut upper[l];
        let (pw, ph, parent, _) = &lower[0];
        let (pw, ph) = (*pw, *ph);
        let at = |x: usize, y: usize| parent[y.min(ph - 1) * pw + x.min(pw - 1)];
        for y in 0..*lh {
            let py = ((y as f32 + 0.5) * 0.5 - 0.5).clamp(0.0, (ph - 1) as f32);
            // py ≥ 0: truncation is the floor (no libm call).
            let (y0, fy) = (py as usize, py - (py as usize) as f32);
            for x in 0..*lw {
                let i = y * *lw + x;
                if weights[i] > 0.0 {
                    continue;
                }
                let px = ((x as f32 + 0.5) * 0.5 - 0.5).clamp(0.0, (pw - 1) as f32);
                let (x0, fx) = (px as usize, px - (px as usize) as f32);
                let top = at(x0, y0) + (at(x0 + 1, y0) - at(x0, y0)) * fx;
                let bottom = at(x0, y0 + 1) + (at(x0 + 1, y0 + 1) - at(x0, y0 + 1)) * fx;
                values[i] = top + (bottom - top) * fy;
                weights[i] = 1.0;
            }
        }
    }
    let values = &levels[0].2;
    for ((out, &v), &in_hole) in plane.data.iter_mut().zip(values).zip(hole) {
        if in_hole {
            *out = (v + 0.5) as u8;
        }
    }
}

/// One row of a triangle's pixels: `y`, the columns `first..=last`, and the
/// barycentric weights β = `beta_x`·x + `beta_row`, γ = `gamma_x`·x + `gamma_row`.
#[derive(Debug, Clone, Copy)]
pub struct Span {
    pub y: usize,
    pub first: usize,
    pub last: usize,
    pub beta_x: f32,
    pub beta_row: f32,
    pub gamma_x: f32,
    pub gamma_row: f32,
}

impl Span {
    /// β and γ at column `x`.
    #[inline(always)]
    pub fn weights(&self, x: usize) -> (f32, f32) {
        let xf = x as f32;
        (
            self.beta_x * xf + self.beta_row,
            self.gamma_x * xf + self.gamma_row,
        )
    }
}

/// Visits every pixel centre inside a triangle given by its three (x, y) corners:
/// `visit(x, y, β, γ)` with β, γ the barycentric weights of the second and third
/// corner. A pixel is inside when all three weights are ≥ 0 (either winding).
#[inline(always)]
pub fn scan_triangle(
    corners: [(f32, f32); 3],
    width: usize,
    height: usize,
    mut visit: impl FnMut(usize, usize, f32, f32),
) {
    scan_spans(corners, width, height, |span| {
        for x in span.first..=span.last {
            let (beta, gamma) = span.weights(x);
            visit(x, span.y, beta, gamma);
        }
    });
}

/// The rows of [`scan_triangle`], one call per row with pixels.
/// Negated comparisons on purpose: NaN coordinates (a vertex at the camera) must fail
/// every test and skip the triangle.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
#[inline(always)]
pub fn scan_spans(
    corners: [(f32, f32); 3],
    width: usize,
    height: usize,
    mut visit: impl FnMut(Span),
) {
    let [a, b, c] = corners;
    let area = (b.0 - a.0) * (c.1 - a.1) - (c.0 - a.0) * (b.1 - a.1);
    if area.abs() < 1e-6 || !area.is_finite() || width == 0 || height == 0 {
        return;
    }
    let min_x = ceil_fast(a.0.min(b.0).min(c.0)).max(0.0);
    let max_x = floor_fast(a.0.max(b.0).max(c.0)).min(width as f32 - 1.0);
    let min_y = ceil_fast(a.1.min(b.1).min(c.1)).max(0.0);
    let max_y = floor_fast(a.1.max(b.1).max(c.1)).min(height as f32 - 1.0);
    if !(min_x <= max_x && min_y <= max_y) {
        return;
    }
    let inv = 1.0 / area;
    // β = βx·x + βy·y + β0 (weight of b), γ likewise (weight of c).
    let bx = (c.1 - a.1) * inv;
    let by = -(c.0 - a.0) * inv;
    let b0 = -(bx * a.0 + by * a.1);
    let cx = -(b.1 - a.1) * inv;
    let cy = (b.0 - a.0) * inv;
    let c0 = -(cx * a.0 + cy * a.1);
    // The three weights' column slopes: β, γ and 1 − β − γ.
    let edges = [bx, cx, -bx - cx].map(EdgeBound::new);
    let (first_row, last_row) = (truncate_coordinate(min_y), truncate_coordinate(max_y));
    // Four rows' bounds at a time: the set-up of a row (three divisions, their floors and
    // ceilings) cost about as much as its pixels at QCIF.
    let mut y = first_row;
    while y <= last_row {
        let yf = [0, 1, 2, 3].map(|j| (y + j) as f32);
        let rows = FourRows::new(yf, (by, b0), (cy, c0));
        let (lo, hi) = rows.bounds(&edges, min_x, max_x);
        for j in 0..4 {
            let row = y + j;
            if row > last_row {
                break;
            }
            if !(lo[j] <= hi[j]) {
                continue;
            }
            visit(Span {
                y: row,
                first: truncate_coordinate(lo[j]),
                last: truncate_coordinate(hi[j]),
                beta_x: bx,
                beta_row: rows.beta[j],
                gamma_x: cx,
                gamma_row: rows.gamma[j],
            });
        }
        y += 4;
    }
}

/// Below this slope an edge is parallel to the rows: a row is wholly on one side.
const FLAT_EDGE: f32 = 1e-12;
/// Pixel centres this close outside an edge still count as inside (shared edges leave
/// no gaps).
const EDGE_EPS: f32 = 1e-5;

/// Where one barycentric weight k(x) = kx·x + k0 of a row is ≥ 0: one bound on the
/// row's columns, by the sign of kx (a NaN slope bounds from above, as `kx > 0` is
/// false for it).
#[derive(Debug, Clone, Copy)]
enum EdgeBound {
    /// |kx| below [`FLAT_EDGE`]: the row is inside unless k0 < −ε.
    Flat,
    /// kx > 0: x ≥ −k0/kx.
    Lower(f32),
    /// Otherwise: x ≤ −k0/kx.
    Upper(f32),
}

impl EdgeBound {
    fn new(kx: f32) -> EdgeBound {
        if kx.abs() < FLAT_EDGE {
            EdgeBound::Flat
        } else if kx > 0.0 {
            EdgeBound::Lower(kx)
        } else {
            EdgeBound::Upper(kx)
        }
    }
}

/// Four consecutive rows of a triangle: β and γ at column 0, and (through
/// [`Self::bounds`]) the columns where all three weights are ≥ 0.
#[derive(Debug)]
struct FourRows {
    beta: [f32; 4],
    gamma: [f32; 4],
}

impl FourRows {
    #[inline(always)]
    fn new(yf: [f32; 4], (by, b0): (f32, f32), (cy, c0): (f32, f32)) -> FourRows {
        FourRows {
            beta: yf.map(|y| by * y + b0),
            gamma: yf.map(|y| cy * y + c0),
        }
    }

    /// Each row's first and last column (as floats; empty where first > last or either
    /// is NaN), within `min_x..=max_x`.
    #[inline(always)]
    fn bounds(&self, edges: &[EdgeBound; 3], min_x: f32, max_x: f32) -> ([f32; 4], [f32; 4]) {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: SSE2 is part of the x86-64 baseline: every x86-64 processor has it.
            unsafe { four_rows::bounds(self, edges, min_x, max_x) }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            self.bounds_one_by_one(edges, min_x, max_x)
        }
    }

    /// [`Self::bounds`] a row at a time: what the four lanes compute.
    #[cfg_attr(target_arch = "x86_64", allow(dead_code))]
    #[inline(always)]
    fn bounds_one_by_one(
        &self,
        edges: &[EdgeBound; 3],
        min_x: f32,
        max_x: f32,
    ) -> ([f32; 4], [f32; 4]) {
        let (mut lo, mut hi) = ([min_x; 4], [max_x; 4]);
        for j in 0..4 {
            let (beta, gamma) = (self.beta[j], self.gamma[j]);
            for (edge, k0) in edges.iter().zip([beta, gamma, 1.0 - beta - gamma]) {
                match *edge {
                    EdgeBound::Flat => {
                        if k0 < -EDGE_EPS {
                            lo[j] = f32::INFINITY;
                        }
                    }
                    EdgeBound::Lower(kx) => lo[j] = lo[j].max(ceil_fast(-k0 / kx - EDGE_EPS)),
                    EdgeBound::Upper(kx) => hi[j] = hi[j].min(floor_fast(-k0 / kx + EDGE_EPS)),
                }
            }
        }
        (lo, hi)
    }
}

/// [`FourRows::bounds`] in SSE2 lanes, operation for operation the scalar path's (no
/// fused multiply-add), with `as i32`'s saturation emulated: the same bounds bit for bit.
#[cfg(target_arch = "x86_64")]
mod four_rows {
    use super::{EdgeBound, FourRows, EDGE_EPS};
    use core::arch::x86_64::*;

    /// `(v as i32) as f32` of each lane, the cast's saturation included: NaN gives 0,
    /// and 2³¹ and over give 2³¹ (cvttps2dq gives i32::MIN for both, fixed here; at
    /// −2³¹ and below, i32::MIN is the cast's value too).
    #[target_feature(enable = "sse2")]
    #[inline]
    fn truncated(v: __m128) -> __m128 {
        let limit = _mm_set1_ps(2_147_483_648.0);
        let t = _mm_cvtepi32_ps(_mm_cvttps_epi32(v));
        let big = _mm_cmpge_ps(v, limit);
        let t = _mm_or_ps(_mm_andnot_ps(big, t), _mm_and_ps(big, limit));
        _mm_andnot_ps(_mm_cmpunord_ps(v, v), t)
    }

    /// `ceil_fast` of each lane.
    #[target_feature(enable = "sse2")]
    #[inline]
    fn ceil(v: __m128) -> __m128 {
        let t = truncated(v);
        _mm_add_ps(t, _mm_and_ps(_mm_cmplt_ps(t, v), _mm_set1_ps(1.0)))
    }

    /// `floor_fast` of each lane.
    #[target_feature(enable = "sse2")]
    #[inline]
    fn floor(v: __m128) -> __m128 {
        let t = truncated(v);
        _mm_sub_ps(t, _mm_and_ps(_mm_cmpgt_ps(t, v), _mm_set1_ps(1.0)))
    }

    #[target_feature(enable = "sse2")]
    #[inline]
    fn store(v: __m128) -> [f32; 4] {
        let mut out = [0.0f32; 4];
        // SAFETY: `out` holds four f32, what an unaligned store writes.
        unsafe { _mm_storeu_ps(out.as_mut_ptr(), v) };
        out
    }

    /// Neither bound is ever NaN (a NaN quotient truncates to 0), nor −0, so `maxps` and
    /// `minps` are `f32::max` and `f32::min` here.
    ///
    /// Not a `target_feature` function, so that it can be `#[inline(always)]` into the
    /// row loop of every caller (out of line, called once every four rows, it was 5-8 %
    /// of a decode); unsafe only for its SSE2 calls.
    ///
    /// # Safety
    /// The processor has SSE2 (every x86-64 one does).
    #[inline(always)]
    pub(super) unsafe fn bounds(
        rows: &FourRows,
        edges: &[EdgeBound; 3],
        min_x: f32,
        max_x: f32,
    ) -> ([f32; 4], [f32; 4]) {
        let load = |v: [f32; 4]| _mm_set_ps(v[3], v[2], v[1], v[0]);
        let (beta, gamma) = (load(rows.beta), load(rows.gamma));
        let third = _mm_sub_ps(_mm_sub_ps(_mm_set1_ps(1.0), beta), gamma);
        let (mut lo, mut hi) = (_mm_set1_ps(min_x), _mm_set1_ps(max_x));
        let eps = _mm_set1_ps(EDGE_EPS);
        let sign = _mm_set1_ps(-0.0);
        for (edge, k0) in edges.iter().zip([beta, gamma, third]) {
            match *edge {
                EdgeBound::Flat => {
                    let outside = _mm_cmplt_ps(k0, _mm_set1_ps(-EDGE_EPS));
                    lo = _mm_or_ps(
                        _mm_andnot_ps(outside, lo),
                        _mm_and_ps(outside, _mm_set1_ps(f32::INFINITY)),
                    );
                }
                EdgeBound::Lower(kx) => {
                    let x = _mm_div_ps(_mm_xor_ps(k0, sign), _mm_set1_ps(kx));
                    lo = _mm_max_ps(lo, ceil(_mm_sub_ps(x, eps)));
                }
                EdgeBound::Upper(kx) => {
                    let x = _mm_div_ps(_mm_xor_ps(k0, sign), _mm_set1_ps(kx));
                    hi = _mm_min_ps(hi, floor(_mm_add_ps(x, eps)));
                }
            }
        }
        (store(lo), store(hi))
    }
}

/// Which triangle is visible at each pixel centre (z-buffered), with its barycentric
/// weights: what analysis needs to sample a face region in a texture.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Coverage {
    pub width: usize,
    pub height: usize,
    /// Triangle index per pixel, `u32::MAX` where no triangle is visible.
    pub triangle: Vec<u32>,
    /// Barycentric weights of the triangle's second and third corner; meaningful only
    /// where `triangle` is not `u32::MAX` (elsewhere left from an earlier use).
    pub beta: Vec<f32>,
    pub gamma: Vec<f32>,
    /// Depth of the visible surface, `f32::INFINITY` where none.
    pub depth: Vec<f32>,
}

/// Rasterises `faces` at `points` with a z-buffer (nearest wins, two-sided).
pub fn coverage(
    points: &[ImagePoint],
    faces: &[[u16; 3]],
    width: usize,
    height: usize,
) -> Coverage {
    let mut out = Coverage::default();
    coverage_into(points, faces, width, height, &mut out);
    out
}

/// [`coverage`] into reused buffers (analysis calls it once per Gauss-Newton step).
/// Always inlined: analysis compiles it into one loop nest with its look-ups.
#[inline(always)]
pub fn coverage_into(
    points: &[ImagePoint],
    faces: &[[u16; 3]],
    width: usize,
    height: usize,
    out: &mut Coverage,
) {
    let n = width * height;
    out.width = width;
    out.height = height;
    // β and γ are read only where a triangle is: their old values need no clearing.
    out.beta.resize(n, 0.0);
    out.gamma.resize(n, 0.0);
    out.depth.clear();
    out.depth.resize(n, f32::INFINITY);
    out.triangle.clear();
    out.triangle.resize(n, u32::MAX);
    for (t, face) in faces.iter().enumerate() {
        let [Some(a), Some(b), Some(c)] = face.map(|i| points.get(i as usize)) else {
            continue;
        };
        let xy = [a, b, c].map(|p| (p.position.x as f32, p.position.y as f32));
        let z = [a, b, c].map(|p| p.depth as f32);
        scan_triangle(xy, width, height, |x, y, beta, gamma| {
            let zz = z[0] + beta * (z[1] - z[0]) + gamma * (z[2] - z[0]);
            let i = y * width + x;
            if zz < out.depth[i] {
                out.depth[i] = zz;
                out.triangle[i] = t as u32;
                out.beta[i] = beta;
                out.gamma[i] = gamma;
            }
        });
    }
}

/// `x.floor()` without the libm call that the baseline x86-64 target makes of it (no
/// SSE4.1): 4 % of the analysis time. Exact up to ±2³¹; beyond it saturates, which the
/// clamps to the image that follow absorb.
#[inline]
fn floor_fast(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// `x.ceil()`, as [`floor_fast`].
#[inline]
fn ceil_fast(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t < x {
        t + 1.0
    } else {
        t
    }
}

/// A triangle's depth and texture coordinates, affine in the frame position, and the
/// rectangle its rows are clipped to.
struct TriangleRows {
    a: Vertex,
    /// Differences from corner a to b and c: depth, texture x, texture y.
    dz: (f32, f32),
    du: (f32, f32),
    dv: (f32, f32),
    width: usize,
    clip: Option<[usize; 4]>,
}

impl TriangleRows {
    /// The buffer range of a span's pixels (clipped) and their depth and texture
    /// coordinates, or None where the clip leaves none.
    #[inline(always)]
    fn row(&self, span: &Span) -> Option<(std::ops::Range<usize>, DepthSpan)> {
        let (first, last) = match self.clip {
            Some([_, y0, _, y1]) if span.y < y0 || span.y > y1 => return None,
            Some([x0, _, x1, _]) => (span.first.max(x0), span.last.min(x1)),
            None => (span.first, span.last),
        };
        if first > last {
            return None;
        }
        let start = span.y * self.width;
        // z, u and v are affine in x along the row: their value at the span's first
        // pixel and their step per pixel.
        let (beta, gamma) = span.weights(span.first);
        let affine = |at_a: f32, (db, dc): (f32, f32)| {
            (
                at_a + beta * db + gamma * dc,
                span.beta_x * db + span.gamma_x * dc,
            )
        };
        let a = self.a;
        Some((
            start + first..start + last + 1,
            DepthSpan {
                start: first - span.first,
                z: affine(a.z, self.dz),
                u: affine(a.sx, self.du),
                v: affine(a.sy, self.dv),
            },
        ))
    }
}

/// [`raster`] from a prepared reference's quads (`planes`: the plane's, and the second
/// chroma plane's beside `out2`). It carries the SSE2 functions' target feature so that
/// the four-lane span loop inlines into its row loop: called once a row, it cost about
/// as much as the row's pixels.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
fn raster_quads(
    corners: [(f32, f32); 3],
    (w, h): (usize, usize),
    rows: &TriangleRows,
    depth: &mut [f32],
    out: &mut [u8],
    mut out2: Option<&mut [u8]>,
    mut mask: Option<&mut [u8]>,
    (quads, quads2): Quads,
    clamped: bool,
) {
    scan_spans(corners, w, h, |span| {
        let Some((range, depth_span)) = rows.row(&span) else {
            return;
        };
        let (Some(depth_row), Some(out_row)) =
            (depth.get_mut(range.clone()), out.get_mut(range.clone()))
        else {
            return;
        };
        let mask_row = mask.as_deref_mut().and_then(|m| m.get_mut(range.clone()));
        let second = match (quads2, out2.as_deref_mut()) {
            (Some(q2), Some(o2)) => o2.get_mut(range.clone()).map(|o2| (q2, o2)),
            _ => None,
        };
        depth_span.draw(depth_row, mask_row, quads, clamped, out_row, second);
    });
}

/// Rasterises one triangle into `plane` (and `plane2` for the second chroma plane).
/// A row at a time, on slices of the row, with depth and texture coordinates stepped as
/// affine functions of the column: the per-pixel work is the depth test and the
/// look-ups (the decoder's cost). Where the triangle's texture corners are all inside
/// the texture, the look-ups skip the border clamps.
#[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN depth must fail the depth test
fn raster(
    tri: &[Vertex; 3],
    fill: Fill,
    depth: &mut [f32],
    plane: &mut Plane,
    mut plane2: Option<&mut Plane>,
    mut mask: Option<&mut Mask>,
    clip: Option<[usize; 4]>,
) {
    let [a, b, c] = *tri;
    let (w, h) = (plane.width, plane.height);
    let corners = [(a.x, a.y), (b.x, b.y), (c.x, c.y)];
    let (dzb, dzc) = (b.z - a.z, c.z - a.z);
    let (dub, duc) = (b.sx - a.sx, c.sx - a.sx);
    let (dvb, dvc) = (b.sy - a.sy, c.sy - a.sy);
    // Inside with a margin: every bilinear tap of every pixel is in the texture.
    let interior = |p: &Plane| {
        let (hi_x, hi_y) = (p.width as f32 - 1.001, p.height as f32 - 1.001);
        [a, b, c]
            .iter()
            .all(|v| v.sx >= 0.0 && v.sy >= 0.0 && v.sx <= hi_x && v.sy <= hi_y)
    };
    let unclamped = match fill {
        Fill::Texture(src, src2, _) => interior(src) && src2.is_none_or(interior),
        Fill::Cubic(..) | Fill::Flat(..) => false,
    };
    let rows = TriangleRows {
        a,
        dz: (dzb, dzc),
        du: (dub, duc),
        dv: (dvb, dvc),
        width: w,
        clip,
    };
    // Elsewhere than on x86-64 the planes themselves are looked up (below). A chroma
    // fill has both planes' quads or none (`render_from` pairs them).
    #[cfg(target_arch = "x86_64")]
    if let Fill::Texture(_, _, Some(planes)) = fill {
        let out2 = plane2.map(|p| &mut p.data[..]);
        let mask = mask.map(|m| &mut m.data[..]);
        // SAFETY: SSE2 is part of the x86-64 baseline: every x86-64 processor has it.
        unsafe {
            raster_quads(
                corners,
                (w, h),
                &rows,
                depth,
                &mut plane.data,
                out2,
                mask,
                planes,
                !unclamped,
            )
        };
        return;
    }
    scan_spans(corners, w, h, |span| {
        let Some((range, depth_span)) = rows.row(&span) else {
            return;
        };
        let (Some(depth_row), Some(out_row)) = (
            depth.get_mut(range.clone()),
            plane.data.get_mut(range.clone()),
        ) else {
            return;
        };
        let out2_row = plane2
            .as_deref_mut()
            .and_then(|p| p.data.get_mut(range.clone()));
        let mask_row = mask
            .as_deref_mut()
            .and_then(|m| m.data.get_mut(range.clone()));
        // One loop per kind of fill, each with its own look-up (no match per pixel).
        let mask = mask_row;
        match (fill, out2_row) {
            (Fill::Texture(src, Some(src2), _), Some(out2)) if unclamped => {
                depth_span.visit(depth_row, mask, |k, u, v| {
                    let (p, q) = src.sample_pair_inside(src2, u, v);
                    out_row[k] = (p + 0.5) as u8;
                    out2[k] = (q + 0.5) as u8;
                })
            }
            (Fill::Texture(src, Some(src2), _), Some(out2)) => {
                depth_span.visit(depth_row, mask, |k, u, v| {
                    let (p, q) = src.sample_pair(src2, u, v);
                    out_row[k] = (p + 0.5) as u8;
                    out2[k] = (q + 0.5) as u8;
                })
            }
            (Fill::Texture(src, ..), _) if unclamped => {
                depth_span.visit(depth_row, mask, |k, u, v| {
                    out_row[k] = (src.sample_inside(u, v) + 0.5) as u8;
                })
            }
            (Fill::Texture(src, ..), _) => depth_span.visit(depth_row, mask, |k, u, v| {
                out_row[k] = (src.sample(u, v) + 0.5) as u8;
            }),
            (Fill::Cubic(src, src2), out2) => {
                let mut out2 = out2;
                depth_span.visit(depth_row, mask, |k, u, v| {
                    out_row[k] = (src.sample_cubic(u, v) + 0.5) as u8;
                    if let (Some(o2), Some(s2)) = (out2.as_deref_mut(), src2) {
                        o2[k] = (s2.sample_cubic(u, v) + 0.5) as u8;
                    }
                })
            }
            (Fill::Flat(v1, v2), out2) => {
                let mut out2 = out2;
                depth_span.visit(depth_row, mask, |k, _, _| {
                    out_row[k] = v1;
                    if let Some(o2) = out2.as_deref_mut() {
                        o2[k] = v2;
                    }
                })
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::{ceil_fast, floor_fast, EdgeBound, FourRows};

    /// Four rows' bounds at a time give the row-at-a-time bounds bit for bit, on slopes
    /// and offsets from ordinary to NaN, infinite and past 2³¹.
    #[test]
    fn four_rows_bound_what_one_row_at_a_time_bounds() {
        let mut state = 0x2545_f491_u32;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state
        };
        let specials = [
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            0.0,
            -0.0,
            1e-13,
            -1e-13,
            3e9,
            -3e9,
            2_147_483_520.0,
            2_147_483_648.0,
            1e30,
            -1e30,
            0.5,
            -1e-5,
        ];
        let mut value = |scale: f32| {
            let r = next();
            if r % 8 == 0 {
                specials[(r >> 8) as usize % specials.len()]
            } else {
                ((r >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * scale
            }
        };
        for _ in 0..200_000 {
            let rows = FourRows {
                beta: [0; 4].map(|_| value(4.0)),
                gamma: [0; 4].map(|_| value(4.0)),
            };
            let edges = [0; 3].map(|_| EdgeBound::new(value(0.1)));
            let min_x = ceil_fast(value(400.0)).max(0.0);
            let max_x = floor_fast(value(800.0)).min(351.0);
            let fast = rows.bounds(&edges, min_x, max_x);
            let slow = rows.bounds_one_by_one(&edges, min_x, max_x);
            for j in 0..4 {
                for (f, s) in [(fast.0[j], slow.0[j]), (fast.1[j], slow.1[j])] {
                    assert!(!s.is_nan(), "a bound is NaN");
                    assert_eq!(f.to_bits(), s.to_bits(), "{rows:?} {edges:?} lane {j}");
                }
            }
        }
    }

    #[test]
    fn fast_floor_and_ceil_equal_the_library_ones() {
        let mut x = -70000.0f32;
        while x < 70000.0 {
            for v in [x, x + 0.25, x + 0.5, x + 0.999, -x] {
                assert_eq!(floor_fast(v), v.floor(), "floor {v}");
                assert_eq!(ceil_fast(v), v.ceil(), "ceil {v}");
            }
            x += 0.37;
        }
        for v in [0.0f32, 1e-30, -1e-30, 8388607.5, -8388607.5, 1e9, -1e9] {
            assert_eq!(floor_fast(v), v.floor(), "floor {v}");
            assert_eq!(ceil_fast(v), v.ceil(), "ceil {v}");
        }
    }
}
