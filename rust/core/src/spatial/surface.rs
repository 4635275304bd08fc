//! A bone surface model over a triangle mesh: exact closest points on the surface (from the
//! narrow band of `band`, or the bounding-box tree of `tree`; the same bits), with the
//! triangle, the feature the projection fell on (face, edge or vertex) and that feature's
//! normal: the face normal, or the angle-weighted pseudo-normal of an edge or vertex (Bærentzen
//! and Aanæs), which also gives the sign of the distance.
//!
//! A kd-tree (kiddo) over the distinct vertex positions, made on the first such query, gives
//! the nearest vertex and its pseudo-normal: the faster, approximate correspondence.
//!
//! Vertices at exactly the same position count as one for the normals (STL files repeat each
//! vertex for every triangle). Triangles of zero area are left out of the queries and counted.
//! Ray casts go through parry's triangle mesh and BVH, made on the first ray cast.
//!
//! The build runs in parallel where the bits allow. It goes over the triangles along their
//! Morton curve, so that neighbours on the surface are neighbours in memory. The normals are
//! made a few triangles at a time on their first use (`normals`): every sum of normals runs
//! over the triangles at a position in triangle order, so the bits depend neither on the
//! threads nor on the order of the queries.

use super::band::{closest_by_tree, prefetch_bytes, Band, BandOptions, BandStats, Spot};
use super::normals::{add_scaled, unit, Bary, Normals, PartNormals};
use super::tree::TriangleTree;
use super::triangle::{Location, Triangle};
use crate::error::{CoreError, Result};
use crate::fast_hash::FastMap;
use crate::geometry::{cross, dot, sub};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use parry3d_f64::math::Vector;
use parry3d_f64::query::{Ray, RayCast, RayCullingMode};
use parry3d_f64::shape::{TriMesh, TriMeshFlags};
use rayon::prelude::*;
use std::sync::{Arc, OnceLock};

mod walk;

/// Where on its triangle a closest point lies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Feature {
    Face = 0,
    Edge = 1,
    Vertex = 2,
}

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

/// What a query leaves for the next one near it (`SurfaceModel::closest_hinted`): its band
/// cell, the closest triangle and the radius about the query point within which, inside
/// that cell, the triangle stays the closest; and the triangle of the point's last answer,
/// however it was found, where a walk on the surface starts (`SurfaceModel::pair_walked`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hint {
    model: u64,
    key: u64,
    part: u32,
    /// the last answer's triangle (`u32::MAX`: none)
    last: u32,
    at: V,
    clear: f64,
}

impl Default for Hint {
    fn default() -> Self {
        Hint { model: u64::MAX, key: u64::MAX, part: 0, last: u32::MAX, at: [0.0; 3], clear: 0.0 }
    }
}

/// A number no other model has had.
fn next_model_id() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

impl Hint {
    /// Whether the hint can spare a later query its search.
    pub fn holds(&self) -> bool {
        self.clear > 0.0
    }

    /// The triangle of the last answer (in its model's order; `u32::MAX`: none).
    #[inline(always)]
    pub(crate) fn last(&self) -> u32 {
        self.last
    }

    /// The triangle of the last answer for `model` (in its own order), if any.
    #[inline(always)]
    pub(crate) fn last_of(&self, model: u64) -> Option<u32> {
        (self.model == model && self.last != u32::MAX).then_some(self.last)
    }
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
    /// the triangles for ray casts (parry's, with its BVH), made on the first ray cast from
    /// `tris` (their corners as given; none for a point cloud)
    mesh: OnceLock<TriMesh>,
    /// the triangles with area, ready for the exact closest-point test (empty for a point
    /// cloud), along a Morton curve of their centres, and the tree over them
    triangle_tree: Arc<TriangleTree>,
    tris: Arc<Vec<Triangle>>,
    /// this model and band's own number (hints are honoured only by the model that made them)
    id: u64,
    /// the narrow band of cells over the surface (None: every query descends the tree)
    band: Option<Band>,
    /// a kd-tree over the distinct vertex positions (made on the first nearest-vertex query of
    /// a mesh's model), the positions and for each the first input vertex there
    tree: OnceLock<ImmutableKdTree<f64, 3>>,
    positions: Vec<[f64; 3]>,
    first_vertex: Vec<u32>,
    /// per input vertex: its distinct position (an index into `positions`)
    position_ids: Vec<u32>,
    /// input triangle of each triangle in `tris`
    ids: Vec<u32>,
    /// per input triangle: unit face normal (zero for one of no area), made on first use
    face_normals: OnceLock<Vec<[f64; 3]>>,
    /// per distinct position: its angle-weighted pseudo-normal, made on the first
    /// nearest-vertex query (a point cloud's: the normal given with its first point there)
    position_normals: OnceLock<Vec<[f64; 3]>>,
    /// per distinct position, its number among the positions of triangles with area
    /// (`u32::MAX` for none): the numbers `normals` goes by
    local: Vec<u32>,
    /// per triangle of `tris` (in its order): the normals a closest point needs, made a few
    /// triangles at a time on first use
    normals: Normals,
    /// the mean edge, beyond which from its last query a point is queried rather than walked
    /// (made on the first walk)
    walk_reach: OnceLock<f64>,
    n_faces: usize,
    degenerate: usize,
    n_vertices: usize,
}

type V = [f64; 3];

fn norm(a: V) -> f64 {
    dot(a, a).sqrt()
}

/// One id per distinct position (+0 and -0 alike), numbered in the order the positions first
/// appear, and how many there are. The vertices are split by their position into shards, each
/// merged through a map of its own on some thread (small maps: cache-resident), and numbered
/// in one pass after: the same ids whatever the threads.
pub(crate) fn merge_positions(vertices: &[V]) -> (Vec<u32>, usize) {
    const SHARD_BITS: u32 = 6;
    let key = |v: &V| v.map(|c| if c == 0.0 { 0 } else { c.to_bits() });
    // a mix of its own (the maps' hash keys their buckets and tags by other bits)
    let shard_of = |k: &[u64; 3]| {
        ((k[0] ^ k[1].rotate_left(21) ^ k[2].rotate_left(42)).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - SHARD_BITS))
            as usize
    };
    let shard: Vec<u8> = vertices.par_iter().with_min_len(4096).map(|v| shard_of(&key(v)) as u8).collect();
    let mut start = vec![0u32; (1 << SHARD_BITS) + 1];
    for &s in &shard {
        start[s as usize + 1] += 1;
    }
    for k in 1..start.len() {
        start[k] += start[k - 1];
    }
    // each shard's vertices, in input order
    let mut members = vec![0u32; vertices.len()];
    let mut filled = start.clone();
    for (i, &s) in shard.iter().enumerate() {
        members[filled[s as usize] as usize] = i as u32;
        filled[s as usize] += 1;
    }
    // in each shard, each vertex's first vertex at its position (the lowest index)
    let firsts: Vec<Vec<u32>> = start
        .par_windows(2)
        .map(|w| {
            let mine = &members[w[0] as usize..w[1] as usize];
            let mut seen: FastMap<[u64; 3], u32> = FastMap::default();
            seen.reserve(mine.len() / 4 + 16);
            mine.iter().map(|&i| *seen.entry(key(&vertices[i as usize])).or_insert(i)).collect()
        })
        .collect();
    let mut first = vec![0u32; vertices.len()];
    for (w, shard_firsts) in start.windows(2).zip(&firsts) {
        for (&i, &f) in members[w[0] as usize..w[1] as usize].iter().zip(shard_firsts) {
            first[i as usize] = f;
        }
    }
    // a position's id: how many positions appeared before its first vertex
    let mut merged = vec![0u32; vertices.len()];
    let mut next = 0u32;
    for i in 0..vertices.len() {
        let f = first[i] as usize;
        if f == i {
            merged[i] = next;
            next += 1;
        } else {
            merged[i] = merged[f];
        }
    }
    (merged, next as usize)
}

/// The distinct positions and the first input vertex at each.
fn distinct_positions(vertices: &[V], merged: &[u32], distinct: usize) -> (Vec<V>, Vec<u32>) {
    let mut first_vertex = vec![u32::MAX; distinct];
    for (i, &m) in merged.iter().enumerate().rev() {
        first_vertex[m as usize] = i as u32;
    }
    let positions: Vec<V> = first_vertex.iter().map(|&i| vertices[i as usize]).collect();
    (positions, first_vertex)
}

/// A kd-tree over `positions` (at most `MAX_VERTICES` of them: kiddo's item numbers are u32,
/// its one construction error).
fn vertex_tree(positions: &[V]) -> ImmutableKdTree<f64, 3> {
    ImmutableKdTree::new_from_slice(positions)
        .expect("no more positions than u32 numbers (checked when the model is made)")
}

/// Most vertices (or points) a model takes: their numbers are u32.
const MAX_VERTICES: usize = u32::MAX as usize;

/// The smallest box holding the points: (lowest, highest corner).
fn bounds(points: impl IntoIterator<Item = V>) -> (V, V) {
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// Sorts `items` along a Morton curve of their positions (ties by item); returns their codes,
/// in the new order.
fn morton_order(items: &mut [u32], position: impl Fn(u32) -> V + Sync) -> Vec<u64> {
    // (each position computed twice rather than kept: fresh memory costs more to fault in)
    let (lo, hi) = items
        .par_iter()
        .with_min_len(4096)
        .fold(
            || bounds(std::iter::empty()),
            |(lo, hi), &t| {
                let p = position(t);
                (std::array::from_fn(|k| lo[k].min(p[k])), std::array::from_fn(|k| hi[k].max(p[k])))
            },
        )
        .reduce(
            || bounds(std::iter::empty()),
            |a, b| (std::array::from_fn(|k| a.0[k].min(b.0[k])), std::array::from_fn(|k| a.1[k].max(b.1[k]))),
        );
    let span = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max).max(1e-300);
    let spread = |mut x: u64| {
        // 21 bits to every third bit of 63
        x &= 0x1f_ffff;
        x = (x | x << 32) & 0x1f00000000ffff;
        x = (x | x << 16) & 0x1f0000ff0000ff;
        x = (x | x << 8) & 0x100f00f00f00f00f;
        x = (x | x << 4) & 0x10c30c30c30c30c3;
        (x | x << 2) & 0x1249249249249249
    };
    let mut keyed: Vec<(u64, u32)> = items
        .par_iter()
        .with_min_len(4096)
        .map(|&t| {
            let p = position(t);
            let q = |k: usize| (((p[k] - lo[k]) / span) * 2_097_151.0) as u64;
            (spread(q(0)) | spread(q(1)) << 1 | spread(q(2)) << 2, t)
        })
        .collect();
    keyed.par_sort_unstable();
    for (slot, &(_, t)) in items.iter_mut().zip(&keyed) {
        *slot = t;
    }
    keyed.into_iter().map(|(c, _)| c).collect()
}

/// The corner normals of triangle `p` (`normals` its own) interpolated at `point` (on it),
/// barycentrically.
#[inline(always)]
fn interpolated_normal(p: &[V; 3], normals: &PartNormals, point: V) -> V {
    let Bary { d00, d01, d11, den } = normals.bary;
    let (e0, e1, e2) = (sub(p[1], p[0]), sub(p[2], p[0]), sub(point, p[0]));
    let (d20, d21) = (dot(e2, e0), dot(e2, e1));
    let (v, w) = ((d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den);
    let u = 1.0 - v - w;
    let mut n = [0.0; 3];
    for (k, b) in [u, v, w].into_iter().enumerate() {
        add_scaled(&mut n, normals.corners[k], b.clamp(0.0, 1.0));
    }
    unit(n)
}

/// Refuses non-finite vertices and faces indexing past them.
pub(crate) fn check_mesh(vertices: &[V], faces: &[[u32; 3]]) -> Result<()> {
    if vertices.len() > MAX_VERTICES {
        return Err(CoreError::new(format!("a mesh takes at most {MAX_VERTICES} vertices, got {}", vertices.len())));
    }
    if let Some(i) = vertices.iter().position(|v| !v.iter().all(|c| c.is_finite())) {
        return Err(CoreError::new(format!("vertices must be finite, got {:?} at index {i}", vertices[i])));
    }
    if let Some(i) = faces.iter().position(|f| f.iter().any(|&k| k as usize >= vertices.len())) {
        return Err(CoreError::new(format!(
            "faces index vertices 0..{}, got {:?} at index {i}",
            vertices.len(),
            faces[i]
        )));
    }
    Ok(())
}

/// A mesh's triangles with area, ready for exact closest points: `kept` the input triangles
/// with area (ascending), `ids` the same along a Morton curve of their centres (so that
/// neighbours, a band cell's candidates or a tree leaf's, lie near each other in memory),
/// `tris` their closest-point triangles in that order, and the tree
/// over them.
pub(crate) struct MeshParts {
    pub kept: Vec<u32>,
    pub ids: Vec<u32>,
    pub tris: Vec<Triangle>,
    pub tree: TriangleTree,
}

/// The parts of a checked mesh: triangles of no area (a zero cross product, which two corners
/// at one position give too) are left out; an error when none is left.
pub(crate) fn mesh_parts(vertices: &[V], faces: &[[u32; 3]]) -> Result<MeshParts> {
    let with_area: Vec<bool> = faces
        .par_iter()
        .map(|f| {
            let p = f.map(|k| vertices[k as usize]);
            norm(cross(sub(p[1], p[0]), sub(p[2], p[0]))) != 0.0
        })
        .collect();
    let kept: Vec<u32> = (0..faces.len() as u32).filter(|&t| with_area[t as usize]).collect();
    if kept.is_empty() {
        return Err(CoreError::new(format!("the mesh has no triangle of positive area ({} faces given)", faces.len())));
    }
    let mut ids = kept.clone();
    let codes = morton_order(&mut ids, |t| {
        let f = faces[t as usize];
        std::array::from_fn(|k| {
            (vertices[f[0] as usize][k] + vertices[f[1] as usize][k] + vertices[f[2] as usize][k]) / 3.0
        })
    });
    let tris: Vec<Triangle> = ids
        .par_iter()
        .map(|&t| {
            let f = faces[t as usize];
            Triangle::new(vertices[f[0] as usize], vertices[f[1] as usize], vertices[f[2] as usize])
        })
        .collect();
    let tree = TriangleTree::new(&tris, &codes);
    Ok(MeshParts { kept, ids, tris, tree })
}

/// `answer(i)` for each of `n` queries, in parallel, taken in `order` (queries near each other
/// in turn, so that each finds what its neighbours read in cache) and returned in the order
/// given.
pub(crate) fn answers_in_order<T: Send + Sync + Clone>(
    order: &[u32],
    n: usize,
    fill: T,
    answer: impl Fn(usize) -> T + Sync,
) -> Result<Vec<T>> {
    // once a stop is asked for, the remaining queries are skipped and the call ends cancelled
    let answers: Vec<T> = order
        .par_iter()
        .with_min_len(64)
        .map(|&i| if crate::cancel::requested() { fill.clone() } else { answer(i as usize) })
        .collect();
    crate::cancel::check()?;
    let mut out = vec![fill; n];
    for (&i, a) in order.iter().zip(answers) {
        out[i as usize] = a;
    }
    Ok(out)
}

/// The queries' indices along a Morton curve of their positions.
pub(crate) fn space_order(points: &[V]) -> Vec<u32> {
    let mut order: Vec<u32> = (0..points.len() as u32).collect();
    morton_order(&mut order, |i| points[i as usize]);
    order
}

impl SurfaceModel {
    /// Builds the model from vertices and triangles (indices into `vertices`).
    pub fn new(vertices: &[V], faces: &[[u32; 3]]) -> Result<Self> {
        check_mesh(vertices, faces)?;
        // one id per distinct position (for the normals and the nearest vertices), beside the
        // triangles with area along the Morton curve of their centres and their tree
        let ((merged, distinct), parts) = rayon::join(|| merge_positions(vertices), || mesh_parts(vertices, faces));
        let MeshParts { kept, ids, tris, tree: triangle_tree } = parts?;
        // from here on a triangle goes by its place along the curve (part i is input triangle
        // ids[i]) and a corner by its position's number in the order the parts first reach it,
        // so that what lies near on the surface lies near in memory
        let mut corner = vec![[0u32; 3]; ids.len()];
        let mut local = vec![u32::MAX; distinct];
        let mut used = 0u32;
        for (c, &t) in corner.iter_mut().zip(&ids) {
            let f = faces[t as usize];
            for k in 0..3 {
                let slot = &mut local[merged[f[k] as usize] as usize];
                if *slot == u32::MAX {
                    *slot = used;
                    used += 1;
                }
                c[k] = *slot;
            }
        }
        // the normals are made from these on first use (see `normals`)
        let normals = Normals::new(corner, used as usize, &ids);
        let (positions, first_vertex) = distinct_positions(vertices, &merged, distinct);
        Ok(SurfaceModel {
            mesh: OnceLock::new(),
            triangle_tree: Arc::new(triangle_tree),
            tris: Arc::new(tris),
            id: next_model_id(),
            band: None,
            normals,
            walk_reach: OnceLock::new(),
            tree: OnceLock::new(),
            positions,
            first_vertex,
            position_ids: merged,
            degenerate: faces.len() - kept.len(),
            ids,
            face_normals: OnceLock::new(),
            position_normals: OnceLock::new(),
            local,
            n_faces: faces.len(),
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
            return Err(CoreError::new(format!(
                "normals must pair up with the points ({}), got {}",
                points.len(),
                normals.len()
            )));
        }
        if let Some(i) = points.iter().position(|v| !v.iter().all(|c| c.is_finite())) {
            return Err(CoreError::new(format!("points must be finite, got {:?} at index {i}", points[i])));
        }
        if let Some(i) = normals.iter().position(|n| !(n.iter().all(|c| c.is_finite()) && norm(*n) > 0.0)) {
            return Err(CoreError::new(format!(
                "normals must be finite and not zero, got {:?} at index {i}",
                normals[i]
            )));
        }
        if points.len() > MAX_VERTICES {
            return Err(CoreError::new(format!("a model takes at most {MAX_VERTICES} points, got {}", points.len())));
        }
        let (merged, distinct) = merge_positions(points);
        let (positions, first_vertex) = distinct_positions(points, &merged, distinct);
        let tree = OnceLock::from(vertex_tree(&positions));
        // every point takes the normal of the first point at its position
        let position_normals =
            OnceLock::from(first_vertex.iter().map(|&i| unit(normals[i as usize])).collect::<Vec<V>>());
        Ok(SurfaceModel {
            mesh: OnceLock::new(),
            triangle_tree: Arc::default(),
            tris: Arc::default(),
            id: next_model_id(),
            band: None,
            normals: Normals::empty(),
            walk_reach: OnceLock::new(),
            tree,
            positions,
            first_vertex,
            position_ids: merged,
            degenerate: 0,
            ids: Vec::new(),
            face_normals: OnceLock::from(Vec::new()),
            position_normals,
            local: Vec::new(),
            n_faces: 0,
            n_vertices: points.len(),
        })
    }

    /// The distinct vertex positions (the first input vertex's order) and, per input vertex,
    /// its position's index among them (+0 and -0 alike).
    pub fn distinct_positions(&self) -> (&[V], &[u32]) {
        (&self.positions, &self.position_ids)
    }

    /// Whether the model has triangles (false for a point cloud).
    pub fn has_surface(&self) -> bool {
        !self.tris.is_empty()
    }

    /// Triangles left out because they have no area.
    pub fn degenerate_triangles(&self) -> usize {
        self.degenerate
    }

    pub fn n_triangles(&self) -> usize {
        self.n_faces
    }

    pub fn n_vertices(&self) -> usize {
        self.n_vertices
    }

    /// The closest point on the surface to `p` within `max_distance`, or None (also for a
    /// non-finite `p`): from the narrow band when `p` lies in it, else from the tree (the same
    /// bits either way).
    #[inline]
    pub fn closest(&self, p: V, max_distance: f64) -> Option<Closest> {
        self.closest_using(p, max_distance, true)
    }

    /// `closest`, with or without the narrow band (for tests and benchmarks: the answers are
    /// the same).
    pub fn closest_using(&self, p: V, max_distance: f64, use_band: bool) -> Option<Closest> {
        if !p.iter().all(|c| c.is_finite()) {
            return None;
        }
        if self.tris.is_empty() {
            return None;
        }
        // the smallest squared distance, then the lowest triangle, either way
        let banded = if use_band { self.band.as_ref().and_then(|b| b.closest::<false>(p)) } else { None };
        let (part, foot, at) = match banded {
            Some(f) => (f.part, f.foot, f.at),
            None => self.by_tree(p, max_distance)?,
        };
        self.closest_at(p, part, foot, at, max_distance)
    }

    /// `closest`, the same bits, sooner when `p` lies near where `hint` was last set: a band
    /// query leaves in `hint` its cell, triangle and how far the point may move within the
    /// cell before another triangle could be the closest, so a later query inside that ball
    /// takes the triangle without a search. A hint of `Hint::default()` knows nothing; any
    /// hint gives the same answers, only sooner or later.
    #[inline]
    pub fn closest_hinted(&self, p: V, max_distance: f64, hint: &mut Hint) -> Option<Closest> {
        let (part, foot, at) = self.hinted(p, max_distance, hint)?;
        self.closest_at(p, part, foot, at, max_distance)
    }

    /// `closest_hinted`'s point, smooth normal and (unsigned) distance alone, the same bits:
    /// what ICP pairs a point with, without the feature's normal, the side and the input
    /// triangle number (memory a registration does not need to read).
    #[inline]
    pub fn pair_hinted(&self, p: V, max_distance: f64, hint: &mut Hint) -> Option<(V, V, f64)> {
        let (part, point, _) = self.hinted(p, max_distance, hint)?;
        self.pair_on(p, part, point, max_distance)
    }

    /// The pair of `p` whose closest point on triangle `part` is `point`: that point, the
    /// smooth normal there and the distance, or None beyond `max_distance`.
    #[inline(always)]
    fn pair_on(&self, p: V, part: u32, point: V, max_distance: f64) -> Option<(V, V, f64)> {
        self.pair_within(p, part, point, max_distance, || self.normals.part(&self.tris, part))
    }

    /// `pair_on` with triangle `part`'s normals already at hand (a walk read them).
    #[inline(always)]
    fn pair_with(&self, p: V, part: u32, point: V, normals: &PartNormals, max_distance: f64) -> Option<(V, V, f64)> {
        self.pair_within(p, part, point, max_distance, || normals)
    }

    /// Both: the triangle's normals are read only for a point within `max_distance`.
    #[inline(always)]
    fn pair_within<'a>(
        &'a self,
        p: V,
        part: u32,
        point: V,
        max_distance: f64,
        normals: impl FnOnce() -> &'a PartNormals,
    ) -> Option<(V, V, f64)> {
        let distance = norm(sub(p, point));
        if distance > max_distance {
            return None;
        }
        Some((point, interpolated_normal(&self.tris[part as usize].corners, normals(), point), distance))
    }

    /// The closest triangle to `p` by the band with `hint` (or by the tree), its foot and
    /// where that lies.
    #[inline(always)]
    fn hinted(&self, p: V, max_distance: f64, hint: &mut Hint) -> Option<(u32, V, Location)> {
        if !p.iter().all(|c| c.is_finite()) || self.tris.is_empty() {
            return None;
        }
        if let Some((band, s)) = self.band.as_ref().and_then(|b| Some((b, b.spot(p)?))) {
            if hint.holds() && hint.model == self.id && s.key() == hint.key {
                let m = sub(p, hint.at);
                if dot(m, m) < hint.clear * hint.clear {
                    let (_, foot, at) = self.tris[hint.part as usize].project(p);
                    hint.last = hint.part;
                    return Some((hint.part, foot, at));
                }
            }
            if let Some(f) = band.closest_in::<true>(&s, p) {
                *hint = Hint { model: self.id, key: s.key(), part: f.part, last: f.part, at: p, clear: f.clear };
                return Some((f.part, f.foot, f.at));
            }
        }
        let found = self.by_tree(p, max_distance);
        *hint = Hint { model: self.id, last: found.map_or(u32::MAX, |f| f.0), at: p, ..Hint::default() };
        found
    }

    /// Starts loading what `closest_hinted` will read for each of `points` (with its
    /// hint), in passes over all of them so that the loads overlap: the band's list offsets,
    /// then the first candidates, then the likely closest triangle and its normals (the
    /// hint's, or the cell's first candidate). Only speed depends on it. `spots` is scratch.
    pub fn prefetch(&self, points: &[V], hints: &[Hint], spots: &mut Vec<Option<Spot>>) {
        let Some(band) = self.band.as_ref() else { return };
        spots.clear();
        spots.extend(points.iter().map(|&p| if p.iter().all(|c| c.is_finite()) { band.spot(p) } else { None }));
        for s in spots.iter().flatten() {
            band.prefetch_offsets(s);
        }
        for (s, h) in spots.iter().zip(hints) {
            if let Some(s) = s.as_ref().filter(|s| !(h.model == self.id && h.holds() && s.key() == h.key)) {
                band.prefetch_candidates(s);
            }
        }
        for (s, h) in spots.iter().zip(hints) {
            let Some(s) = s else { continue };
            let part = if h.model == self.id && h.holds() && s.key() == h.key {
                Some(h.part)
            } else {
                band.first_candidate(s)
            };
            if let Some(t) = part {
                prefetch_bytes(&self.tris[t as usize]);
                if let Some(n) = self.normals.made(t) {
                    prefetch_bytes(n);
                }
            }
        }
    }

    /// The closest triangle to `p` within `max_distance` by the tree, its foot and where that
    /// lies.
    fn by_tree(&self, p: V, max_distance: f64) -> Option<(u32, V, Location)> {
        let part = closest_by_tree(&self.triangle_tree, &self.tris, p, max_distance)?.1;
        let (_, foot, at) = self.tris[part as usize].project(p);
        Some((part, foot, at))
    }

    /// The answer for `p` whose closest point is `point` on triangle `part`, at `location`.
    #[inline(always)]
    fn closest_at(&self, p: V, part: u32, point: V, location: Location, max_distance: f64) -> Option<Closest> {
        let d = sub(p, point);
        let distance = norm(d);
        if distance > max_distance {
            return None;
        }
        let normals = self.normals.part(&self.tris, part);
        let (feature, normal) = match location {
            Location::Vertex(k) => (Feature::Vertex, normals.vertices[k as usize]),
            Location::Edge(k) => (Feature::Edge, normals.edges[k as usize]),
            Location::Face => (Feature::Face, normals.face),
        };
        let signed_distance = if dot(d, normal) < 0.0 { -distance } else { distance };
        let smooth_normal = interpolated_normal(&self.tris[part as usize].corners, normals, point);
        Some(Closest { point, signed_distance, triangle: self.ids[part as usize], feature, normal, smooth_normal })
    }

    /// Sets up the narrow band (built block by block as queries reach it), replacing any
    /// earlier one; None turns it off.
    pub fn set_band(&mut self, o: Option<BandOptions>) -> Result<()> {
        let Some(o) = o else {
            self.band = None;
            self.id = next_model_id();
            return Ok(());
        };
        self.need_surface("a narrow band")?;
        if !(o.reach >= 0.0 && o.reach.is_finite()) {
            return Err(CoreError::new(format!("the band's reach must be finite and >= 0 mm, got {}", o.reach)));
        }
        if !(o.cell > 0.0 && o.cell.is_finite()) {
            return Err(CoreError::new(format!("the band's cell must be finite and > 0 mm, got {}", o.cell)));
        }
        let (lo, hi) = bounds(self.tris.iter().flat_map(|t| t.corners));
        let cells: f64 = (0..3).map(|k| (hi[k] - lo[k] + 2.0 * (o.reach + o.cell)) / o.cell).product();
        if cells > 4e9 {
            return Err(CoreError::new(format!(
                "a band of {} mm cells reaching {} mm spans {cells:.3e} cells; use larger cells",
                o.cell, o.reach
            )));
        }
        self.band = Some(Band::new(Arc::clone(&self.triangle_tree), Arc::clone(&self.tris), lo, hi, o));
        self.id = next_model_id();
        Ok(())
    }

    /// The key that orders points by their band cell (u64::MAX without a band or outside it).
    pub fn band_order_key(&self, p: V) -> u64 {
        self.band.as_ref().map_or(u64::MAX, |b| b.order_key(p))
    }

    /// The band's settings, if it has one.
    pub fn band_options(&self) -> Option<BandOptions> {
        self.band.as_ref().map(|b| b.options())
    }

    /// Builds every block of the band now (in parallel) and says what it holds.
    pub fn build_band(&self) -> Option<BandStats> {
        let band = self.band.as_ref()?;
        band.build_all();
        Some(band.stats())
    }

    /// What the band's blocks built so far hold.
    pub fn band_stats(&self) -> Option<BandStats> {
        self.band.as_ref().map(|b| b.stats())
    }

    /// The mean edge length of the triangles, mm (the scale a band's cells are chosen from).
    pub fn mean_edge(&self) -> f64 {
        let mut sum = 0.0;
        for t in self.tris.iter() {
            for k in 0..3 {
                sum += norm(sub(t.corners[(k + 1) % 3], t.corners[k]));
            }
        }
        sum / (3 * self.tris.len()).max(1) as f64
    }

    /// The nearest vertex to `p` within `max_distance` (kd-tree), or None (also for a
    /// non-finite `p`).
    pub fn nearest_vertex(&self, p: V, max_distance: f64) -> Option<NearestVertex> {
        if !p.iter().all(|c| c.is_finite()) {
            return None;
        }
        let found = self
            .tree
            .get_or_init(|| vertex_tree(&self.positions))
            .query(&p)
            .nearest_one::<SquaredEuclidean<f64>>()
            .execute();
        let k = found.item as usize;
        let point = self.positions[k];
        let distance = norm(sub(p, point));
        if distance > max_distance {
            return None;
        }
        let vertex = self.first_vertex[k];
        Some(NearestVertex { vertex, point, distance, normal: self.position_normals()[k] })
    }

    /// `nearest_vertex` for many points, in parallel.
    pub fn nearest_vertices(&self, points: &[V], max_distance: f64) -> Result<Vec<Option<NearestVertex>>> {
        if !(max_distance >= 0.0) {
            return Err(CoreError::new(format!("max_distance must be >= 0, got {max_distance}")));
        }
        // the normals and the tree made before the parallel loop (see `position_normals`)
        self.position_normals();
        self.tree.get_or_init(|| vertex_tree(&self.positions));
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
            self.ray_mesh()?.cast_local_ray_with_culling(&ray, max_distance, RayCullingMode::IgnoreBackfaces)?
        } else {
            self.ray_mesh()?.cast_local_ray_and_get_normal(&ray, max_distance, false)?
        };
        let t = self.ids[hit.subshape as usize];
        let normal = self.tris[hit.subshape as usize].normal;
        let point = [
            origin[0] + d[0] * hit.time_of_impact,
            origin[1] + d[1] * hit.time_of_impact,
            origin[2] + d[2] * hit.time_of_impact,
        ];
        Some(Hit { distance: hit.time_of_impact, point, triangle: t, normal, front: dot(d, normal) < 0.0 })
    }

    /// Parry's triangle mesh for ray casts, made on first use (None for a point cloud).
    fn ray_mesh(&self) -> Option<&TriMesh> {
        if self.tris.is_empty() {
            return None;
        }
        Some(self.mesh.get_or_init(|| {
            // each triangle its own three corners: parry's triangle i is part i
            let points: Vec<Vector> =
                self.tris.iter().flat_map(|t| t.corners).map(|v| Vector::new(v[0], v[1], v[2])).collect();
            let indices: Vec<[u32; 3]> = (0..self.tris.len() as u32).map(|i| [3 * i, 3 * i + 1, 3 * i + 2]).collect();
            TriMesh::with_flags(points, indices, TriMeshFlags::empty()).expect("a non-empty mesh of checked indices")
        }))
    }

    /// `raycast` for many rays, in parallel (the same result whatever the thread count).
    pub fn raycast_many(
        &self,
        origins: &[V],
        directions: &[V],
        max_distance: f64,
        cull_back_faces: bool,
    ) -> Result<Vec<Option<Hit>>> {
        self.need_surface("ray casts")?;
        if origins.len() != directions.len() {
            return Err(CoreError::new(format!(
                "origins and directions must pair up, got {} and {}",
                origins.len(),
                directions.len()
            )));
        }
        if !(max_distance >= 0.0) {
            return Err(CoreError::new(format!("max_distance must be >= 0, got {max_distance}")));
        }
        // parry's mesh made before the parallel loop (see `position_normals`)
        self.ray_mesh();
        Ok(origins
            .par_iter()
            .zip(directions)
            .with_min_len(64)
            .map(|(&o, &d)| self.raycast(o, d, max_distance, cull_back_faces))
            .collect())
    }

    /// The triangles ready for tests (in the model's own order) and each one's input number.
    pub(crate) fn parts(&self) -> (&[Triangle], &[u32]) {
        (&self.tris, &self.ids)
    }

    /// The unit normal of input triangle `id` (zero for a triangle of no area).
    pub fn face_normal(&self, id: u32) -> V {
        self.face_normals.get_or_init(|| {
            let mut out = vec![[0.0; 3]; self.n_faces];
            for (t, &id) in self.tris.iter().zip(&self.ids) {
                out[id as usize] = t.normal;
            }
            out
        })[id as usize]
    }

    /// Each distinct position's pseudo-normal (made on the first call). Made on one thread: a
    /// parallel loop inside the initialisation could, while it waits, be handed another query
    /// of the same model by rayon, which would wait on this very initialisation.
    fn position_normals(&self) -> &[V] {
        self.position_normals.get_or_init(|| {
            self.local
                .iter()
                .map(|&l| if l == u32::MAX { [0.0; 3] } else { self.normals.at_position(&self.tris, l) })
                .collect()
        })
    }

    /// Makes every triangle's normals now (on all cores) rather than as queries first read them
    /// (the same bits either way).
    pub fn make_normals(&self) {
        self.normals.make_all(&self.tris);
    }

    /// An error for a query that needs triangles, on a point cloud.
    pub fn need_surface(&self, what: &str) -> Result<()> {
        if self.tris.is_empty() {
            return Err(CoreError::new(format!(
                "{what} need a model with triangles; this one is a point cloud (built from points)"
            )));
        }
        Ok(())
    }

    /// `closest_using` for many points, in parallel (the same result whatever the thread count).
    pub fn closest_many(&self, points: &[V], max_distance: f64, use_band: bool) -> Result<Vec<Option<Closest>>> {
        self.check_many(max_distance)?;
        let order = self.query_order(points, use_band);
        answers_in_order(&order, points.len(), None, |i| self.closest_using(points[i], max_distance, use_band))
    }

    /// `closest_many` by field: what the bindings hand on. The queries are gathered in the
    /// order they are best answered in, answered into columns in that order and the columns
    /// put back in the order given, each step a loop of its own (memory is then read and
    /// written in streams, not one scattered access at a time between the queries' work).
    pub fn closest_columns(&self, points: &[V], max_distance: f64, use_band: bool) -> Result<ClosestColumns> {
        self.check_many(max_distance)?;
        let order = self.query_order(points, use_band);
        let sorted: Vec<V> = order.iter().map(|&i| points[i as usize]).collect();
        let mut out = ClosestColumns::unfound(points.len());
        let chunk = 1024;
        out.point
            .par_chunks_mut(3 * chunk)
            .zip(out.signed_distance.par_chunks_mut(chunk))
            .zip(out.triangle.par_chunks_mut(chunk))
            .zip(out.feature.par_chunks_mut(chunk))
            .zip(out.normal.par_chunks_mut(3 * chunk))
            .zip(out.found.par_chunks_mut(chunk))
            .zip(out.smooth_normal.par_chunks_mut(3 * chunk))
            .zip(sorted.par_chunks(chunk))
            .for_each(|(((((((point, distance), triangle), feature), normal), found), smooth), queries)| {
                if crate::cancel::requested() {
                    return;
                }
                for (j, &p) in queries.iter().enumerate() {
                    if let Some(c) = self.closest_using(p, max_distance, use_band) {
                        point[3 * j..3 * j + 3].copy_from_slice(&c.point);
                        normal[3 * j..3 * j + 3].copy_from_slice(&c.normal);
                        smooth[3 * j..3 * j + 3].copy_from_slice(&c.smooth_normal);
                        (distance[j], triangle[j], feature[j], found[j]) =
                            (c.signed_distance, c.triangle as i64, c.feature as i8, true);
                    }
                }
            });
        crate::cancel::check()?;
        if points.len() >= ORDERED {
            out.put_back(&order);
        }
        Ok(out)
    }

    fn check_many(&self, max_distance: f64) -> Result<()> {
        self.need_surface("closest points on the surface")?;
        if !(max_distance >= 0.0) {
            return Err(CoreError::new(format!("max_distance must be >= 0, got {max_distance}")));
        }
        Ok(())
    }

    /// The order many queries are best answered in: that of their band cells, or along a
    /// Morton curve for the tree (each query then finds the lists, nodes and triangles its
    /// neighbours read in cache); few queries in the order given.
    fn query_order(&self, points: &[V], use_band: bool) -> Vec<u32> {
        if points.len() < ORDERED {
            return (0..points.len() as u32).collect();
        }
        match self.band.as_ref().filter(|_| use_band) {
            Some(band) => {
                let keys: Vec<u64> = points.par_iter().map(|p| band.order_key(*p)).collect();
                radix_order(&keys)
            }
            None => space_order(points),
        }
    }
}

/// Closest points by field (rows of three for the vectors); a point without one has NaN
/// vectors and distance, triangle -1, feature -1 and `found` false.
#[derive(Clone, Debug, PartialEq)]
pub struct ClosestColumns {
    pub point: Vec<f64>,
    pub signed_distance: Vec<f64>,
    pub triangle: Vec<i64>,
    pub feature: Vec<i8>,
    pub normal: Vec<f64>,
    pub found: Vec<bool>,
    pub smooth_normal: Vec<f64>,
}

impl ClosestColumns {
    fn unfound(n: usize) -> Self {
        ClosestColumns {
            point: vec![f64::NAN; 3 * n],
            signed_distance: vec![f64::NAN; n],
            triangle: vec![-1; n],
            feature: vec![-1; n],
            normal: vec![f64::NAN; 3 * n],
            found: vec![false; n],
            smooth_normal: vec![f64::NAN; 3 * n],
        }
    }
}

impl ClosestColumns {
    /// Row j of each column to row order[j] (`order` a permutation).
    fn put_back(&mut self, order: &[u32]) {
        fn rows<T: Copy + Default>(v: &mut Vec<T>, order: &[u32], width: usize) {
            // zeros: memory the system hands over as it is written (no copy of the column)
            let mut out = vec![T::default(); v.len()];
            for (j, &i) in order.iter().enumerate() {
                let i = i as usize;
                out[width * i..width * i + width].copy_from_slice(&v[width * j..width * j + width]);
            }
            *v = out;
        }
        rows(&mut self.point, order, 3);
        rows(&mut self.signed_distance, order, 1);
        rows(&mut self.triangle, order, 1);
        rows(&mut self.feature, order, 1);
        rows(&mut self.normal, order, 3);
        rows(&mut self.found, order, 1);
        rows(&mut self.smooth_normal, order, 3);
    }
}

/// The indices of `keys` in ascending order of their key, ties in the order given (a stable
/// radix sort, 11 bits a pass, as many passes as the largest key needs).
pub(crate) fn radix_order(keys: &[u64]) -> Vec<u32> {
    const BITS: u32 = 11;
    let top = keys.iter().copied().max().unwrap_or(0);
    let passes = (64 - top.leading_zeros()).div_ceil(BITS).max(1);
    let mut order: Vec<u32> = (0..keys.len() as u32).collect();
    let mut next = vec![0u32; keys.len()];
    for pass in 0..passes {
        let shift = pass * BITS;
        let digit = |i: u32| ((keys[i as usize] >> shift) & ((1 << BITS) - 1)) as usize;
        let mut start = vec![0usize; (1 << BITS) + 1];
        for &i in &order {
            start[digit(i) + 1] += 1;
        }
        for k in 1..start.len() {
            start[k] += start[k - 1];
        }
        for &i in &order {
            let d = digit(i);
            next[start[d]] = i;
            start[d] += 1;
        }
        std::mem::swap(&mut order, &mut next);
    }
    order
}

/// Queries from this many on are answered in the order of their band cells (or along a Morton
/// curve).
const ORDERED: usize = 4096;

impl std::fmt::Debug for SurfaceModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "SurfaceModel({} vertices, {} triangles, {} degenerate)",
            self.n_vertices, self.n_faces, self.degenerate
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::band::Found;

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
        let p =
            [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]];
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
            let best = f[..8]
                .iter()
                .map(|t| closest_on_triangle(p, v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]))
                .map(|q| norm(sub(p, q)))
                .fold(f64::INFINITY, f64::min);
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

    fn rng(seed: u64) -> impl FnMut() -> f64 {
        let mut seed = seed;
        move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// A wavy open sheet (holes cut in it), slivers along one row, and a closed bumpy sphere.
    fn hard_meshes() -> Vec<(&'static str, Vec<V>, Vec<[u32; 3]>)> {
        let mut out = Vec::new();
        // a 20 x 20 grid over 10 x 10 mm, wavy, with every 7th triangle missing (holes)
        let n = 20;
        let mut v = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                let (x, y) = (i as f64 * 0.5, j as f64 * 0.5);
                // one row squeezed to slivers 1e-4 mm wide
                let y = if j == 10 { 4.75 + 1e-4 } else { y };
                v.push([x, y, 0.6 * (x * 0.9).sin() * (y * 0.7).cos()]);
            }
        }
        let mut f = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let a = (j * (n + 1) + i) as u32;
                let (b, c, d) = (a + 1, a + n as u32 + 2, a + n as u32 + 1);
                for (k, t) in [[a, b, c], [a, c, d]].into_iter().enumerate() {
                    if (2 * (j * n + i) + k) % 7 != 3 {
                        f.push(t);
                    }
                }
            }
        }
        out.push(("sheet with holes and slivers", v, f));
        // a sphere of radius 5 with bumps, as a latitude-longitude mesh
        let (rings, seg) = (14, 24);
        let mut v = vec![[0.0, 0.0, 5.0]];
        for r in 1..rings {
            let th = std::f64::consts::PI * r as f64 / rings as f64;
            for s in 0..seg {
                let ph = 2.0 * std::f64::consts::PI * s as f64 / seg as f64;
                let rad = 5.0 + 0.4 * (3.0 * ph).sin() * (2.0 * th).sin();
                v.push([rad * th.sin() * ph.cos(), rad * th.sin() * ph.sin(), rad * th.cos()]);
            }
        }
        v.push([0.0, 0.0, -5.0]);
        let at = |r: usize, s: usize| (1 + (r - 1) * seg + s % seg) as u32;
        let mut f = Vec::new();
        for s in 0..seg {
            f.push([0, at(1, s), at(1, s + 1)]);
            f.push([at(rings - 1, s + 1), at(rings - 1, s), (v.len() - 1) as u32]);
        }
        for r in 1..rings - 1 {
            for s in 0..seg {
                f.push([at(r, s), at(r + 1, s), at(r + 1, s + 1)]);
                f.push([at(r, s), at(r + 1, s + 1), at(r, s + 1)]);
            }
        }
        out.push(("bumpy sphere", v, f));
        let (v, f) = octahedron();
        out.push(("octahedron", v, f));
        out
    }

    #[test]
    fn normals_made_on_first_use_give_the_bits_of_normals_made_at_once() {
        for (name, v, f) in hard_meshes() {
            let (lo, hi) = bounds(v.iter().copied());
            let mut next = rng(name.len() as u64);
            let points: Vec<V> =
                (0..4000).map(|_| std::array::from_fn(|a| lo[a] - 1.0 + next() * (hi[a] - lo[a] + 2.0))).collect();
            // all at once, on every core
            let made = SurfaceModel::new(&v, &f).unwrap();
            made.make_normals();
            let want = made.closest_many(&points, 50.0, false).unwrap();
            // as queries reach them: one by one in reverse order, and in parallel
            let lazy = SurfaceModel::new(&v, &f).unwrap();
            assert!(lazy.normals.made(0).is_none(), "{name}: no normals before a query");
            for (p, w) in points.iter().zip(&want).rev() {
                assert_eq!(&lazy.closest(*p, 50.0), w, "{name}: {p:?}");
            }
            let parallel = SurfaceModel::new(&v, &f).unwrap();
            assert_eq!(parallel.closest_many(&points, 50.0, false).unwrap(), want, "{name}");
            // the vertices' pseudo-normals and the faces' normals, made on their own first use
            let nearest = |m: &SurfaceModel| points.iter().map(|&p| m.nearest_vertex(p, 50.0)).collect::<Vec<_>>();
            assert_eq!(nearest(&SurfaceModel::new(&v, &f).unwrap()), nearest(&made), "{name}");
            for (id, t) in made.ids.iter().zip(made.tris.iter()) {
                assert_eq!(lazy.face_normal(*id), t.normal, "{name}");
            }
        }
    }

    #[test]
    fn the_band_gives_the_bits_of_the_tree_and_of_brute_force() {
        for (name, v, f) in hard_meshes() {
            let mut model = SurfaceModel::new(&v, &f).unwrap();
            let plain = SurfaceModel::new(&v, &f).unwrap();
            for cell in [0.3, 0.77] {
                model.set_band(Some(BandOptions { reach: 2.0, cell, memory_limit: 1 << 30, build_after: 0 })).unwrap();
                let mut next = rng(cell.to_bits());
                let (mut banded, mut tests) = (0, 0);
                let (lo, hi) = bounds(v.iter().copied());
                for k in 0..3000 {
                    // near the surface (mostly within the band) and far from it
                    let pad = if k % 3 == 0 { 8.0 } else { 1.0 };
                    let p: V = std::array::from_fn(|a| lo[a] - pad + next() * (hi[a] - lo[a] + 2.0 * pad));
                    let got = model.closest(p, 50.0);
                    assert_eq!(got, model.closest_using(p, 50.0, false), "{name}: band and tree differ at {p:?}");
                    assert_eq!(got, plain.closest(p, 50.0), "{name}: {p:?}");
                    let got = got.unwrap();
                    // brute force over every triangle with the same test and rule
                    let mut best = (f64::INFINITY, u32::MAX);
                    for (part, t) in model.tris.iter().enumerate() {
                        let d2 = t.distance_squared(p);
                        if d2 < best.0 || (d2 == best.0 && (part as u32) < best.1) {
                            best = (d2, part as u32);
                        }
                    }
                    assert_eq!(got.triangle, model.ids[best.1 as usize], "{name}: {p:?}");
                    // and an independent routine for the distance
                    let exact = model
                        .tris
                        .iter()
                        .map(|t| t.corners)
                        .map(|t| norm(sub(p, closest_on_triangle(p, t[0], t[1], t[2]))))
                        .fold(f64::INFINITY, f64::min);
                    assert!(
                        (got.signed_distance.abs() - exact).abs() < 1e-9,
                        "{name}: {p:?} {} vs {exact}",
                        got.signed_distance
                    );
                    tests += 1;
                    banded += (got.signed_distance.abs() <= 2.0) as usize;
                }
                let stats = model.band_stats().unwrap();
                assert!(
                    banded > tests / 3 && stats.cells > 0 && stats.max_candidates >= 1,
                    "{name}: {banded} of {tests} in the band, {stats:?}"
                );
            }
        }
    }

    #[test]
    fn the_band_s_avx2_and_portable_scans_agree_bit_for_bit() {
        for (name, v, f) in hard_meshes() {
            let mut model = SurfaceModel::new(&v, &f).unwrap();
            model.set_band(Some(BandOptions { reach: 2.0, cell: 0.5, memory_limit: 1 << 30, build_after: 0 })).unwrap();
            let band = model.band.as_ref().unwrap();
            let (lo, hi) = bounds(v.iter().copied());
            let mut next = rng(11);
            let mut found = 0;
            for _ in 0..3000 {
                let p: V = std::array::from_fn(|a| lo[a] - 1.0 + next() * (hi[a] - lo[a] + 2.0));
                let (portable, avx2) = band.closest_both_ways::<true>(p);
                let key = |f: Option<Found>| f.map(|f| (f.d2.to_bits(), f.part, f.foot.map(f64::to_bits), f.at));
                assert_eq!(key(portable), key(avx2), "{name}: {p:?}");
                // the radii may differ with the bounds' rounding, never the answer
                found += portable.is_some() as usize;
            }
            assert!(found > 500, "{name}: {found} in the band");
        }
    }

    #[test]
    fn hints_give_the_bits_of_cold_queries_and_spare_searches() {
        for (name, v, f) in hard_meshes() {
            let mut model = SurfaceModel::new(&v, &f).unwrap();
            model.set_band(Some(BandOptions { reach: 2.0, cell: 0.6, memory_limit: 1 << 30, build_after: 0 })).unwrap();
            let (lo, hi) = bounds(v.iter().copied());
            let mut next = rng(5);
            let (mut queries, mut spared) = (0, 0);
            for walk in 0..60 {
                let mut p: V = std::array::from_fn(|a| lo[a] - 0.5 + next() * (hi[a] - lo[a] + 1.0));
                let mut hint = Hint::default();
                // steps from 1e-7 mm to half a millimetre, as ICP's iterations and a tracker's frames take
                let step = 10f64.powf(-7.0 + 6.7 * (walk as f64 / 59.0));
                for _ in 0..40 {
                    let before = hint;
                    let got = model.closest_hinted(p, 50.0, &mut hint);
                    assert_eq!(got, model.closest(p, 50.0), "{name}: {p:?}");
                    assert_eq!(got, model.closest_using(p, 50.0, false), "{name}: {p:?}");
                    spared += (before.holds() && hint == before) as usize;
                    queries += 1;
                    p = std::array::from_fn(|a| p[a] + step * (2.0 * next() - 1.0));
                }
            }
            assert!(spared > queries / 10, "{name}: {spared} of {queries} spared");
            // another model's hint is not taken
            let other = SurfaceModel::new(&v, &f).unwrap();
            let mut hint = Hint::default();
            let p = [0.1, 0.2, 0.3];
            model.closest_hinted(p, 50.0, &mut hint);
            assert_eq!(other.closest_hinted(p, 50.0, &mut hint), other.closest(p, 50.0));
        }
    }

    #[test]
    fn walks_end_at_the_closest_point_or_farther_and_mostly_on_it_and_checks_find_it() {
        for (name, v, f) in hard_meshes() {
            let mut model = SurfaceModel::new(&v, &f).unwrap();
            model.set_band(Some(BandOptions { reach: 2.0, cell: 0.6, memory_limit: 1 << 30, build_after: 0 })).unwrap();
            let (lo, hi) = bounds(v.iter().copied());
            let mut next = rng(9);
            let (mut queries, mut same, mut walked) = (0, 0, 0);
            for walk in 0..60 {
                let mut p: V = std::array::from_fn(|a| lo[a] - 0.5 + next() * (hi[a] - lo[a] + 1.0));
                let mut hint = Hint::default();
                // steps from 1e-4 mm to half a millimetre between a point's pairings
                let step = 10f64.powf(-4.0 + 3.7 * (walk as f64 / 59.0));
                for _ in 0..40 {
                    let started = hint.last_of(model.id).is_some();
                    let before = hint;
                    let got = model.pair_walked(p, 50.0, &mut hint);
                    let exact = model.pair_hinted(p, 50.0, &mut Hint::default());
                    // checked from the walk's triangle, and from the one before it (a triangle
                    // that need not be the closest, nor a candidate of the cell): the exact bits
                    let far =
                        Hint { model: model.id, last: (next() * model.tris.len() as f64) as u32, ..Hint::default() };
                    for from in [hint, before, far] {
                        let mut h = from;
                        assert_eq!(model.pair_checked(p, 50.0, &mut h), exact, "{name}: {p:?}");
                    }
                    match (got, exact) {
                        (Some(g), Some(e)) => {
                            // a point of the mesh, no closer than the closest one
                            assert!(g.2 >= e.2, "{name}: walked {} closer than exact {}", g.2, e.2);
                            let on = model.closest(g.0, 1e-9);
                            assert!(on.is_some_and(|c| c.signed_distance.abs() < 1e-9), "{name}: {g:?} off the mesh");
                            same += (g == e) as usize;
                        }
                        (None, None) => same += 1,
                        (g, e) => panic!("{name}: walked {g:?}, exact {e:?}"),
                    }
                    queries += 1;
                    walked += started as usize;
                    p = std::array::from_fn(|a| p[a] + step * (2.0 * next() - 1.0));
                }
            }
            // the holed sheet's open edges send some walks to the exact query
            assert!(walked > queries * 9 / 10, "{name}: {walked} of {queries} walked");
            assert!(same > queries * 97 / 100, "{name}: {same} of {queries} the exact pair");
        }
    }

    #[test]
    fn project_within_is_project_or_a_bound_past_the_limit() {
        let mut next = rng(9);
        for _ in 0..20000 {
            let c: [V; 3] = std::array::from_fn(|_| std::array::from_fn(|_| next() * 2.0 - 1.0));
            if norm(cross(sub(c[1], c[0]), sub(c[2], c[0]))) < 1e-6 {
                continue;
            }
            let t = Triangle::new(c[0], c[1], c[2]);
            let p: V = std::array::from_fn(|_| next() * 4.0 - 2.0);
            let exact = t.project(p);
            let limit = exact.0 * next() * 1.5;
            match t.project_within(p, limit) {
                Ok(got) => assert_eq!((got.0.to_bits(), got.1, got.2), (exact.0.to_bits(), exact.1, exact.2)),
                Err(bound) => assert!(bound > limit && bound <= exact.0, "{bound} {limit} {}", exact.0),
            }
        }
    }

    #[test]
    fn columns_hold_the_answers_of_closest_many_in_the_order_given() {
        let (_, v, f) = hard_meshes().remove(0);
        let mut model = SurfaceModel::new(&v, &f).unwrap();
        model.set_band(Some(BandOptions { reach: 1.5, cell: 0.5, memory_limit: 1 << 30, build_after: 0 })).unwrap();
        let (lo, hi) = bounds(v.iter().copied());
        let mut next = rng(21);
        let mut q: Vec<V> = (0..ORDERED + 1500)
            .map(|_| std::array::from_fn(|a| lo[a] - 4.0 + next() * (hi[a] - lo[a] + 8.0)))
            .collect();
        q[7] = [f64::NAN, 0.0, 0.0];
        for use_band in [true, false] {
            let many = model.closest_many(&q, 3.0, use_band).unwrap();
            let cols = model.closest_columns(&q, 3.0, use_band).unwrap();
            assert!(many.iter().any(|c| c.is_none()) && many.iter().any(|c| c.is_some()));
            for (i, c) in many.iter().enumerate() {
                assert_eq!(cols.found[i], c.is_some());
                match c {
                    Some(c) => {
                        assert_eq!(&cols.point[3 * i..3 * i + 3], &c.point);
                        assert_eq!(&cols.normal[3 * i..3 * i + 3], &c.normal);
                        assert_eq!(&cols.smooth_normal[3 * i..3 * i + 3], &c.smooth_normal);
                        assert_eq!(
                            (cols.signed_distance[i], cols.triangle[i], cols.feature[i]),
                            (c.signed_distance, c.triangle as i64, c.feature as i8)
                        );
                    }
                    None => assert!(cols.point[3 * i].is_nan() && cols.triangle[i] == -1 && cols.feature[i] == -1),
                }
            }
        }
    }

    #[test]
    fn radix_order_is_a_stable_sort() {
        let mut next = rng(2);
        for top in [1u64, 300, 1 << 20, 1 << 40] {
            let keys: Vec<u64> = (0..5000).map(|_| (next() * top as f64) as u64).collect();
            let mut expect: Vec<u32> = (0..keys.len() as u32).collect();
            expect.sort_by_key(|&i| keys[i as usize]);
            assert_eq!(radix_order(&keys), expect);
        }
        assert!(radix_order(&[]).is_empty());
    }

    #[test]
    fn a_block_is_built_in_the_background_after_build_after_queries_with_the_same_answers() {
        let (_, v, f) = hard_meshes().remove(1);
        let mut model = SurfaceModel::new(&v, &f).unwrap();
        model.set_band(Some(BandOptions { reach: 1.0, cell: 0.4, memory_limit: 1 << 30, build_after: 5 })).unwrap();
        let mut hint = Hint::default();
        // a point on the surface: its block is in the band
        let p = v[0];
        let tree = model.closest_using(p, 50.0, false);
        for ask in [2, 4] {
            assert_eq!(model.closest(p, 50.0), tree);
            assert_eq!(model.closest_hinted(p, 50.0, &mut hint), tree);
            // the tree answered: nothing built, no hint left
            assert_eq!(model.band_stats().unwrap().blocks_built, 0, "after {ask} asks");
            assert!(!hint.holds());
        }
        // the fifth ask hands the block to the builder; this one the tree answers too
        assert_eq!(model.closest(p, 50.0), tree);
        let waited = std::time::Instant::now();
        while model.band_stats().unwrap().blocks_built == 0 {
            assert!(waited.elapsed().as_secs() < 30, "the builder never built the block");
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        assert_eq!(model.band_stats().unwrap().blocks_built, 1);
        assert_eq!(model.closest(p, 50.0), tree);
        assert_eq!(model.closest_hinted(p, 50.0, &mut hint), tree);
        assert_eq!(hint.model, model.id, "the built block answers (and leaves its hint)");
        // a queue lock held elsewhere (a process forked while the builder held it) is never
        // waited for: the block is counted again, the tree answers
        let mut held = SurfaceModel::new(&v, &f).unwrap();
        held.set_band(Some(BandOptions { reach: 1.0, cell: 0.4, memory_limit: 1 << 30, build_after: 2 })).unwrap();
        {
            let _lock = held.band.as_ref().unwrap().hold_queue();
            for _ in 0..7 {
                assert_eq!(held.closest(p, 50.0), tree);
            }
        }
        assert_eq!(held.band_stats().unwrap().blocks_built, 0);
        assert_eq!(held.closest(p, 50.0), tree);
        assert_eq!(held.closest(p, 50.0), tree);
        let waited = std::time::Instant::now();
        while held.band_stats().unwrap().blocks_built == 0 {
            assert!(waited.elapsed().as_secs() < 30, "the builder never built the block once the lock was free");
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        // a model dropped while its builder works: the builder ends (no crash, no leak to see)
        let mut doomed = SurfaceModel::new(&v, &f).unwrap();
        doomed.set_band(Some(BandOptions { reach: 1.0, cell: 0.4, memory_limit: 1 << 30, build_after: 1 })).unwrap();
        for q in v.iter().step_by(7) {
            doomed.closest(*q, 50.0);
        }
        drop(doomed);
    }

    #[test]
    fn merged_positions_are_numbered_in_the_order_they_first_appear() {
        // many repeats (an STL's), +0 and -0, and enough vertices for every shard
        let mut next = rng(11);
        let distinct: Vec<V> =
            (0..7000).map(|_| [(next() * 50.0).round() / 4.0, (next() * 50.0).round() / 4.0 - 6.25, next()]).collect();
        let mut vertices: Vec<V> = (0..40_000).map(|_| distinct[(next() * distinct.len() as f64) as usize]).collect();
        vertices.push([0.0, -0.0, 1.0]);
        vertices.push([-0.0, 0.0, 1.0]);
        let (merged, count) = merge_positions(&vertices);
        let mut reference: std::collections::HashMap<[u64; 3], u32> = Default::default();
        let expected: Vec<u32> = vertices
            .iter()
            .map(|v| {
                let n = reference.len() as u32;
                *reference.entry(v.map(|c| if c == 0.0 { 0 } else { c.to_bits() })).or_insert(n)
            })
            .collect();
        assert_eq!(merged, expected);
        assert_eq!(count, reference.len());
        assert_eq!(merged[merged.len() - 1], merged[merged.len() - 2]);
        assert_eq!(merge_positions(&[]), (vec![], 0));
    }

    #[test]
    fn a_band_over_its_memory_budget_leaves_the_answers_alone() {
        let (_, v, f) = hard_meshes().remove(1);
        let mut model = SurfaceModel::new(&v, &f).unwrap();
        model.set_band(Some(BandOptions { reach: 1.0, cell: 0.4, memory_limit: 20_000, build_after: 0 })).unwrap();
        let stats = model.build_band().unwrap();
        assert!(stats.blocks_over_budget > 0 && stats.bytes <= 20_000, "{stats:?}");
        let mut next = rng(3);
        for _ in 0..2000 {
            let p = [next() * 14.0 - 7.0, next() * 14.0 - 7.0, next() * 14.0 - 7.0];
            assert_eq!(model.closest(p, 50.0), model.closest_using(p, 50.0, false));
        }
        assert!(model.set_band(Some(BandOptions { reach: -1.0, cell: 0.4, memory_limit: 1, build_after: 0 })).is_err());
        assert!(model.set_band(Some(BandOptions { reach: 1.0, cell: 0.0, memory_limit: 1, build_after: 0 })).is_err());
        assert!(model
            .set_band(Some(BandOptions { reach: 1.0, cell: 1e-6, memory_limit: 1, build_after: 0 }))
            .unwrap_err()
            .0
            .contains("cells"));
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
