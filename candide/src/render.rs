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
use crate::frame::{ChromaSiting, Frame, Plane};
use crate::model::Model;
use glam::DVec2;

/// Colour of an open mouth's interior when the reference has none to copy (Y, U, V).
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
    depth_luma: Vec<f32>,
    depth_chroma: Vec<f32>,
}

#[derive(Clone, Copy)]
enum Fill<'a> {
    Texture(&'a Plane, Option<&'a Plane>),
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
            depth_luma: vec![f32::INFINITY; width * height],
            depth_chroma: vec![f32::INFINITY; cw * ch],
        }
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
        out.clone_from(reference);
        if let Some(m) = mask.as_deref_mut() {
            if m.width != w || m.height != h {
                *m = Mask::new(w, h);
            } else {
                m.data.fill(0);
            }
        }
        self.depth_luma.fill(f32::INFINITY);
        self.depth_chroma.fill(f32::INFINITY);

        let vertices: Vec<Vertex> = source
            .iter()
            .zip(target)
            .map(|(s, t)| Vertex {
                x: t.position.x as f32,
                y: t.position.y as f32,
                z: t.depth as f32,
                sx: s.x as f32,
                sy: s.y as f32,
            })
            .collect();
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

        let luma_fill = Fill::Texture(&reference.y, None);
        let chroma_fill = Fill::Texture(&reference.u, Some(&reference.v));
        let Frame {
            y: out_y,
            u: out_u,
            v: out_v,
        } = out;
        for face in &self.faces {
            let tri = face.map(|i| vertices[i as usize]);
            raster(
                &tri,
                luma_fill,
                &mut self.depth_luma,
                out_y,
                None,
                mask.as_deref_mut(),
            );
            let ctri = tri.map(|v| to_chroma(&v));
            raster(
                &ctri,
                chroma_fill,
                &mut self.depth_chroma,
                out_u,
                Some(out_v),
                None,
            );
        }
        if let Some((fan, textured)) = mouth {
            let [my, mu, mv] = MOUTH_INTERIOR_YUV;
            let (lf, cf) = if textured {
                (luma_fill, chroma_fill)
            } else {
                (Fill::Flat(my, 0), Fill::Flat(mu, mv))
            };
            for tri in &fan {
                raster(
                    tri,
                    lf,
                    &mut self.depth_luma,
                    out_y,
                    None,
                    mask.as_deref_mut(),
                );
                let ctri = tri.map(|v| to_chroma(&v));
                raster(&ctri, cf, &mut self.depth_chroma, out_u, Some(out_v), None);
            }
        }
        Ok(())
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

/// Rasterises one triangle into `plane` (and `plane2` for the second chroma plane).
/// Pixel centres are at integer coordinates; a pixel is inside when all three
/// barycentric coordinates are ≥ 0 (either winding).
fn raster(
    tri: &[Vertex; 3],
    fill: Fill,
    depth: &mut [f32],
    plane: &mut Plane,
    mut plane2: Option<&mut Plane>,
    mut mask: Option<&mut Mask>,
) {
    let [a, b, c] = *tri;
    let area = (b.x - a.x) * (c.y - a.y) - (c.x - a.x) * (b.y - a.y);
    if area.abs() < 1e-6 || !area.is_finite() {
        return;
    }
    let (w, h) = (plane.width, plane.height);
    let min_x = a.x.min(b.x).min(c.x).ceil().max(0.0);
    let max_x = a.x.max(b.x).max(c.x).floor().min(w as f32 - 1.0);
    let min_y = a.y.min(b.y).min(c.y).ceil().max(0.0);
    let max_y = a.y.max(b.y).max(c.y).floor().min(h as f32 - 1.0);
    if min_x > max_x || min_y > max_y {
        return;
    }
    let inv = 1.0 / area;
    // Barycentrics of b and c as affine functions of (x, y): β = βx·x + βy·y + β0.
    let bx = (c.y - a.y) * inv;
    let by = -(c.x - a.x) * inv;
    let b0 = -(bx * a.x + by * a.y);
    let cx = -(b.y - a.y) * inv;
    let cy = (b.x - a.x) * inv;
    let c0 = -(cx * a.x + cy * a.y);
    // Attributes as affine functions too: value = a + β·(b − a) + γ·(c − a).
    let affine = |va: f32, vb: f32, vc: f32| {
        let (db, dc) = (vb - va, vc - va);
        (bx * db + cx * dc, by * db + cy * dc, va + b0 * db + c0 * dc)
    };
    let (zx, zy, z0) = affine(a.z, b.z, c.z);
    let (ux, uy, u0) = affine(a.sx, b.sx, c.sx);
    let (vx, vy, v0) = affine(a.sy, b.sy, c.sy);
    const EPS: f32 = 1e-5;
    for y in (min_y as usize)..=(max_y as usize) {
        let yf = y as f32;
        // Span where β, γ and 1 − β − γ are all ≥ 0 on this row.
        let mut lo = min_x;
        let mut hi = max_x;
        for (kx, k0) in [
            (bx, by * yf + b0),
            (cx, cy * yf + c0),
            (-bx - cx, 1.0 - (by + cy) * yf - b0 - c0),
        ] {
            if kx.abs() < 1e-12 {
                if k0 < -EPS {
                    lo = f32::INFINITY;
                }
            } else {
                let x = -k0 / kx;
                if kx > 0.0 {
                    lo = lo.max((x - EPS).ceil());
                } else {
                    hi = hi.min((x + EPS).floor());
                }
            }
        }
        if lo > hi {
            continue;
        }
        let row = y * w;
        for x in (lo as usize)..=(hi as usize) {
            let xf = x as f32;
            let z = zx * xf + zy * yf + z0;
            let index = row + x;
            if z >= depth[index] {
                continue;
            }
            depth[index] = z;
            match fill {
                Fill::Texture(src, src2) => {
                    let u = ux * xf + uy * yf + u0;
                    let v = vx * xf + vy * yf + v0;
                    plane.data[index] = (src.sample(u, v) + 0.5) as u8;
                    if let (Some(p2), Some(s2)) = (plane2.as_deref_mut(), src2) {
                        p2.data[index] = (s2.sample(u, v) + 0.5) as u8;
                    }
                }
                Fill::Flat(v1, v2) => {
                    plane.data[index] = v1;
                    if let Some(p2) = plane2.as_deref_mut() {
                        p2.data[index] = v2;
                    }
                }
            }
            if let Some(m) = mask.as_deref_mut() {
                m.data[index] = 255;
            }
        }
    }
}
