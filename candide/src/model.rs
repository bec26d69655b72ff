//! The Candide model: neutral geometry, triangles, shape units and animation units,
//! and the deformation of eq. (1): x = x̄ + u·S + w·A.

use crate::error::{CandideError, Result};
use crate::units::{Auv, Fapu};
use glam::DVec3;
use std::collections::HashMap;

/// The Candide-3.1.6 file, embedded so the crate runs without any data folder.
/// Its header comment (version, change log, author) is kept as the attribution.
pub const CANDIDE3_WFM: &[u8] = include_bytes!("../data/candide3.wfm");

/// One shape or animation unit: per-vertex displacements at activation 1.
#[derive(Debug, Clone, PartialEq)]
pub struct Unit {
    /// The name comment of the file, verbatim (e.g. `AUV11 Jaw drop (AU26/27)`).
    pub name: String,
    /// For MPEG-4 FAP units, the FAPU comment (e.g. `MNS`).
    pub fapu: Option<String>,
    /// (vertex index, displacement (dx, dy, dz)), each vertex once.
    pub displacements: Vec<(u16, DVec3)>,
}

impl Unit {
    /// The AUV number in the name (`AUV11 Jaw drop` → 11), if the unit is an AUV.
    pub fn auv_number(&self) -> Option<u32> {
        let rest = self.name.strip_prefix("AUV")?;
        let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
        digits.parse().ok()
    }
}

/// A parsed and checked Candide model.
#[derive(Debug, Clone)]
pub struct Model {
    /// The version line (e.g. `Candide-3.1.6`).
    pub version: String,
    /// The header comments (attribution), one entry per line.
    pub header: Vec<String>,
    /// Neutral vertex positions x̄ (x right = subject's left, y up, z towards the viewer).
    pub vertices: Vec<DVec3>,
    /// Triangles, vertex indices as in the file (winding not consistent: render two-sided).
    pub faces: Vec<[u16; 3]>,
    /// Animation units in file order (list position ≠ AUV number).
    pub animation_units: Vec<Unit>,
    /// Shape units in file order.
    pub shape_units: Vec<Unit>,
    /// The boundary loops of the mesh, longest (the outline) first.
    pub boundary_loops: Vec<Vec<u16>>,
    /// Vertices that belong to at least one face.
    pub used_vertices: Vec<bool>,
    auv_positions: HashMap<u32, usize>,
}

impl Model {
    /// The embedded Candide-3.1.6 model.
    pub fn candide3() -> Model {
        // The embedded file is fixed and covered by tests, so this cannot fail at run time.
        parse_embedded()
    }

    /// Reads a user's `.wfm` file (bytes): a line-numbered error if it is malformed.
    pub fn from_wfm(bytes: &[u8]) -> Result<Model> {
        crate::wfm::parse(bytes)
    }

    pub(crate) fn new(
        version: String,
        header: Vec<String>,
        vertices: Vec<DVec3>,
        faces: Vec<[u16; 3]>,
        animation_units: Vec<Unit>,
        shape_units: Vec<Unit>,
    ) -> Result<Model> {
        let mut used_vertices = vec![false; vertices.len()];
        for face in &faces {
            for &v in face {
                used_vertices[v as usize] = true;
            }
        }
        let mut auv_positions = HashMap::new();
        for (position, unit) in animation_units.iter().enumerate() {
            if let Some(n) = unit.auv_number() {
                auv_positions.entry(n).or_insert(position);
            }
        }
        let boundary_loops = boundary_loops(&faces);
        Ok(Model {
            version,
            header,
            vertices,
            faces,
            animation_units,
            shape_units,
            boundary_loops,
            used_vertices,
            auv_positions,
        })
    }

    pub fn vertex_count(&self) -> usize {
        self.vertices.len()
    }

    /// The list position of an AUV in this model's animation-unit list, found by name.
    pub fn auv_position(&self, auv: Auv) -> Option<usize> {
        self.auv_positions.get(&auv.number()).copied()
    }

    /// The mouth slit: the shortest boundary loop (Candide-3: 81 87 82 89 84 40 83 88).
    pub fn mouth_loop(&self) -> Option<&[u16]> {
        if self.boundary_loops.len() < 2 {
            return None;
        }
        self.boundary_loops.last().map(Vec::as_slice)
    }

    /// Neutral geometry deformed by the shape units: x̄ + u·S (eq. 1, shape part).
    pub fn shaped(&self, shape: &[f64]) -> Result<Vec<DVec3>> {
        check_len("shape parameters", self.shape_units.len(), shape.len())?;
        let mut out = self.vertices.clone();
        for (unit, &u) in self.shape_units.iter().zip(shape) {
            add_unit(&mut out, unit, u);
        }
        Ok(out)
    }

    /// Adds the animation units to shaped geometry: + w·A (eq. 1 and 4).
    /// `animation` holds one weight per animation unit, by list position.
    pub fn animate(&self, shaped: &[DVec3], animation: &[f64], out: &mut Vec<DVec3>) -> Result<()> {
        check_len(
            "animation parameters",
            self.animation_units.len(),
            animation.len(),
        )?;
        check_len("vertices", self.vertices.len(), shaped.len())?;
        out.clear();
        out.extend_from_slice(shaped);
        for (unit, &w) in self.animation_units.iter().zip(animation) {
            if w != 0.0 {
                add_unit(out, unit, w);
            }
        }
        Ok(())
    }

    /// The FAPU values of the neutral mesh (R, Table 2), for converting FAP values
    /// (in 1/1024 FAPU) to displacements: Δ = value/1024 · FAPU · direction.
    pub fn fapu(&self, fapu: Fapu) -> Option<f64> {
        let v = |i: usize| self.vertices.get(i).copied();
        let pupil = |ids: [usize; 4]| -> Option<DVec3> {
            let mut sum = DVec3::ZERO;
            for i in ids {
                sum += v(i)?;
            }
            Some(sum / 4.0)
        };
        Some(match fapu {
            Fapu::MouthWidth => (v(31)?.x - v(64)?.x).abs(),
            Fapu::MouthNoseSeparation => (v(6)?.y - v(87)?.y).abs(),
            Fapu::EyeNoseSeparation => (pupil([67, 68, 71, 72])?.y - v(6)?.y).abs(),
            Fapu::EyeSeparation => (pupil([69, 70, 73, 74])?.x - pupil([67, 68, 71, 72])?.x).abs(),
            Fapu::IrisDiameter => (v(73)?.y - v(74)?.y).abs(),
            Fapu::AngleUnit => 1e-5,
        })
    }

    /// Displacement of one vertex per unit of a FAP unit's value (value in 1/1024 FAPU).
    /// Gaze FAPs (no FAPU comment) are taken as plain direction vectors.
    pub fn fap_scale(&self, position: usize) -> Option<f64> {
        let unit = self.animation_units.get(position)?;
        match unit.fapu.as_deref() {
            None => Some(1.0),
            Some(name) => Some(self.fapu(Fapu::from_name(name)?)? / 1024.0),
        }
    }

    /// A 64-bit fingerprint of the model figures (not the file bytes): vertices, faces and
    /// every unit's displacements. The stream carries it so a decoder can refuse a
    /// different model than the encoder's.
    pub fn fingerprint(&self) -> u64 {
        // FNV-1a: tiny, stable across platforms and crate versions.
        let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
        let mut feed = |bytes: &[u8]| {
            for &b in bytes {
                hash ^= b as u64;
                hash = hash.wrapping_mul(0x0100_0000_01b3);
            }
        };
        // f32 rounding makes the figure immune to last-digit differences of f64 parsing.
        let feed_vec = |v: DVec3, feed: &mut dyn FnMut(&[u8])| {
            for c in [v.x, v.y, v.z] {
                feed(&(c as f32).to_le_bytes());
            }
        };
        feed(&(self.vertices.len() as u32).to_le_bytes());
        for &v in &self.vertices {
            feed_vec(v, &mut feed);
        }
        feed(&(self.faces.len() as u32).to_le_bytes());
        for f in &self.faces {
            for &i in f {
                feed(&i.to_le_bytes());
            }
        }
        for units in [&self.animation_units, &self.shape_units] {
            feed(&(units.len() as u32).to_le_bytes());
            for unit in units.iter() {
                feed(&(unit.displacements.len() as u32).to_le_bytes());
                for &(i, d) in &unit.displacements {
                    feed(&i.to_le_bytes());
                    feed_vec(d, &mut feed);
                }
            }
        }
        hash
    }
}

fn parse_embedded() -> Model {
    match crate::wfm::parse(CANDIDE3_WFM) {
        Ok(model) => model,
        // Unreachable for the committed file (tested); a panic here is a build defect.
        Err(e) => panic!("embedded candide3.wfm is invalid: {e}"),
    }
}

fn check_len(what: &'static str, expected: usize, got: usize) -> Result<()> {
    if expected != got {
        return Err(CandideError::Dimension {
            what,
            expected,
            got,
        });
    }
    Ok(())
}

fn add_unit(vertices: &mut [DVec3], unit: &Unit, weight: f64) {
    for &(i, d) in &unit.displacements {
        vertices[i as usize] += d * weight;
    }
}

/// Boundary edges (used by one triangle) chained into loops, longest first.
fn boundary_loops(faces: &[[u16; 3]]) -> Vec<Vec<u16>> {
    let mut edge_count: HashMap<(u16, u16), u32> = HashMap::new();
    for f in faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            *edge_count.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let mut neighbours: HashMap<u16, Vec<u16>> = HashMap::new();
    let mut boundary: Vec<(u16, u16)> = edge_count
        .iter()
        .filter(|(_, &n)| n == 1)
        .map(|(&e, _)| e)
        .collect();
    boundary.sort_unstable();
    for &(a, b) in &boundary {
        neighbours.entry(a).or_default().push(b);
        neighbours.entry(b).or_default().push(a);
    }
    let mut visited: HashMap<u16, bool> = HashMap::new();
    let mut loops = Vec::new();
    let mut starts: Vec<u16> = neighbours.keys().copied().collect();
    starts.sort_unstable();
    for start in starts {
        if visited.get(&start).copied().unwrap_or(false) {
            continue;
        }
        let mut chain = vec![start];
        visited.insert(start, true);
        let mut previous = start;
        let mut current = start;
        loop {
            let next = neighbours[&current]
                .iter()
                .copied()
                .find(|&n| n != previous && !visited.get(&n).copied().unwrap_or(false));
            match next {
                Some(n) => {
                    visited.insert(n, true);
                    chain.push(n);
                    previous = current;
                    current = n;
                }
                None => break,
            }
        }
        loops.push(chain);
    }
    loops.sort_by_key(|l| std::cmp::Reverse(l.len()));
    loops
}
