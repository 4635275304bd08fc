//! Unsigned distances to a triangle mesh and nothing else: the triangles and tree of a
//! surface model without its normals or vertex tree, for mesh-to-mesh distances where a
//! surface model's build (normals of faces, edges, corners and vertices; the kd-tree) would
//! cost more than the queries. Its distances are a surface model's `|signed_distance|` bit
//! for bit: the same triangles, tree, rule and projection.

use super::band::closest_by_tree;
use super::surface::{answers_in_order, check_mesh, merge_positions, mesh_parts, space_order, MeshParts};
use super::tree::TriangleTree;
use super::triangle::Triangle;
use crate::error::{CoreError, Result};
use crate::geometry::{dot, sub};

type V = [f64; 3];

pub struct DistanceModel {
    tris: Vec<Triangle>,
    tree: TriangleTree,
    /// distinct vertex positions (the first input vertex's order) and each vertex's
    positions: Vec<V>,
    position_ids: Vec<u32>,
    n_triangles: usize,
    degenerate: usize,
}

impl DistanceModel {
    /// The model of a mesh (the checks and errors of `SurfaceModel::new`).
    pub fn new(vertices: &[V], faces: &[[u32; 3]]) -> Result<Self> {
        check_mesh(vertices, faces)?;
        let (merged, distinct) = merge_positions(vertices);
        let MeshParts { kept, tris, tree, .. } = mesh_parts(vertices, faces)?;
        let mut positions = vec![[f64::NAN; 3]; distinct];
        let mut seen = vec![false; distinct];
        for (v, &m) in vertices.iter().zip(&merged) {
            if !seen[m as usize] {
                seen[m as usize] = true;
                positions[m as usize] = *v;
            }
        }
        Ok(DistanceModel {
            tris,
            tree,
            positions,
            position_ids: merged,
            n_triangles: faces.len(),
            degenerate: faces.len() - kept.len(),
        })
    }

    /// The distinct vertex positions and, per input vertex, its position's index among them.
    pub fn distinct_positions(&self) -> (&[V], &[u32]) {
        (&self.positions, &self.position_ids)
    }

    pub fn n_triangles(&self) -> usize {
        self.n_triangles
    }

    /// Triangles left out because they have no area.
    pub fn degenerate_triangles(&self) -> usize {
        self.degenerate
    }

    /// The distance from `p` to the surface within `max_distance`, or None (also for a
    /// non-finite `p`).
    pub fn distance(&self, p: V, max_distance: f64) -> Option<f64> {
        if !p.iter().all(|c| c.is_finite()) {
            return None;
        }
        let (_, part) = closest_by_tree(&self.tree, &self.tris, p, max_distance)?;
        let (_, point, _) = self.tris[part as usize].project(p);
        let d = sub(p, point);
        let distance = dot(d, d).sqrt();
        (distance <= max_distance).then_some(distance)
    }

    /// `distance` of many points, in parallel (NaN where None; the same whatever the threads).
    pub fn distances(&self, points: &[V], max_distance: f64) -> Result<Vec<f64>> {
        if !(max_distance >= 0.0) {
            return Err(CoreError::new(format!("max_distance must be >= 0, got {max_distance}")));
        }
        let order = space_order(points);
        answers_in_order(&order, points.len(), f64::NAN, |i| self.distance(points[i], max_distance).unwrap_or(f64::NAN))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::surface::SurfaceModel;

    #[test]
    fn distances_are_a_surface_models_bit_for_bit() {
        // a bumpy sphere, with a repeated vertex and a degenerate triangle
        let (n_lat, n_lon) = (20, 30);
        let mut v = Vec::new();
        for i in 0..=n_lat {
            for j in 0..n_lon {
                let (th, ph) = (
                    std::f64::consts::PI * i as f64 / n_lat as f64,
                    2.0 * std::f64::consts::PI * j as f64 / n_lon as f64,
                );
                let r = 5.0 + 0.3 * (3.0 * ph).sin() * th.sin();
                v.push([r * th.sin() * ph.cos(), r * th.sin() * ph.sin(), r * th.cos()]);
            }
        }
        let mut f = Vec::new();
        for i in 0..n_lat {
            for j in 0..n_lon {
                let (a, b, c, d) = (
                    i * n_lon + j,
                    i * n_lon + (j + 1) % n_lon,
                    (i + 1) * n_lon + j,
                    (i + 1) * n_lon + (j + 1) % n_lon,
                );
                f.push([a as u32, c as u32, b as u32]);
                f.push([b as u32, c as u32, d as u32]);
            }
        }
        let model = SurfaceModel::new(&v, &f).unwrap();
        let light = DistanceModel::new(&v, &f).unwrap();
        assert_eq!(light.degenerate_triangles(), model.degenerate_triangles());
        assert_eq!(light.distinct_positions().0, model.distinct_positions().0);
        assert_eq!(light.distinct_positions().1, model.distinct_positions().1);
        let mut s = 3u64;
        let mut r = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let q: Vec<V> = (0..6000)
            .map(|_| [r() * 16.0 - 8.0, r() * 16.0 - 8.0, r() * 16.0 - 8.0])
            .chain(v.iter().copied())
            .collect();
        for max in [f64::INFINITY, 1.0] {
            let ours = light.distances(&q, max).unwrap();
            let theirs = model.closest_many(&q, max, false).unwrap();
            for (a, b) in ours.iter().zip(&theirs) {
                match b {
                    Some(c) => assert_eq!(a.to_bits(), c.signed_distance.abs().to_bits()),
                    None => assert!(a.is_nan()),
                }
            }
        }
        assert!(DistanceModel::new(&v, &[[0, 0, 1]]).is_err());
        assert!(DistanceModel::new(&[[f64::NAN, 0.0, 0.0]], &[]).is_err());
    }
}
