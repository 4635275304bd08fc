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

/// The corners of a cell (bit 0: +x, bit 1: +y, bit 2: +z) of its six tetrahedra, each
/// (0, 7, a, b) with a, b consecutive around the diagonal.
const TETRAHEDRA: [[usize; 4]; 6] = [[0, 7, 1, 3], [0, 7, 3, 2], [0, 7, 2, 6], [0, 7, 6, 4], [0, 7, 4, 5], [0, 7, 5, 1]];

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
        return Err(CoreError::new(format!("values must hold {nx} x {ny} x {nz} = {} voxels, got {}", nx * ny * nz, values.len())));
    }
    if !level.is_finite() {
        return Err(CoreError::new(format!("level must be finite, got {level}")));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(CoreError::new(format!("values must be finite, got {} at voxel {i}", values[i])));
    }
    let mut mesh = IndexMesh { vertices: Vec::new(), faces: Vec::new() };
    if nx < 2 || ny < 2 || nz < 2 {
        return Ok(mesh);
    }
    let index = |x: usize, y: usize, z: usize| (z * ny + y) * nx + x;
    let inside = |v: f32| v as f64 >= level;
    let mut on_edge: FastMap<(u64, u64), u32> = FastMap::default();
    for z in 0..nz - 1 {
        for y in 0..ny - 1 {
            for x in 0..nx - 1 {
                let corner: [usize; 8] = std::array::from_fn(|c| index(x + (c & 1), y + (c >> 1 & 1), z + (c >> 2 & 1)));
                let value: [f32; 8] = corner.map(|i| values[i]);
                let ins: [bool; 8] = value.map(inside);
                if ins.iter().all(|&b| b) || ins.iter().all(|&b| !b) {
                    continue;
                }
                let at = |c: usize| [(x + (c & 1)) as f64, (y + (c >> 1 & 1)) as f64, (z + (c >> 2 & 1)) as f64];
                // the vertex on the edge between corners p (inside) and q (outside)
                let mut vertex = |p: usize, q: usize| -> u32 {
                    let key = (corner[p].min(corner[q]) as u64, corner[p].max(corner[q]) as u64);
                    let next = mesh.vertices.len() as u32;
                    *on_edge.entry(key).or_insert_with(|| {
                        let (a, b) = if corner[p] < corner[q] { (p, q) } else { (q, p) };
                        let (fa, fb) = (value[a] as f64, value[b] as f64);
                        // fa and fb lie on either side of the level: t in [0, 1]
                        let t = ((level - fa) / (fb - fa)).clamp(0.0, 1.0);
                        let (pa, pb) = (at(a), at(b));
                        mesh.vertices.push(std::array::from_fn(|k| pa[k] + t * (pb[k] - pa[k])));
                        next
                    })
                };
                let mut cut: Vec<([u32; 3], usize, usize)> = Vec::new();
                for tet in TETRAHEDRA {
                    let inner: Vec<usize> = tet.iter().copied().filter(|&c| ins[c]).collect();
                    let outer: Vec<usize> = tet.iter().copied().filter(|&c| !ins[c]).collect();
                    match (inner.len(), outer.len()) {
                        (1, 3) => cut.push(([vertex(inner[0], outer[0]), vertex(inner[0], outer[1]), vertex(inner[0], outer[2])], inner[0], outer[0])),
                        (3, 1) => cut.push(([vertex(inner[0], outer[0]), vertex(inner[1], outer[0]), vertex(inner[2], outer[0])], inner[0], outer[0])),
                        (2, 2) => {
                            let (a, b, c, d) = (vertex(inner[0], outer[0]), vertex(inner[0], outer[1]), vertex(inner[1], outer[1]), vertex(inner[1], outer[0]));
                            // the quad a-b-c-d (around the cut), as two triangles
                            cut.push(([a, b, c], inner[0], outer[0]));
                            cut.push(([a, c, d], inner[0], outer[0]));
                        }
                        _ => {}
                    }
                }
                for (mut t, inner, outer) in cut {
                    // wind it to face the outside corner (away from the inside one)
                    let [p, q, r] = t.map(|i| mesh.vertices[i as usize]);
                    let n = cross(sub(q, p), sub(r, p));
                    if dot(n, sub(at(outer), at(inner))) < 0.0 {
                        t.swap(1, 2);
                    }
                    if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
                        mesh.faces.push(t);
                    }
                }
            }
        }
    }
    Ok(mesh)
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
        assert!(edges.iter().all(|(&(a, b), &c)| c == 1 && edges.get(&(b, a)) == Some(&1)), "not closed or not consistently wound");
        // outward: the divergence theorem gives the enclosed volume, positive
        let volume: f64 = m.faces.iter().map(|f| {
            let [a, b, c] = f.map(|i| m.vertices[i as usize]);
            dot(a, cross(b, c)) / 6.0
        }).sum();
        let want = 4.0 / 3.0 * std::f64::consts::PI * r[0] * r[1] * r[2];
        assert!((volume - want).abs() < 0.02 * want, "volume {volume} vs {want}");
        // vertices on the ellipsoid (the field is quadratic: linear interpolation is close)
        let c = (n - 1) as f64 / 2.0;
        for v in &m.vertices {
            let g = ((v[0] - c) / r[0]).powi(2) + ((v[1] - c) / r[1]).powi(2) + ((v[2] - c) / r[2]).powi(2);
            assert!((g.sqrt() - 1.0).abs() < 0.02, "{v:?} off the ellipsoid ({g})");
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
