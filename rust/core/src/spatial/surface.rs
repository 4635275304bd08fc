//! A bone surface model over a triangle mesh: exact closest points on the surface (a parry
//! BVH over the triangles), with the triangle, the feature the projection fell on (face, edge
//! or vertex) and that feature's normal: the face normal, or the angle-weighted pseudo-normal
//! of an edge or vertex (Bærentzen and Aanæs), which also gives the sign of the distance.
//!
//! A kd-tree (kiddo) over the distinct vertex positions gives the nearest vertex and its
//! pseudo-normal: the faster, approximate correspondence.
//!
//! Vertices at exactly the same position count as one for the normals (STL files repeat each
//! vertex for every triangle). Triangles of zero area are left out of the queries and counted.

use crate::error::{CoreError, Result};
use parry3d_f64::math::Vector;
use parry3d_f64::query::{PointQueryWithLocation, Ray, RayCast, RayCullingMode};
use parry3d_f64::shape::{TriMesh, TriMeshFlags, TrianglePointLocation};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use std::collections::HashMap;

/// Where on its triangle a closest point lies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Feature {
    Face = 0,
    Edge = 1,
    Vertex = 2,
}

/// Triangles meeting at a vertex at a larger angle than this are a crease: they do not share
/// a smooth normal there.
const CREASE: f64 = 30.0 * std::f64::consts::PI / 180.0;

/// The closest point on the surface to a query point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Closest {
    pub point: [f64; 3],
    /// distance from the query, negative behind the surface (against the feature's normal)
    pub signed_distance: f64,
    /// the triangle, as numbered in the input faces
    pub triangle: u32,
    pub feature: Feature,
    /// unit normal of the feature (outward for consistently wound, closed meshes)
    pub normal: [f64; 3],
    /// the triangle's corner normals (angle-weighted normals of the triangles at each corner
    /// within the crease angle of this one) interpolated at the point (barycentric),
    /// normalised: the normal of the smooth surface the mesh samples
    pub smooth_normal: [f64; 3],
}

/// Where a ray first meets the surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// distance along the (unit) direction from the origin, mm
    pub distance: f64,
    pub point: [f64; 3],
    /// the triangle, as numbered in the input faces
    pub triangle: u32,
    /// unit face normal of that triangle
    pub normal: [f64; 3],
    /// whether the ray met the triangle's front (it travels against the normal)
    pub front: bool,
}

/// The nearest vertex of the model to a query point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NearestVertex {
    /// an input vertex at that position (the first one given)
    pub vertex: u32,
    pub point: [f64; 3],
    pub distance: f64,
    /// the vertex's angle-weighted pseudo-normal (zero for a vertex of no triangle)
    pub normal: [f64; 3],
}

pub struct SurfaceModel {
    /// the triangles (None for a point cloud)
    mesh: Option<TriMesh>,
    /// distinct vertex positions, and for each the first input vertex there
    tree: ImmutableKdTree<f64, 3>,
    positions: Vec<[f64; 3]>,
    first_vertex: Vec<u32>,
    /// input triangle of each triangle in `mesh`
    ids: Vec<u32>,
    /// per input triangle: unit face normal, and the pseudo-normals of its edges AB, BC, CA
    face_normals: Vec<[f64; 3]>,
    edge_normals: Vec<[[f64; 3]; 3]>,
    /// per input vertex: the angle-weighted pseudo-normal of its position
    vertex_normals: Vec<[f64; 3]>,
    /// per input triangle and corner: the normal the smooth surface has there (see `new`)
    corner_normals: Vec<[[f64; 3]; 3]>,
    degenerate: usize,
    n_vertices: usize,
}

type V = [f64; 3];

fn sub(a: V, b: V) -> V {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: V, b: V) -> V {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn dot(a: V, b: V) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: V) -> f64 {
    dot(a, a).sqrt()
}
fn unit(a: V) -> V {
    let n = norm(a);
    if n > 0.0 {
        [a[0] / n, a[1] / n, a[2] / n]
    } else {
        [0.0; 3]
    }
}
fn add_scaled(acc: &mut V, v: V, s: f64) {
    for k in 0..3 {
        acc[k] += v[k] * s;
    }
}

/// One id per distinct position (+0 and -0 alike), and how many there are.
fn merge_positions(vertices: &[V]) -> (Vec<u32>, usize) {
    let mut position_id: HashMap<[u64; 3], u32> = HashMap::new();
    let merged = vertices
        .iter()
        .map(|v| {
            let key = v.map(|c| if c == 0.0 { 0 } else { c.to_bits() });
            let next = position_id.len() as u32;
            *position_id.entry(key).or_insert(next)
        })
        .collect();
    (merged, position_id.len())
}

/// The distinct positions, the first input vertex at each, and a kd-tree over them.
fn vertex_tree(vertices: &[V], merged: &[u32], distinct: usize) -> Result<(Vec<V>, Vec<u32>, ImmutableKdTree<f64, 3>)> {
    let mut first_vertex = vec![u32::MAX; distinct];
    for (i, &m) in merged.iter().enumerate().rev() {
        first_vertex[m as usize] = i as u32;
    }
    let positions: Vec<V> = first_vertex.iter().map(|&i| vertices[i as usize]).collect();
    let tree = ImmutableKdTree::new_from_slice(&positions).map_err(|e| CoreError::new(format!("cannot build the vertex tree: {e:?}")))?;
    Ok((positions, first_vertex, tree))
}

impl SurfaceModel {
    /// Builds the model from vertices and triangles (indices into `vertices`).
    pub fn new(vertices: &[V], faces: &[[u32; 3]]) -> Result<Self> {
        if let Some(i) = vertices.iter().position(|v| !v.iter().all(|c| c.is_finite())) {
            return Err(CoreError::new(format!("vertices must be finite, got {:?} at index {i}", vertices[i])));
        }
        if let Some(i) = faces.iter().position(|f| f.iter().any(|&k| k as usize >= vertices.len())) {
            return Err(CoreError::new(format!("faces index vertices 0..{}, got {:?} at index {i}", vertices.len(), faces[i])));
        }
        // one id per distinct position, for the normals
        let (merged, distinct) = merge_positions(vertices);
        let mut face_normals = vec![[0.0; 3]; faces.len()];
        let mut by_position = vec![[0.0; 3]; distinct];
        // the triangles at each position, with their angle there
        let mut around: Vec<Vec<(u32, f64)>> = vec![Vec::new(); distinct];
        let mut edges: HashMap<(u32, u32), V> = HashMap::new();
        let mut kept = Vec::new();
        for (t, f) in faces.iter().enumerate() {
            let p = f.map(|k| vertices[k as usize]);
            let n = cross(sub(p[1], p[0]), sub(p[2], p[0]));
            let m = f.map(|k| merged[k as usize]);
            if norm(n) == 0.0 || m[0] == m[1] || m[1] == m[2] || m[0] == m[2] {
                continue;
            }
            kept.push(t as u32);
            let n = unit(n);
            face_normals[t] = n;
            for k in 0..3 {
                // the angle at corner k weights the face normal into the vertex pseudo-normal
                let (a, b) = (unit(sub(p[(k + 1) % 3], p[k])), unit(sub(p[(k + 2) % 3], p[k])));
                let angle = dot(a, b).clamp(-1.0, 1.0).acos();
                add_scaled(&mut by_position[m[k] as usize], n, angle);
                around[m[k] as usize].push((t as u32, angle));
                let e = (m[k].min(m[(k + 1) % 3]), m[k].max(m[(k + 1) % 3]));
                add_scaled(edges.entry(e).or_insert([0.0; 3]), n, 1.0);
            }
        }
        if kept.is_empty() {
            return Err(CoreError::new(format!("the mesh has no triangle of positive area ({} faces given)", faces.len())));
        }
        let edge_normals = faces
            .iter()
            .map(|f| {
                let m = f.map(|k| merged[k as usize]);
                std::array::from_fn(|k| unit(*edges.get(&(m[k].min(m[(k + 1) % 3]), m[k].max(m[(k + 1) % 3]))).unwrap_or(&[0.0; 3])))
            })
            .collect();
        let vertex_normals = merged.iter().map(|&m| unit(by_position[m as usize])).collect();
        // each corner's normal for the smooth surface: the angle-weighted normals of the
        // triangles there within the crease angle of this one's (so that a box's flat faces
        // stay flat, while a smooth bone's normals vary smoothly across its triangles)
        let cos_crease = CREASE.cos();
        let corner_normals = faces
            .iter()
            .enumerate()
            .map(|(t, f)| {
                std::array::from_fn(|k| {
                    let mut n = [0.0; 3];
                    for &(u, angle) in &around[merged[f[k] as usize] as usize] {
                        if dot(face_normals[u as usize], face_normals[t]) >= cos_crease {
                            add_scaled(&mut n, face_normals[u as usize], angle);
                        }
                    }
                    unit(n)
                })
            })
            .collect();
        let (positions, first_vertex, tree) = vertex_tree(vertices, &merged, distinct)?;
        let points: Vec<Vector> = vertices.iter().map(|v| Vector::new(v[0], v[1], v[2])).collect();
        let indices: Vec<[u32; 3]> = kept.iter().map(|&t| faces[t as usize]).collect();
        let mesh = TriMesh::with_flags(points, indices, TriMeshFlags::empty()).map_err(|e| CoreError::new(format!("cannot build the surface: {e:?}")))?;
        Ok(SurfaceModel {
            mesh: Some(mesh),
            tree,
            positions,
            first_vertex,
            degenerate: faces.len() - kept.len(),
            ids: kept,
            face_normals,
            edge_normals,
            vertex_normals,
            corner_normals,
            n_vertices: vertices.len(),
        })
    }

    /// A model of a plain point cloud with normals (e.g. a reconstructed surface): only the
    /// nearest-point queries (`nearest_vertex`) and ICP by nearest point; no triangles, so no
    /// closest points on a surface and no ray casts. Normals are made unit; points at the same
    /// position count as one (the first one's normal).
    pub fn from_points(points: &[V], normals: &[V]) -> Result<Self> {
        if points.is_empty() {
            return Err(CoreError::new("the point cloud is empty"));
        }
        if normals.len() != points.len() {
            return Err(CoreError::new(format!("normals must pair up with the points ({}), got {}", points.len(), normals.len())));
        }
        if let Some(i) = points.iter().position(|v| !v.iter().all(|c| c.is_finite())) {
            return Err(CoreError::new(format!("points must be finite, got {:?} at index {i}", points[i])));
        }
        if let Some(i) = normals.iter().position(|n| !(n.iter().all(|c| c.is_finite()) && norm(*n) > 0.0)) {
            return Err(CoreError::new(format!("normals must be finite and not zero, got {:?} at index {i}", normals[i])));
        }
        let (merged, distinct) = merge_positions(points);
        let (positions, first_vertex, tree) = vertex_tree(points, &merged, distinct)?;
        // every point takes the normal of the first point at its position
        let vertex_normals = merged.iter().map(|&m| unit(normals[first_vertex[m as usize] as usize])).collect();
        Ok(SurfaceModel {
            mesh: None,
            tree,
            positions,
            first_vertex,
            degenerate: 0,
            ids: Vec::new(),
            face_normals: Vec::new(),
            edge_normals: Vec::new(),
            vertex_normals,
            corner_normals: Vec::new(),
            n_vertices: points.len(),
        })
    }

    /// Whether the model has triangles (false for a point cloud).
    pub fn has_surface(&self) -> bool {
        self.mesh.is_some()
    }

    /// Triangles left out because they have no area.
    pub fn degenerate_triangles(&self) -> usize {
        self.degenerate
    }

    pub fn n_triangles(&self) -> usize {
        self.face_normals.len()
    }

    pub fn n_vertices(&self) -> usize {
        self.n_vertices
    }

    /// The closest point on the surface to `p` within `max_distance`, or None (also for a
    /// non-finite `p`).
    pub fn closest(&self, p: V, max_distance: f64) -> Option<Closest> {
        if !p.iter().all(|c| c.is_finite()) {
            return None;
        }
        let q = Vector::new(p[0], p[1], p[2]);
        let mesh = self.mesh.as_ref()?;
        let (proj, (part, location)) = mesh.project_local_point_and_get_location_with_max_dist(q, false, max_distance)?;
        let t = self.ids[part as usize] as usize;
        let idx = mesh.indices()[part as usize];
        let (feature, normal) = match location {
            TrianglePointLocation::OnVertex(k) => (Feature::Vertex, self.vertex_normals[idx[k as usize] as usize]),
            // parry's edges: 0 = AB, 1 = BC, 2 = AC (our CA)
            TrianglePointLocation::OnEdge(k, _) => (Feature::Edge, self.edge_normals[t][k as usize]),
            _ => (Feature::Face, self.face_normals[t]),
        };
        let point = [proj.point.x, proj.point.y, proj.point.z];
        let d = sub(p, point);
        let distance = norm(d);
        if distance > max_distance {
            return None;
        }
        let signed_distance = if dot(d, normal) < 0.0 { -distance } else { distance };
        let smooth_normal = self.interpolated_normal(t, idx, point);
        Some(Closest { point, signed_distance, triangle: t as u32, feature, normal, smooth_normal })
    }

    /// The corner normals of triangle `t` (vertices `idx`) interpolated at `point` (on it).
    fn interpolated_normal(&self, t: usize, idx: [u32; 3], point: V) -> V {
        let vertices = self.mesh.as_ref().map_or(&[][..], |m| m.vertices());
        let p = idx.map(|k| {
            let v = vertices[k as usize];
            [v.x, v.y, v.z]
        });
        let (e0, e1, e2) = (sub(p[1], p[0]), sub(p[2], p[0]), sub(point, p[0]));
        let (d00, d01, d11, d20, d21) = (dot(e0, e0), dot(e0, e1), dot(e1, e1), dot(e2, e0), dot(e2, e1));
        let den = d00 * d11 - d01 * d01;
        let (v, w) = ((d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den);
        let u = 1.0 - v - w;
        let mut n = [0.0; 3];
        for (k, b) in [u, v, w].into_iter().enumerate() {
            add_scaled(&mut n, self.corner_normals[t][k], b.clamp(0.0, 1.0));
        }
        unit(n)
    }

    /// The nearest vertex to `p` within `max_distance` (kd-tree), or None (also for a
    /// non-finite `p`).
    pub fn nearest_vertex(&self, p: V, max_distance: f64) -> Option<NearestVertex> {
        if !p.iter().all(|c| c.is_finite()) {
            return None;
        }
        let found = self.tree.query(&p).nearest_one::<SquaredEuclidean<f64>>().execute();
        let k = found.item as usize;
        let point = self.positions[k];
        let distance = norm(sub(p, point));
        if distance > max_distance {
            return None;
        }
        let vertex = self.first_vertex[k];
        Some(NearestVertex { vertex, point, distance, normal: self.vertex_normals[vertex as usize] })
    }

    /// `nearest_vertex` for many points, in parallel.
    pub fn nearest_vertices(&self, points: &[V], max_distance: f64) -> Result<Vec<Option<NearestVertex>>> {
        if !(max_distance >= 0.0) {
            return Err(CoreError::new(format!("max_distance must be >= 0, got {max_distance}")));
        }
        Ok(points.par_iter().with_min_len(64).map(|&p| self.nearest_vertex(p, max_distance)).collect())
    }

    /// The first point where the ray from `origin` along `direction` (any length, not zero)
    /// meets the surface within `max_distance`; with `cull_back_faces`, triangles met from
    /// behind are passed through. None when nothing is met (also for a non-finite ray or a zero
    /// direction).
    pub fn raycast(&self, origin: V, direction: V, max_distance: f64, cull_back_faces: bool) -> Option<Hit> {
        let len = norm(direction);
        if !(origin.iter().all(|c| c.is_finite()) && len.is_finite() && len > 0.0) {
            return None;
        }
        let d = [direction[0] / len, direction[1] / len, direction[2] / len];
        let ray = Ray::new(Vector::new(origin[0], origin[1], origin[2]), Vector::new(d[0], d[1], d[2]));
        let hit = if cull_back_faces {
            self.mesh.as_ref()?.cast_local_ray_with_culling(&ray, max_distance, RayCullingMode::IgnoreBackfaces)?
        } else {
            self.mesh.as_ref()?.cast_local_ray_and_get_normal(&ray, max_distance, false)?
        };
        let t = self.ids[hit.subshape as usize];
        let normal = self.face_normals[t as usize];
        let point = [origin[0] + d[0] * hit.time_of_impact, origin[1] + d[1] * hit.time_of_impact, origin[2] + d[2] * hit.time_of_impact];
        Some(Hit { distance: hit.time_of_impact, point, triangle: t, normal, front: dot(d, normal) < 0.0 })
    }

    /// `raycast` for many rays, in parallel (the same result whatever the thread count).
    pub fn raycast_many(&self, origins: &[V], directions: &[V], max_distance: f64, cull_back_faces: bool) -> Result<Vec<Option<Hit>>> {
        self.need_surface("ray casts")?;
        if origins.len() != directions.len() {
            return Err(CoreError::new(format!("origins and directions must pair up, got {} and {}", origins.len(), directions.len())));
        }
        if !(max_distance >= 0.0) {
            return Err(CoreError::new(format!("max_distance must be >= 0, got {max_distance}")));
        }
        Ok(origins.par_iter().zip(directions).with_min_len(64).map(|(&o, &d)| self.raycast(o, d, max_distance, cull_back_faces)).collect())
    }

    /// An error for a query that needs triangles, on a point cloud.
    pub fn need_surface(&self, what: &str) -> Result<()> {
        if self.mesh.is_none() {
            return Err(CoreError::new(format!("{what} need a model with triangles; this one is a point cloud (built from points)")));
        }
        Ok(())
    }

    /// `closest` for many points, in parallel (the same result whatever the thread count).
    pub fn closest_many(&self, points: &[V], max_distance: f64) -> Result<Vec<Option<Closest>>> {
        self.need_surface("closest points on the surface")?;
        if !(max_distance >= 0.0) {
            return Err(CoreError::new(format!("max_distance must be >= 0, got {max_distance}")));
        }
        Ok(points.par_iter().with_min_len(64).map(|&p| self.closest(p, max_distance)).collect())
    }
}

impl std::fmt::Debug for SurfaceModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SurfaceModel({} vertices, {} triangles, {} degenerate)", self.n_vertices, self.face_normals.len(), self.degenerate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closest point on triangle abc by brute force over its regions (Ericson, RTCD 5.1.5).
    fn closest_on_triangle(p: V, a: V, b: V, c: V) -> V {
        let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
        let (d1, d2) = (dot(ab, ap), dot(ac, ap));
        if d1 <= 0.0 && d2 <= 0.0 {
            return a;
        }
        let bp = sub(p, b);
        let (d3, d4) = (dot(ab, bp), dot(ac, bp));
        if d3 >= 0.0 && d4 <= d3 {
            return b;
        }
        let vc = d1 * d4 - d3 * d2;
        if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
            let v = d1 / (d1 - d3);
            return [a[0] + v * ab[0], a[1] + v * ab[1], a[2] + v * ab[2]];
        }
        let cp = sub(p, c);
        let (d5, d6) = (dot(ab, cp), dot(ac, cp));
        if d6 >= 0.0 && d5 <= d6 {
            return c;
        }
        let vb = d5 * d2 - d1 * d6;
        if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
            let w = d2 / (d2 - d6);
            return [a[0] + w * ac[0], a[1] + w * ac[1], a[2] + w * ac[2]];
        }
        let va = d3 * d6 - d5 * d4;
        if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
            let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
            let bc = sub(c, b);
            return [b[0] + w * bc[0], b[1] + w * bc[1], b[2] + w * bc[2]];
        }
        let denom = 1.0 / (va + vb + vc);
        let (v, w) = (vb * denom, vc * denom);
        [a[0] + ab[0] * v + ac[0] * w, a[1] + ab[1] * v + ac[1] * w, a[2] + ab[2] * v + ac[2] * w]
    }

    /// An octahedron, each triangle with its own vertices (as in STL), wound outward, plus a
    /// degenerate triangle.
    fn octahedron() -> (Vec<V>, Vec<[u32; 3]>) {
        let p = [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]];
        let tris = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]];
        let mut v = Vec::new();
        let mut f = Vec::new();
        for t in tris {
            f.push([v.len() as u32, v.len() as u32 + 1, v.len() as u32 + 2]);
            v.extend(t.map(|k| p[k]));
        }
        f.push([0, 0, 1]);
        (v, f)
    }

    #[test]
    fn closest_points_equal_brute_force_with_the_right_feature_and_normal() {
        let (v, f) = octahedron();
        let model = SurfaceModel::new(&v, &f).unwrap();
        assert_eq!(model.degenerate_triangles(), 1);
        let mut seed = 9u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 4.0 - 2.0
        };
        let mut seen = [0usize; 3];
        for _ in 0..3000 {
            let p = [next(), next(), next()];
            let got = model.closest(p, f64::INFINITY).unwrap();
            let best = f[..8].iter().map(|t| closest_on_triangle(p, v[t[0] as usize], v[t[1] as usize], v[t[2] as usize])).map(|q| norm(sub(p, q))).fold(f64::INFINITY, f64::min);
            assert!((got.signed_distance.abs() - best).abs() < 1e-12, "{p:?}");
            // the octahedron |x| + |y| + |z| = 1: inside is behind every normal
            let inside = p.iter().map(|c| c.abs()).sum::<f64>() < 1.0;
            assert_eq!(got.signed_distance < 0.0, inside, "{p:?} {got:?}");
            assert!((norm(got.normal) - 1.0).abs() < 1e-12);
            seen[got.feature as usize] += 1;
            if got.feature == Feature::Vertex {
                // a vertex of the octahedron: its pseudo-normal is the axis through it
                let axis = unit(got.point);
                assert!(dot(axis, got.normal) > 1.0 - 1e-12, "{got:?}");
            }
            if got.feature == Feature::Edge {
                // the mean of the two face normals: along the edge's midpoint direction
                let m = unit(got.point.map(|c| if c.abs() < 1e-12 { 0.0 } else { c.signum() }));
                assert!(dot(m, got.normal) > 1.0 - 1e-12, "{got:?}");
            }
        }
        assert!(seen.iter().all(|&n| n > 50), "every feature must occur: {seen:?}");
        assert!(model.closest([5.0, 0.0, 0.0], 1.0).is_none());
        assert!(model.closest([f64::NAN, 0.0, 0.0], 1.0).is_none());
    }

    #[test]
    fn rays_meet_the_octahedron_where_they_should() {
        let (v, f) = octahedron();
        let model = SurfaceModel::new(&v, &f).unwrap();
        // from outside along -x: the face x + y + z = 1 at (0.6, 0.2, 0.2)
        let hit = model.raycast([3.0, 0.2, 0.2], [-2.0, 0.0, 0.0], f64::INFINITY, false).unwrap();
        assert!((hit.distance - 2.4).abs() < 1e-12 && (hit.point[0] - 0.6).abs() < 1e-12 && hit.front, "{hit:?}");
        assert_eq!(hit.triangle, 0);
        // from inside: the first meeting is a back face, which culling passes through
        let back = model.raycast([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], f64::INFINITY, false).unwrap();
        assert!(!back.front && (back.distance - 1.0 / 3f64.sqrt()).abs() < 1e-12, "{back:?}");
        assert!(model.raycast([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], f64::INFINITY, true).is_none());
        assert!(model.raycast([3.0, 0.2, 0.2], [-1.0, 0.0, 0.0], 1.0, false).is_none());
        assert!(model.raycast([3.0, 0.2, 0.2], [0.0, 0.0, 0.0], 10.0, false).is_none());
        assert!(model.raycast([3.0, 0.2, 0.2], [1.0, 0.0, 0.0], 10.0, false).is_none());
    }

    #[test]
    fn nearest_vertices_equal_brute_force() {
        let (v, f) = octahedron();
        let model = SurfaceModel::new(&v, &f).unwrap();
        let mut seed = 4u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 4.0 - 2.0
        };
        for _ in 0..500 {
            let p = [next(), next(), next()];
            let got = model.nearest_vertex(p, f64::INFINITY).unwrap();
            let best = v.iter().map(|q| norm(sub(p, *q))).fold(f64::INFINITY, f64::min);
            assert!((got.distance - best).abs() < 1e-12);
            assert_eq!(v[got.vertex as usize], got.point);
            // the first of the repeated vertices at that position, and the axis as its normal
            assert_eq!(v.iter().position(|q| *q == got.point).unwrap() as u32, got.vertex);
            assert!(dot(got.normal, got.point) > 1.0 - 1e-12);
        }
        assert!(model.nearest_vertex([5.0, 0.0, 0.0], 1.0).is_none());
        assert!(model.nearest_vertex([f64::INFINITY, 0.0, 0.0], 1.0).is_none());
    }

    #[test]
    fn bad_meshes_are_refused() {
        assert!(SurfaceModel::new(&[[0.0; 3]; 3], &[[0, 1, 2]]).unwrap_err().0.contains("positive area"));
        assert!(SurfaceModel::new(&[[0.0; 3]; 3], &[[0, 1, 3]]).unwrap_err().0.contains("index"));
        assert!(SurfaceModel::new(&[[f64::NAN, 0.0, 0.0]], &[]).unwrap_err().0.contains("finite"));
    }
}
