//! The surface where a voxel grid's values cross a level, as a closed triangle mesh.
//!
//! Marching tetrahedra: each cell of eight voxels is cut into six tetrahedra around its main
//! diagonal (corner 0 to corner 7; the cut of each face matches the neighbouring cell's, so the
//! surface has no cracks), and in each tetrahedron the level set of the linear interpolation
//! of its four values is one triangle or two. A vertex sits on the lattice edge (or cell
//! diagonal) whose ends lie on either side of the level, where the values interpolate to it, and
//! is shared by every triangle that meets that edge: the mesh is closed wherever the level
//! set does not reach the grid's border. Triangles face outwards (from the values at or above
//! the level towards those below). No case table is needed: a tetrahedron has only three kinds
//! of cut (none, a corner cut off, two corners from two).

use crate::error::{CoreError, Result};
use crate::fast_hash::FastMap;
use crate::geometry::{cross, dot, sub};
use rayon::prelude::*;

/// The corners of a cell (bit 0: +x, bit 1: +y, bit 2: +z) of its six tetrahedra, each
/// (0, 7, a, b) with a, b consecutive around the diagonal.
const TETRAHEDRA: [[usize; 4]; 6] =
    [[0, 7, 1, 3], [0, 7, 3, 2], [0, 7, 2, 6], [0, 7, 6, 4], [0, 7, 4, 5], [0, 7, 5, 1]];

/// A triangle mesh in voxel index coordinates (x, y, z), outward wound.
#[derive(Clone, Debug, PartialEq)]
pub struct IndexMesh {
    pub vertices: Vec<[f64; 3]>,
    pub faces: Vec<[u32; 3]>,
}

/// The level surface of `values` (z slowest, then y, then x; `dims` = (nx, ny, nz)) at
/// `level`: voxels at or above the level are inside.
pub fn isosurface(values: &[f32], dims: [usize; 3], level: f64) -> Result<IndexMesh> {
    let [nx, ny, nz] = dims;
    if values.len() != nx * ny * nz {
        return Err(CoreError::new(format!(
            "values must hold {nx} x {ny} x {nz} = {} voxels, got {}",
            nx * ny * nz,
            values.len()
        )));
    }
    if !level.is_finite() {
        return Err(CoreError::new(format!("level must be finite, got {level}")));
    }
    // one bit per voxel, inside or not, row by row of x (64 to a word), made in parallel with the
    // check that every value is finite
    let words = nx.div_ceil(64);
    let planes: Vec<std::result::Result<Vec<u64>, usize>> = (0..nz)
        .into_par_iter()
        .map(|z| {
            let mut bits = vec![0u64; ny * words];
            for y in 0..ny {
                let start = (z * ny + y) * nx;
                for (x, &v) in values[start..start + nx].iter().enumerate() {
                    if !v.is_finite() {
                        return Err(start + x);
                    }
                    bits[y * words + x / 64] |= ((v as f64 >= level) as u64) << (x % 64);
                }
            }
            Ok(bits)
        })
        .collect();
    let mut inside_bits = Vec::with_capacity(nz * ny * words);
    for p in planes {
        match p {
            Ok(b) => inside_bits.extend(b),
            Err(i) => {
                return Err(CoreError::new(format!(
                    "values must be finite; a non-finite value {} at voxel {i}",
                    values[i]
                )))
            }
        }
    }
    let mut mesh = IndexMesh { vertices: Vec::new(), faces: Vec::new() };
    if nx < 2 || ny < 2 || nz < 2 {
        return Ok(mesh);
    }
    // each row of cells (one z) on its own, in parallel; then the rows in order, a vertex met
    // again (on the plane two rows share) taking the number it got first: the numbering, and
    // so the bits, of one pass over the cells in order, whatever the threads
    let rows: Vec<Row> = (0..nz - 1)
        .into_par_iter()
        .map_init(|| vec![u32::MAX; 2 * nx * ny * 7], |slots, z| row(values, &inside_bits, dims, level, z, slots))
        .collect();
    let mut global: FastMap<(u64, u64), u32> = FastMap::default();
    let mut local = Vec::new();
    for r in rows {
        local.clear();
        for (key, v) in r.keys.iter().zip(&r.vertices) {
            let next = mesh.vertices.len() as u32;
            let id = *global.entry(*key).or_insert_with(|| {
                mesh.vertices.push(*v);
                next
            });
            local.push(id);
        }
        mesh.faces.extend(r.faces.iter().map(|t| t.map(|i| local[i as usize])));
    }
    Ok(mesh)
}

/// One row of cells' vertices (each with its edge's key: the two voxel indices) in the order
/// first met, and faces numbering them.
struct Row {
    keys: Vec<(u64, u64)>,
    vertices: Vec<[f64; 3]>,
    faces: Vec<[u32; 3]>,
}

/// `slots` (2 nx ny 7 entries, all u32::MAX, and left so): the vertex on each edge of the row,
/// by its lower voxel (x, y and z or z + 1) and its direction (the upper voxel's offset, one of
/// the seven in {0, 1}^3: every edge of the six tetrahedra runs so).
fn row(values: &[f32], inside_bits: &[u64], dims: [usize; 3], level: f64, z: usize, slots: &mut [u32]) -> Row {
    let [nx, ny, _] = dims;
    let words = nx.div_ceil(64);
    let bits = |y: usize, z: usize, w: usize| inside_bits[(z * ny + y) * words + w];
    let index = |x: usize, y: usize, z: usize| (z * ny + y) * nx + x;
    let inside = |v: f32| v as f64 >= level;
    let mut out = Row { keys: Vec::new(), vertices: Vec::new(), faces: Vec::new() };
    let mut touched: Vec<usize> = Vec::new();
    for y in 0..ny - 1 {
        // the cells whose eight corners are not all alike, 64 at a time: a cell at x is mixed
        // when some corner row has a 1 at x or x + 1 and not every one has 1s at both
        let mut mixed = Vec::with_capacity(words);
        for w in 0..words {
            let r = [bits(y, z, w), bits(y + 1, z, w), bits(y, z + 1, w), bits(y + 1, z + 1, w)];
            let next = |k: usize| {
                if w + 1 < words {
                    r[k] >> 1 | bits([y, y + 1, y, y + 1][k], [z, z, z + 1, z + 1][k], w + 1) << 63
                } else {
                    r[k] >> 1
                }
            };
            let any = r[0] | r[1] | r[2] | r[3] | next(0) | next(1) | next(2) | next(3);
            let all = r[0] & r[1] & r[2] & r[3] & next(0) & next(1) & next(2) & next(3);
            mixed.push(any & !all);
        }
        for x in (0..nx - 1).filter(|&x| mixed[x / 64] >> (x % 64) & 1 == 1) {
            let corner: [usize; 8] = std::array::from_fn(|c| index(x + (c & 1), y + (c >> 1 & 1), z + (c >> 2 & 1)));
            let value: [f32; 8] = corner.map(|i| values[i]);
            let ins: [bool; 8] = value.map(inside);
            let at = |c: usize| [(x + (c & 1)) as f64, (y + (c >> 1 & 1)) as f64, (z + (c >> 2 & 1)) as f64];
            // the vertex on the edge between corners p (inside) and q (outside)
            let mut vertex = |p: usize, q: usize| -> u32 {
                let (a, b) = if corner[p] < corner[q] { (p, q) } else { (q, p) };
                let slot = (((a >> 2) * ny + y + (a >> 1 & 1)) * nx + x + (a & 1)) * 7 + (b ^ a) - 1;
                if slots[slot] != u32::MAX {
                    return slots[slot];
                }
                let next = out.vertices.len() as u32;
                let (fa, fb) = (value[a] as f64, value[b] as f64);
                // fa and fb lie on either side of the level: t in [0, 1]
                let t = ((level - fa) / (fb - fa)).clamp(0.0, 1.0);
                let (pa, pb) = (at(a), at(b));
                out.vertices.push(std::array::from_fn(|k| pa[k] + t * (pb[k] - pa[k])));
                out.keys.push((corner[a] as u64, corner[b] as u64));
                slots[slot] = next;
                touched.push(slot);
                next
            };
            // at most two triangles per tetrahedron
            let mut cut: [([u32; 3], usize, usize); 12] = [([0; 3], 0, 0); 12];
            let mut n_cut = 0;
            for tet in TETRAHEDRA {
                let (mut inner, mut outer) = ([0usize; 4], [0usize; 4]);
                let (mut ni, mut no) = (0, 0);
                for c in tet {
                    if ins[c] {
                        inner[ni] = c;
                        ni += 1;
                    } else {
                        outer[no] = c;
                        no += 1;
                    }
                }
                match (ni, no) {
                    (1, 3) => {
                        cut[n_cut] = (
                            [vertex(inner[0], outer[0]), vertex(inner[0], outer[1]), vertex(inner[0], outer[2])],
                            inner[0],
                            outer[0],
                        );
                        n_cut += 1;
                    }
                    (3, 1) => {
                        cut[n_cut] = (
                            [vertex(inner[0], outer[0]), vertex(inner[1], outer[0]), vertex(inner[2], outer[0])],
                            inner[0],
                            outer[0],
                        );
                        n_cut += 1;
                    }
                    (2, 2) => {
                        let (a, b, c, d) = (
                            vertex(inner[0], outer[0]),
                            vertex(inner[0], outer[1]),
                            vertex(inner[1], outer[1]),
                            vertex(inner[1], outer[0]),
                        );
                        // the quad a-b-c-d (around the cut), as two triangles
                        cut[n_cut] = ([a, b, c], inner[0], outer[0]);
                        cut[n_cut + 1] = ([a, c, d], inner[0], outer[0]);
                        n_cut += 2;
                    }
                    _ => {}
                }
            }
            for &(mut t, inner, outer) in &cut[..n_cut] {
                // wind it to face the outside corner (away from the inside one)
                let [p, q, r] = t.map(|i| out.vertices[i as usize]);
                let n = cross(sub(q, p), sub(r, p));
                if dot(n, sub(at(outer), at(inner))) < 0.0 {
                    t.swap(1, 2);
                }
                if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
                    out.faces.push(t);
                }
            }
        }
    }
    for s in touched {
        slots[s] = u32::MAX;
    }
    out
}

/// The faces of the connected piece (triangles joined through shared vertices) with the most
/// triangles, the first such piece on ties (pieces numbered by their first triangle), in
/// their order.
pub fn largest_piece(n_vertices: usize, faces: &[[u32; 3]]) -> Result<Vec<u32>> {
    if let Some(i) = faces.iter().position(|f| f.iter().any(|&v| v as usize >= n_vertices)) {
        return Err(CoreError::new(format!("faces index vertices 0..{n_vertices}, got {:?} at index {i}", faces[i])));
    }
    // union-find over the vertices, each triangle joining its three
    let mut parent: Vec<u32> = (0..n_vertices as u32).collect();
    fn root(parent: &mut [u32], mut v: u32) -> u32 {
        while parent[v as usize] != v {
            parent[v as usize] = parent[parent[v as usize] as usize];
            v = parent[v as usize];
        }
        v
    }
    for f in faces {
        let mut a = root(&mut parent, f[0]);
        for &v in &f[1..] {
            let b = root(&mut parent, v);
            if a != b {
                let (lo, hi) = (a.min(b), a.max(b));
                parent[hi as usize] = lo;
                a = lo;
            }
        }
    }
    let piece: Vec<u32> = faces.iter().map(|f| root(&mut parent, f[0])).collect();
    // count per piece, the first piece (by its first triangle) winning ties
    let mut count: FastMap<u32, (usize, usize)> = FastMap::default();
    for (i, &p) in piece.iter().enumerate() {
        count.entry(p).or_insert((0, i)).0 += 1;
    }
    let Some((&best, _)) = count.iter().max_by(|a, b| a.1 .0.cmp(&b.1 .0).then(b.1 .1.cmp(&a.1 .1))) else {
        return Ok(Vec::new());
    };
    Ok((0..faces.len() as u32).filter(|&i| piece[i as usize] == best).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ellipsoid(n: usize, r: [f64; 3]) -> Vec<f32> {
        let c = (n - 1) as f64 / 2.0;
        (0..n * n * n)
            .map(|i| {
                let (x, y, z) = ((i % n) as f64 - c, ((i / n) % n) as f64 - c, (i / (n * n)) as f64 - c);
                (1.0 - ((x / r[0]).powi(2) + (y / r[1]).powi(2) + (z / r[2]).powi(2))) as f32
            })
            .collect()
    }

    #[test]
    fn an_ellipsoid_gives_a_closed_outward_mesh_of_its_volume() {
        let (n, r) = (40, [14.0, 11.0, 8.0]);
        let m = isosurface(&ellipsoid(n, r), [n, n, n], 0.0).unwrap();
        // every edge in two triangles, once each way: closed and consistently wound
        let mut edges: std::collections::HashMap<(u32, u32), i32> = std::collections::HashMap::new();
        for f in &m.faces {
            for k in 0..3 {
                *edges.entry((f[k], f[(k + 1) % 3])).or_default() += 1;
            }
        }
        assert!(
            edges.iter().all(|(&(a, b), &c)| c == 1 && edges.get(&(b, a)) == Some(&1)),
            "not closed or not consistently wound"
        );
        // outward: the divergence theorem gives the enclosed volume, positive
        let volume: f64 = m
            .faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| m.vertices[i as usize]);
                dot(a, cross(b, c)) / 6.0
            })
            .sum();
        let want = 4.0 / 3.0 * std::f64::consts::PI * r[0] * r[1] * r[2];
        assert!((volume - want).abs() < 0.02 * want, "volume {volume} vs {want}");
        // vertices on the ellipsoid (the field is quadratic: linear interpolation is close)
        let c = (n - 1) as f64 / 2.0;
        for v in &m.vertices {
            let g = ((v[0] - c) / r[0]).powi(2) + ((v[1] - c) / r[1]).powi(2) + ((v[2] - c) / r[2]).powi(2);
            assert!((g.sqrt() - 1.0).abs() < 0.02, "{v:?} off the ellipsoid ({g})");
        }
    }

    /// The mesh's directed edges, each counted: closed and consistently wound when every edge
    /// is there once each way.
    fn closed(m: &IndexMesh) -> bool {
        let mut edges: std::collections::HashMap<(u32, u32), i32> = std::collections::HashMap::new();
        for f in &m.faces {
            for k in 0..3 {
                *edges.entry((f[k], f[(k + 1) % 3])).or_default() += 1;
            }
        }
        edges.iter().all(|(&(a, b), &c)| c == 1 && edges.get(&(b, a)) == Some(&1))
    }

    #[test]
    fn noise_across_word_and_row_boundaries_gives_a_closed_mesh_with_every_mixed_cell_cut() {
        // white noise (many small pieces) inside a border of outside voxels, x wider than one
        // 64-bit word and not a multiple of it: a cell the bit test skipped wrongly would
        // leave a hole
        let [nx, ny, nz] = [131, 9, 7];
        let mut s = 7u64;
        let values: Vec<f32> = (0..nx * ny * nz)
            .map(|i| {
                let (x, y, z) = (i % nx, i / nx % ny, i / (nx * ny));
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let border = x == 0 || y == 0 || z == 0 || x == nx - 1 || y == ny - 1 || z == nz - 1;
                if border {
                    -1.0
                } else {
                    ((s >> 11) as f64 / (1u64 << 53) as f64) as f32
                }
            })
            .collect();
        let m = isosurface(&values, [nx, ny, nz], 0.5).unwrap();
        assert!(m.faces.len() > 1000 && closed(&m));
        // every cell with corners on both sides has a vertex on one of its edges
        let index = |x: usize, y: usize, z: usize| (z * ny + y) * nx + x;
        for z in 0..nz - 1 {
            for y in 0..ny - 1 {
                for x in 0..nx - 1 {
                    let ins: Vec<bool> =
                        (0..8).map(|c| values[index(x + (c & 1), y + (c >> 1 & 1), z + (c >> 2 & 1))] >= 0.5).collect();
                    if ins.iter().any(|&b| b) && !ins.iter().all(|&b| b) {
                        let near = m
                            .vertices
                            .iter()
                            .any(|v| (0..3).all(|k| v[k] >= [x, y, z][k] as f64 && v[k] <= [x, y, z][k] as f64 + 1.0));
                        assert!(near, "cell {x} {y} {z} has no vertex");
                    }
                }
            }
        }
    }

    #[test]
    fn nothing_or_everything_inside_gives_no_surface_and_bad_input_is_refused() {
        assert!(isosurface(&[0.0; 27], [3, 3, 3], 0.5).unwrap().faces.is_empty());
        assert!(isosurface(&[1.0; 27], [3, 3, 3], 0.5).unwrap().faces.is_empty());
        assert!(isosurface(&[1.0; 26], [3, 3, 3], 0.5).is_err());
        assert!(isosurface(&[1.0; 27], [3, 3, 3], f64::NAN).is_err());
        let mut bad = [0.0f32; 27];
        bad[4] = f32::NAN;
        assert!(isosurface(&bad, [3, 3, 3], 0.5).is_err());
        // one voxel inside: a closed octahedron-like cell around it
        let mut v = [0.0f32; 27];
        v[13] = 1.0;
        let m = isosurface(&v, [3, 3, 3], 0.5).unwrap();
        assert!(!m.faces.is_empty() && m.vertices.iter().all(|p| p.iter().all(|&c| (0.5..=1.5).contains(&c))));
    }
}
