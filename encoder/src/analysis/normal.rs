//! The Gauss-Newton normal equations JᵀWJ·δ = −JᵀWr of the dense estimator (the
//! paper's eq. (22)/(34), every face pixel a row), accumulated two ways.
//!
//! A row's geometric part is the image gradient dotted with the motion of its point,
//! and its point moves with the three corners of one mesh triangle:
//!
//! ```text
//! J = Σ_c e_cᵀ R_c        e_c = w_c·∇I (2), R_c = ∂(corner c)/∂p (2 × n)
//! ```
//!
//! so JᵀWJ = Σ_{v,v'} R_vᵀ B_{vv'} R_v' with B the 2 × 2 sums of w·e_v·e_v'ᵀ over the
//! rows that touch both vertices (a vertex with itself, or a mesh edge).
//! [`MeshNormalEquations`] accumulates those blocks, about 45 multiply-adds a row
//! instead of the 78 of the row and the 120 of its outer product, and assembles the
//! n × n system once per iteration from the vertex Jacobians. Rows that mix more
//! vertices than one triangle (the anti-aliased eye boxes) go to [`NormalEquations`].

/// Accumulated Gauss-Newton normal equations: JᵀWJ (upper triangle) and JᵀWr.
///
/// Rows are gathered in batches of [`Self::BATCH`], stored by parameter, and each batch is
/// added as dot products over its rows in 8 independent lanes: that vectorises, where a
/// rank-1 update per row did not (it was a quarter of the analysis time).
#[derive(Debug, Clone, Default)]
pub(super) struct NormalEquations {
    size: usize,
    hessian: Vec<f32>,
    pub(super) gradient: Vec<f32>,
    /// Per parameter p, the batch's w·J[p] (`BATCH / 8` lanes of 8).
    weighted: Vec<[f32; 8]>,
    /// Per parameter q, the batch's J[q].
    plain: Vec<[f32; 8]>,
    residual: Vec<[f32; 8]>,
    filled: usize,
    pub(super) used: usize,
    /// The per-vertex products of [`Self::absorb`].
    scratch: Vec<f32>,
}

impl NormalEquations {
    const BATCH: usize = 64;
    const CHUNKS: usize = Self::BATCH / 8;

    pub(super) fn reset(&mut self, size: usize) {
        self.size = size;
        self.hessian.clear();
        self.hessian.resize(size * size, 0.0);
        self.gradient.clear();
        self.gradient.resize(size, 0.0);
        for buffer in [&mut self.weighted, &mut self.plain] {
            buffer.clear();
            buffer.resize(size * Self::CHUNKS, [0.0; 8]);
        }
        self.residual.clear();
        self.residual.resize(Self::CHUNKS, [0.0; 8]);
        self.filled = 0;
        self.used = 0;
    }

    #[inline(always)]
    pub(super) fn add(&mut self, row: &[f32], residual: f32, weight: f32) {
        let (chunk, lane) = (self.filled / 8, self.filled % 8);
        for (p, &value) in row[..self.size].iter().enumerate() {
            self.weighted[p * Self::CHUNKS + chunk][lane] = weight * value;
            self.plain[p * Self::CHUNKS + chunk][lane] = value;
        }
        self.residual[chunk][lane] = residual;
        self.filled += 1;
        self.used += 1;
        if self.filled == Self::BATCH {
            self.flush();
        }
    }

    /// Adds the gathered rows; an incomplete batch is padded with zero rows.
    #[inline(always)]
    pub(super) fn flush(&mut self) {
        if self.filled == 0 {
            return;
        }
        for i in self.filled..Self::BATCH {
            let (chunk, lane) = (i / 8, i % 8);
            for p in 0..self.size {
                self.weighted[p * Self::CHUNKS + chunk][lane] = 0.0;
            }
        }
        let n = self.size;
        for p in 0..n {
            let a = &self.weighted[p * Self::CHUNKS..(p + 1) * Self::CHUNKS];
            self.gradient[p] += lane_dot(a, &self.residual);
            for q in p..n {
                let b = &self.plain[q * Self::CHUNKS..(q + 1) * Self::CHUNKS];
                self.hessian[p * n + q] += lane_dot(a, b);
            }
        }
        self.filled = 0;
    }

    /// JᵀWJ[p][q] for p ≤ q (after [`Self::flush`]).
    #[inline]
    pub(super) fn hessian_at(&self, p: usize, q: usize) -> f32 {
        self.hessian[p * self.size + q]
    }
}

/// Σ a·b over 8-lane chunks, summed per lane first (so it vectorises).
#[inline(always)]
fn lane_dot(a: &[[f32; 8]], b: &[[f32; 8]]) -> f32 {
    let mut acc = [0f32; 8];
    for (ca, cb) in a.iter().zip(b) {
        for lane in 0..8 {
            acc[lane] += ca[lane] * cb[lane];
        }
    }
    acc.iter().sum()
}

impl NormalEquations {
    /// Adds a mesh accumulation, assembled with the vertex Jacobians `rows` (per
    /// vertex the ∂j row then the ∂i row over the n geometric parameters), into this
    /// system of n + 2 parameters (geometry, then gain and offset).
    #[inline(always)]
    pub(super) fn absorb(&mut self, mesh: &MeshNormalEquations, rows: &[f32]) {
        let n = mesh.n;
        let np = self.size;
        debug_assert_eq!(np, n + 2);
        let vertices = mesh.vertices.len().min(rows.len() / (2 * n).max(1));
        let row = |v: usize| {
            let r = &rows[v * 2 * n..(v + 1) * 2 * n];
            r.split_at(n)
        };
        // C_v = Σ_v' B_vv'·R_v' (2 × n per vertex), then JᵀWJ = Σ_v R_vᵀ·C_v; each
        // product over the columns that can be non-zero in R_v' (the others add zeros:
        // for finite sums the same values, bit for bit).
        let mut combined = std::mem::take(&mut self.scratch);
        combined.clear();
        combined.resize(vertices * 2 * n, 0.0);
        for v in 0..vertices {
            if !mesh.vertices[v].touched {
                continue;
            }
            let [xx, xy, yy] = mesh.vertices[v].block;
            let (rj, ri) = row(v);
            let (cj, ci) = combined[v * 2 * n..(v + 1) * 2 * n].split_at_mut(n);
            for &k in mesh.columns(v) {
                let k = k as usize;
                cj[k] += xx * rj[k] + xy * ri[k];
                ci[k] += xy * rj[k] + yy * ri[k];
            }
        }
        for (&[lo, hi], &block) in mesh.edges.iter().zip(&mesh.edge_blocks) {
            if block == [0.0; 4] {
                continue;
            }
            let (lo, hi) = (lo as usize, hi as usize);
            if lo >= vertices || hi >= vertices {
                continue;
            }
            let [xx, xy, yx, yy] = block;
            let ((lj, li), (hj, hi_row)) = (row(lo), row(hi));
            {
                let (cj, ci) = combined[lo * 2 * n..(lo + 1) * 2 * n].split_at_mut(n);
                for &k in mesh.columns(hi) {
                    let k = k as usize;
                    cj[k] += xx * hj[k] + xy * hi_row[k];
                    ci[k] += yx * hj[k] + yy * hi_row[k];
                }
            }
            let (cj, ci) = combined[hi * 2 * n..(hi + 1) * 2 * n].split_at_mut(n);
            for &k in mesh.columns(lo) {
                let k = k as usize;
                cj[k] += xx * lj[k] + yx * li[k];
                ci[k] += xy * lj[k] + yy * li[k];
            }
        }
        for v in 0..vertices {
            let sums = &mesh.vertices[v];
            if !sums.touched {
                continue;
            }
            let (rj, ri) = row(v);
            let (cj, ci) = combined[v * 2 * n..(v + 1) * 2 * n].split_at(n);
            let [xg, xb, yg, yb] = sums.photometric;
            let [gx, gy] = sums.gradient;
            for &p in mesh.columns(v) {
                let p = p as usize;
                let (a, b) = (rj[p], ri[p]);
                // A unit that does not move this vertex at its current sign has a zero
                // column here too.
                if a == 0.0 && b == 0.0 {
                    continue;
                }
                let hessian_row = &mut self.hessian[p * np + p..p * np + n];
                for ((h, &c_j), &c_i) in hessian_row.iter_mut().zip(&cj[p..]).zip(&ci[p..]) {
                    *h += a * c_j + b * c_i;
                }
                self.hessian[p * np + n] += a * xg + b * yg;
                self.hessian[p * np + n + 1] += a * xb + b * yb;
                self.gradient[p] += a * gx + b * gy;
            }
        }
        let [gg, gb, bb] = mesh.photometric;
        self.hessian[n * np + n] += gg;
        self.hessian[n * np + n + 1] += gb;
        self.hessian[(n + 1) * np + n + 1] += bb;
        self.gradient[n] += mesh.photometric_gradient[0];
        self.gradient[n + 1] += mesh.photometric_gradient[1];
        self.used += mesh.used;
        self.scratch = combined;
    }
}

/// The normal equations of rows that each move with one mesh triangle, kept as 2 × 2
/// blocks per vertex and per mesh edge (see the module's text).
#[derive(Debug, Clone, Default)]
pub(super) struct MeshNormalEquations {
    n: usize,
    /// The mesh's edges, lower vertex first.
    edges: Vec<[u32; 2]>,
    /// Per face, for its corner pairs (0,1), (0,2), (1,2): the edge, and whether the
    /// pair's first corner is the edge's higher vertex.
    face_edges: Vec<[(u32, bool); 3]>,
    /// Per vertex its sums (one entry: a row touches three).
    vertices: Vec<VertexSums>,
    /// Per edge Σ w·e_lo·e_hiᵀ: (xx, xy, yx, yy); all zero for an edge no row touched.
    edge_blocks: Vec<[f32; 4]>,
    /// Σ w·(g², g·b, b²) of the photometric columns, and Σ w·r·(g, b).
    photometric: [f32; 3],
    photometric_gradient: [f32; 2],
    used: usize,
    /// Per vertex, the parameter columns its Jacobian rows can have non-zero, as
    /// `column_list[column_start[v]..column_start[v + 1]]` (see [`Self::set_columns`]);
    /// a vertex past its end has every column, `all_columns` (0..n).
    column_list: Vec<u16>,
    column_start: Vec<u32>,
    all_columns: Vec<u16>,
}

/// One vertex's sums over the rows that touch it.
#[derive(Debug, Clone, Copy, Default)]
struct VertexSums {
    /// Σ w·e·eᵀ: (xx, xy, yy).
    block: [f32; 3],
    /// Σ w·e ⊗ (∂r/∂gain, ∂r/∂offset): (x·g, x·b, y·g, y·b).
    photometric: [f32; 4],
    /// Σ w·r·e.
    gradient: [f32; 2],
    touched: bool,
}

impl MeshNormalEquations {
    pub(super) fn new(faces: &[[u16; 3]], vertex_count: usize) -> MeshNormalEquations {
        let mut index = std::collections::HashMap::new();
        let mut edges = Vec::new();
        let mut edge_of = |a: u16, b: u16| {
            let key = (a.min(b) as u32, a.max(b) as u32);
            let e = *index.entry(key).or_insert_with(|| {
                edges.push([key.0, key.1]);
                edges.len() as u32 - 1
            });
            (e, a > b)
        };
        let face_edges = faces
            .iter()
            .map(|&[a, b, c]| [edge_of(a, b), edge_of(a, c), edge_of(b, c)])
            .collect();
        let vertex_count = faces
            .iter()
            .flatten()
            .map(|&v| v as usize + 1)
            .max()
            .unwrap_or(0)
            .max(vertex_count);
        let edge_count = edges.len();
        MeshNormalEquations {
            n: 0,
            edges,
            face_edges,
            vertices: vec![VertexSums::default(); vertex_count],
            edge_blocks: vec![[0.0; 4]; edge_count],
            photometric: [0.0; 3],
            photometric_gradient: [0.0; 2],
            used: 0,
            column_list: Vec::new(),
            column_start: vec![0],
            all_columns: Vec::new(),
        }
    }

    /// The columns each vertex's Jacobian rows can have non-zero (ascending, below the
    /// n of [`Self::reset`]); [`NormalEquations::absorb`] skips the others. A column
    /// listed twice would be counted twice: each list must be strictly ascending.
    pub(super) fn set_columns(&mut self, per_vertex: Vec<Vec<u16>>) {
        debug_assert!(per_vertex
            .iter()
            .all(|columns| columns.windows(2).all(|pair| pair[0] < pair[1])));
        self.column_list = per_vertex.concat();
        self.column_start = std::iter::once(0)
            .chain(per_vertex.iter().scan(0u32, |end, columns| {
                *end += columns.len() as u32;
                Some(*end)
            }))
            .collect();
    }

    #[inline(always)]
    fn columns(&self, v: usize) -> &[u16] {
        match (self.column_start.get(v), self.column_start.get(v + 1)) {
            (Some(&a), Some(&b)) => self.column_list.get(a as usize..b as usize).unwrap_or(&[]),
            // Every column is always exact: a pattern only skips zeros.
            _ => &self.all_columns,
        }
    }

    pub(super) fn reset(&mut self, n: usize) {
        if self.all_columns.len() != n {
            self.all_columns = (0..n.min(u16::MAX as usize) as u16).collect();
        }
        self.n = n;
        self.vertices.fill(VertexSums::default());
        self.edge_blocks.fill([0.0; 4]);
        self.photometric = [0.0; 3];
        self.photometric_gradient = [0.0; 2];
        self.used = 0;
    }

    /// One row: a point at barycentric `weights` of face `face` (corners `corners`),
    /// image gradient `gradient` there, photometric columns `photometric`, residual and
    /// robust weight.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)] // one row's parts, named
    pub(super) fn add(
        &mut self,
        face: usize,
        corners: [usize; 3],
        weights: [f32; 3],
        gradient: [f32; 2],
        photometric: [f32; 2],
        residual: f32,
        weight: f32,
    ) {
        let e = weights.map(|w| [w * gradient[0], w * gradient[1]]);
        let wr = weight * residual;
        let [pg, pb] = photometric;
        for (c, &v) in corners.iter().enumerate() {
            let [x, y] = e[c];
            let (wx, wy) = (weight * x, weight * y);
            let Some(sums) = self.vertices.get_mut(v) else {
                continue;
            };
            sums.block[0] += wx * x;
            sums.block[1] += wx * y;
            sums.block[2] += wy * y;
            sums.photometric[0] += wx * pg;
            sums.photometric[1] += wx * pb;
            sums.photometric[2] += wy * pg;
            sums.photometric[3] += wy * pb;
            sums.gradient[0] += wr * x;
            sums.gradient[1] += wr * y;
            sums.touched = true;
        }
        let Some(&face_edges) = self.face_edges.get(face) else {
            return;
        };
        for (pair, (edge, swapped)) in [(0, 1), (0, 2), (1, 2)].into_iter().zip(face_edges) {
            let (first, second) = if swapped {
                (e[pair.1], e[pair.0])
            } else {
                (e[pair.0], e[pair.1])
            };
            let (wx, wy) = (weight * first[0], weight * first[1]);
            if let Some(block) = self.edge_blocks.get_mut(edge as usize) {
                block[0] += wx * second[0];
                block[1] += wx * second[1];
                block[2] += wy * second[0];
                block[3] += wy * second[1];
            }
        }
        self.photometric[0] += weight * pg * pg;
        self.photometric[1] += weight * pg * pb;
        self.photometric[2] += weight * pb * pb;
        self.photometric_gradient[0] += wr * pg;
        self.photometric_gradient[1] += wr * pb;
        self.used += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic stream of values in [-1, 1).
    fn values(seed: u64) -> impl FnMut() -> f32 {
        let mut state = seed;
        move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        }
    }

    #[test]
    fn batched_normal_equations_equal_the_row_by_row_sums() {
        let size = 15;
        for rows in [1, 7, 63, 64, 65, 200] {
            let mut next = values(rows as u64);
            let mut normal = NormalEquations::default();
            normal.reset(size);
            let mut hessian = vec![0f64; size * size];
            let mut gradient = vec![0f64; size];
            for _ in 0..rows {
                let row: Vec<f32> = (0..size).map(|_| next()).collect();
                let (residual, weight) = (next() * 10.0, next().abs());
                normal.add(&row, residual, weight);
                for p in 0..size {
                    let wp = (weight * row[p]) as f64;
                    gradient[p] += wp * residual as f64;
                    for q in 0..size {
                        hessian[p * size + q] += wp * row[q] as f64;
                    }
                }
            }
            normal.flush();
            assert_eq!(normal.used, rows);
            for p in 0..size {
                assert!(
                    (normal.gradient[p] as f64 - gradient[p]).abs()
                        < 1e-3 * (1.0 + gradient[p].abs())
                );
                for q in p..size {
                    let expected = hessian[p * size + q];
                    let got = normal.hessian_at(p, q) as f64;
                    assert!(
                        (got - expected).abs() < 1e-4 * (1.0 + expected.abs()),
                        "rows {rows} ({p},{q}): {got} vs {expected}"
                    );
                }
            }
        }
    }

    /// The mesh accumulation gives the same system as the same rows added one by one,
    /// with every column assembled or only those a pattern says can be non-zero.
    #[test]
    fn mesh_blocks_assemble_to_the_row_by_row_system() {
        // Two triangles sharing the edge (1, 2), and one apart; 6 vertices.
        let faces: Vec<[u16; 3]> = vec![[0, 1, 2], [2, 1, 3], [5, 4, 3]];
        let n = 9;
        // Vertex v moves with the pose (0..6) and the units 6 + (v % 3) and 8 (v even).
        let pattern: Vec<Vec<u16>> = (0..6u16)
            .map(|v| {
                let mut columns: Vec<u16> = (0..6).chain([6 + v % 3]).collect();
                if v % 2 == 0 && v % 3 != 2 {
                    columns.push(8);
                }
                columns
            })
            .collect();
        for sparse in [false, true] {
            let mut next = values(7);
            let mut rows: Vec<f32> = (0..6 * 2 * n).map(|_| next()).collect();
            if sparse {
                for (v, columns) in pattern.iter().enumerate() {
                    for k in (0..n).filter(|&k| !columns.contains(&(k as u16))) {
                        rows[v * 2 * n + k] = 0.0;
                        rows[v * 2 * n + n + k] = 0.0;
                    }
                }
            }
            let mut mesh = MeshNormalEquations::new(&faces, 6);
            if sparse {
                mesh.set_columns(pattern.clone());
            }
            mesh.reset(n);
            let mut plain = NormalEquations::default();
            plain.reset(n + 2);
            let mut jrow = vec![0f32; n + 2];
            for i in 0..300 {
                let t = i % faces.len();
                let corners = faces[t].map(|v| v as usize);
                let (b, c) = (next().abs() * 0.5, next().abs() * 0.5);
                let weights = [1.0 - b - c, b, c];
                let gradient = [next() * 20.0, next() * 20.0];
                let photometric = [next() * 100.0, -1.0];
                let (residual, weight) = (next() * 10.0, next().abs());
                mesh.add(t, corners, weights, gradient, photometric, residual, weight);
                for k in 0..n {
                    jrow[k] = (0..3)
                        .map(|c| {
                            let r = &rows[corners[c] * 2 * n..(corners[c] + 1) * 2 * n];
                            weights[c] * (gradient[0] * r[k] + gradient[1] * r[n + k])
                        })
                        .sum();
                }
                jrow[n] = photometric[0];
                jrow[n + 1] = photometric[1];
                plain.add(&jrow, residual, weight);
            }
            plain.flush();
            let mut assembled = NormalEquations::default();
            assembled.reset(n + 2);
            assembled.absorb(&mesh, &rows);
            assert_eq!(assembled.used, plain.used);
            let mut nonzero = 0;
            for p in 0..n + 2 {
                let (a, b) = (assembled.gradient[p], plain.gradient[p]);
                assert!(
                    (a - b).abs() < 1e-3 * (1.0 + b.abs()),
                    "sparse {sparse} gradient {p}: {a} vs {b}"
                );
                for q in p..n + 2 {
                    let (a, b) = (assembled.hessian_at(p, q), plain.hessian_at(p, q));
                    assert!(
                        (a - b).abs() < 1e-3 * (1.0 + b.abs()),
                        "sparse {sparse} ({p},{q}): {a} vs {b}"
                    );
                    nonzero += usize::from(b.abs() > 1e-3);
                }
            }
            // The pattern leaves units that share no vertex: their entries are zero, but
            // most are not.
            assert!(nonzero > (n + 2) * (n + 3) / 4, "{nonzero}");
        }
    }

    /// A pattern that leaves out only zero columns gives the same system bit for bit as
    /// assembling every column, also when it covers only some vertices (the others get
    /// every column).
    #[test]
    fn a_pattern_of_the_zero_columns_changes_no_bit() {
        let faces: Vec<[u16; 3]> = vec![[0, 1, 2], [2, 1, 3], [5, 4, 3]];
        let n = 10;
        let pattern: Vec<Vec<u16>> = (0..6u16)
            .map(|v| (0..6).chain([6 + v % 4]).collect())
            .collect();
        let mut next = values(11);
        let mut rows: Vec<f32> = (0..6 * 2 * n).map(|_| next() * 3.0).collect();
        for (v, columns) in pattern.iter().enumerate() {
            for k in (0..n).filter(|&k| !columns.contains(&(k as u16))) {
                rows[v * 2 * n + k] = 0.0;
                rows[v * 2 * n + n + k] = 0.0;
            }
        }
        let samples: Vec<_> = (0..200)
            .map(|i| {
                let t = i % faces.len();
                let (b, c) = (next().abs() * 0.5, next().abs() * 0.5);
                let gradient = [next() * 20.0, next() * 20.0];
                (
                    t,
                    [1.0 - b - c, b, c],
                    gradient,
                    [next() * 100.0, -1.0],
                    next() * 10.0,
                    next().abs(),
                )
            })
            .collect();
        let system = |pattern: Option<Vec<Vec<u16>>>| {
            let mut mesh = MeshNormalEquations::new(&faces, 6);
            if let Some(p) = pattern {
                mesh.set_columns(p);
            }
            mesh.reset(n);
            for &(t, weights, gradient, photometric, residual, weight) in &samples {
                let corners = faces[t].map(|v| v as usize);
                mesh.add(t, corners, weights, gradient, photometric, residual, weight);
            }
            let mut assembled = NormalEquations::default();
            assembled.reset(n + 2);
            assembled.absorb(&mesh, &rows);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            (bits(&assembled.hessian), bits(&assembled.gradient))
        };
        let dense = system(None);
        assert_eq!(system(Some(pattern.clone())), dense);
        assert_eq!(system(Some(pattern[..4].to_vec())), dense);
        // The pattern did leave columns out: a unit column of vertex 0 is zero.
        assert!(pattern[0].len() < n && rows[7] == 0.0);
    }
}
