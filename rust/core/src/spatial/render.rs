//! Depth maps of posed surface models through a camera: the first surface each pixel's ray
//! meets, by rasterisation with exact depths.
//!
//! Pixel centres sit at integer coordinates (OpenCV's convention). The ray of a pixel is
//! (x, y, 1) in the camera frame: from the pinhole matrix for an ideal camera, or given per
//! pixel (a distorting lens's rays, undistorted beforehand). A triangle ABC (camera frame)
//! holds the ray's line when the triple products (A x B) . r, (B x C) . r, (C x A) . r share a
//! sign (zero included: pixels on an edge belong to both triangles there); the line meets its
//! plane at z = det(A, B, C) / (their sum), the z-depth itself (r_z = 1), in float64 from the
//! ray and the plane: no interpolation across the triangle.
//!
//! Which pixels a triangle may hold: the rays' ideal pixel coordinates (the pinhole matrix
//! applied to (x, y)) sort the pixels into cells of one ideal pixel (one pixel a cell for a
//! pinhole camera); a triangle tests the pixels of the cells its projection's box covers (the
//! triangle clipped to z >= a small positive depth first, so that one reaching behind the
//! camera still has a bounded box). Horizontal strips of cells run in parallel, each over the
//! triangles that reach it; a pixel keeps the nearest hit, then the lowest model, then the
//! lowest triangle, so the result does not depend on the order or the threads.

use super::surface::SurfaceModel;
use crate::error::{CoreError, Result};
use crate::geometry::{cross, dot, transform_point};
use rayon::prelude::*;

type V = [f64; 3];

/// Cell rows per strip (the unit of parallel work).
const STRIP: usize = 8;
/// Depth (mm) a triangle is clipped to before its box is found.
const NEAR: f64 = 1e-6;

/// The pinhole matrix: fx, fy, cx, cy and skew s (pixels). Pixel (u, v) of an ideal camera has
/// the ray (x, y, 1) with y = (v - cy) / fy and x = (u - cx - s y) / fx.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pinhole {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub skew: f64,
}

impl Pinhole {
    /// The ray (x, y) of the ideal pixel (u, v).
    #[inline]
    pub fn ray(&self, u: f64, v: f64) -> [f64; 2] {
        let y = (v - self.cy) / self.fy;
        [(u - self.cx - self.skew * y) / self.fx, y]
    }

    /// The ideal pixel of the ray (x, y).
    #[inline]
    fn pixel(&self, x: f64, y: f64) -> [f64; 2] {
        [self.fx * x + self.skew * y + self.cx, self.fy * y + self.cy]
    }
}

/// A model and its pose in the camera frame (ModelToCamera, 4x4 row-major).
pub struct Target<'a> {
    pub model: &'a SurfaceModel,
    pub model_to_camera: [f64; 16],
}

/// A rendered image, row by row: the z-depth of each pixel (mm; NaN where no surface), the
/// target and the triangle (as numbered in its input faces) hit there (-1 for none), and the
/// unit face normal there in the camera frame when asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct Rendered {
    pub width: usize,
    pub height: usize,
    pub depth: Vec<f64>,
    pub target: Vec<i32>,
    pub triangle: Vec<i32>,
    pub normal: Option<Vec<V>>,
}

/// One triangle ready to test rays: its edges' triple-product vectors, det(A, B, C), who it
/// is, and the cells its projection's box covers.
struct Setup {
    ab: V,
    bc: V,
    ca: V,
    det: f64,
    target: u32,
    id: u32,
    cells: [u32; 4],
}

/// A camera's pixels sorted into cells of one ideal pixel, with their rays: cell k's pixels
/// are pixels[offsets[k]..offsets[k + 1]] (for a pinhole camera each cell is its own pixel, in
/// row order). Built once per camera and kept by callers that render many frames.
pub struct PixelGrid {
    width: usize,
    height: usize,
    k: Pinhole,
    origin: [f64; 2],
    along: [usize; 2],
    offsets: Vec<usize>,
    /// None: cell i is pixel i (a pinhole camera)
    pixels: Option<Vec<u32>>,
    rays: Vec<[f64; 2]>,
    /// the triangles' set-ups of the last render, kept for the next
    scratch: std::sync::Mutex<Vec<Option<Setup>>>,
}

impl PixelGrid {
    /// The grid of a `width` x `height` camera with the pinhole matrix `k`; `rays` gives each
    /// pixel's ray (x, y), row by row (a distorting lens's), None the matrix's own.
    pub fn new(k: Pinhole, width: usize, height: usize, rays: Option<&[[f64; 2]]>) -> Result<PixelGrid> {
        if width == 0 || height == 0 || width * height > u32::MAX as usize / 2 {
            return Err(CoreError::new(format!(
                "the image must have at least one pixel and fewer than 2^31, got {width} x {height}"
            )));
        }
        for (name, v) in [("fx", k.fx), ("fy", k.fy)] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(CoreError::new(format!("{name} must be finite and > 0, got {v}")));
            }
        }
        if ![k.cx, k.cy, k.skew].iter().all(|v| v.is_finite()) {
            return Err(CoreError::new(format!("the camera matrix must be finite, got {k:?}")));
        }
        let n = width * height;
        let Some(rays) = rays else {
            let rays = (0..n)
                .into_par_iter()
                .with_min_len(4096)
                .map(|i| k.ray((i % width) as f64, (i / width) as f64))
                .collect();
            return Ok(PixelGrid {
                width,
                height,
                k,
                origin: [0.0; 2],
                along: [width, height],
                offsets: (0..=n).collect(),
                pixels: None,
                rays,
                scratch: Default::default(),
            });
        };
        if rays.len() != n {
            return Err(CoreError::new(format!(
                "rays must hold one (x, y) per pixel ({width} x {height}), got {}",
                rays.len()
            )));
        }
        if let Some(i) = rays.iter().position(|p| !(p[0].is_finite() && p[1].is_finite())) {
            return Err(CoreError::new(format!("rays must be finite, got {:?} at pixel {i}", rays[i])));
        }
        let ideal: Vec<[f64; 2]> = rays.iter().map(|r| k.pixel(r[0], r[1])).collect();
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in &ideal {
            for a in 0..2 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let origin = [(lo[0] + 0.5).floor(), (lo[1] + 0.5).floor()];
        let along =
            [((hi[0] + 0.5).floor() - origin[0]) as usize + 1, ((hi[1] + 0.5).floor() - origin[1]) as usize + 1];
        if (along[0] as f64) * (along[1] as f64) > 16.0 * n as f64 {
            return Err(CoreError::new(format!(
                "the rays spread over {} x {} ideal pixels, more than 16 times the {width} x {height} image (a \
                    fisheye-like lens this renderer does not model)",
                along[0], along[1]
            )));
        }
        let cell_of = |p: &[f64; 2]| {
            let (i, j) = (((p[0] + 0.5).floor() - origin[0]) as usize, ((p[1] + 0.5).floor() - origin[1]) as usize);
            j.min(along[1] - 1) * along[0] + i.min(along[0] - 1)
        };
        let mut offsets = vec![0usize; along[0] * along[1] + 1];
        for p in &ideal {
            offsets[cell_of(p) + 1] += 1;
        }
        for c in 1..offsets.len() {
            offsets[c] += offsets[c - 1];
        }
        let mut fill = offsets.clone();
        let mut pixels = vec![0u32; n];
        for (i, p) in ideal.iter().enumerate() {
            let c = cell_of(p);
            pixels[fill[c]] = i as u32;
            fill[c] += 1;
        }
        let rays = pixels.iter().map(|&i| rays[i as usize]).collect();
        Ok(PixelGrid {
            width,
            height,
            k,
            origin,
            along,
            offsets,
            pixels: Some(pixels),
            rays,
            scratch: Default::default(),
        })
    }

    /// (width, height) in pixels.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The cells (columns i0..=i1, rows j0..=j1) whose pixels' ideal coordinates may lie in
    /// the box lo..hi, or None when none does.
    fn cover(&self, lo: [f64; 2], hi: [f64; 2]) -> Option<[usize; 4]> {
        const EPS: f64 = 1e-6;
        let mut out = [0usize; 4];
        for a in 0..2 {
            // a pinhole camera's cell is its pixel, at the cell's centre; another's pixels lie
            // within half a cell of its centre
            let (first, last) = if self.pixels.is_none() {
                ((lo[a] - EPS).ceil(), (hi[a] + EPS).floor())
            } else {
                ((lo[a] + 0.5 - EPS).floor() - self.origin[a], (hi[a] + 0.5 + EPS).floor() - self.origin[a])
            };
            if !(last >= 0.0 && first <= (self.along[a] - 1) as f64 && first <= last) {
                return None;
            }
            out[a * 2] = first.max(0.0) as usize;
            out[a * 2 + 1] = last.min((self.along[a] - 1) as f64) as usize;
        }
        Some([out[0], out[1], out[2], out[3]])
    }
}

/// The triangle ABC (camera frame) clipped to z >= NEAR, projected to ideal pixels: the box
/// of what is left, or None when nothing is.
fn projected_box(corners: [V; 3], k: &Pinhole) -> Option<([f64; 2], [f64; 2])> {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    let mut add = |p: V| {
        let q = k.pixel(p[0] / p[2], p[1] / p[2]);
        for a in 0..2 {
            lo[a] = lo[a].min(q[a]);
            hi[a] = hi[a].max(q[a]);
        }
    };
    for i in 0..3 {
        let (p, q) = (corners[i], corners[(i + 1) % 3]);
        if p[2] >= NEAR {
            add(p);
        }
        // where the edge crosses the near plane
        if (p[2] >= NEAR) != (q[2] >= NEAR) {
            let s = (NEAR - p[2]) / (q[2] - p[2]);
            add([p[0] + s * (q[0] - p[0]), p[1] + s * (q[1] - p[1]), NEAR]);
        }
    }
    (lo[0] <= hi[0] && lo[1] <= hi[1] && lo.iter().chain(&hi).all(|v| v.is_finite())).then_some((lo, hi))
}

/// Renders the targets through the camera of `grid`; `max_depth` leaves out farther hits.
pub fn render(targets: &[Target], grid: &PixelGrid, max_depth: f64, normals: bool) -> Result<Rendered> {
    if !(max_depth > 0.0) {
        return Err(CoreError::new(format!("max_depth must be > 0 mm, got {max_depth}")));
    }
    for (i, t) in targets.iter().enumerate() {
        t.model.need_surface("depth maps")?;
        if let Some(why) = crate::geometry::rigidity_defect(&t.model_to_camera, crate::geometry::RIGID_TOLERANCE) {
            return Err(CoreError::new(format!("target {i}'s model_to_camera is not a rigid transform: {why}")));
        }
    }
    let k = &grid.k;
    // every triangle of every target, set up in parallel (None: it can hold no pixel), in the
    // grid's scratch space when no other render holds it (its pages are already mapped)
    let mut spare = Vec::new();
    let mut kept = grid.scratch.try_lock().ok();
    let setups: &mut Vec<Option<Setup>> = kept.as_deref_mut().unwrap_or(&mut spare);
    setups.clear();
    for (ti, t) in targets.iter().enumerate() {
        let (tris, ids) = t.model.parts();
        setups.par_extend(tris.par_iter().zip(ids).with_min_len(1024).map(|(tri, &id)| {
            let [a, b, c] = tri.corners.map(|p| transform_point(&t.model_to_camera, &p));
            let (ab, bc, ca) = (cross(a, b), cross(b, c), cross(c, a));
            let det = dot(a, bc);
            // a plane through the eye is seen edge on
            if det == 0.0 || !det.is_finite() {
                return None;
            }
            let (lo, hi) = projected_box([a, b, c], k)?;
            let cover = grid.cover(lo, hi)?;
            Some(Setup { ab, bc, ca, det, target: ti as u32, id, cells: cover.map(|c| c as u32) })
        }));
    }
    let setups = &*setups;
    // the triangles of each strip of cell rows
    let strips = grid.along[1].div_ceil(STRIP);
    let mut counts = vec![0usize; strips + 1];
    for s in setups.iter().flatten() {
        for strip in s.cells[2] as usize / STRIP..=s.cells[3] as usize / STRIP {
            counts[strip + 1] += 1;
        }
    }
    for i in 1..counts.len() {
        counts[i] += counts[i - 1];
    }
    let mut fill = counts.clone();
    let mut listed = vec![0u32; counts[strips]];
    for (n, s) in setups.iter().enumerate().filter_map(|(n, s)| s.as_ref().map(|s| (n, s))) {
        for strip in s.cells[2] as usize / STRIP..=s.cells[3] as usize / STRIP {
            listed[fill[strip]] = n as u32;
            fill[strip] += 1;
        }
    }
    // a z-buffer in the cells' pixel order (for a pinhole camera the image's own), each
    // strip's pixels a run of it of their own
    let n = grid.width * grid.height;
    let (mut depth, mut target, mut triangle) = (vec![f64::INFINITY; n], vec![-1i32; n], vec![-1i32; n]);
    let mut runs = Vec::with_capacity(strips);
    let (mut d, mut t, mut r) = (depth.as_mut_slice(), target.as_mut_slice(), triangle.as_mut_slice());
    for strip in 0..strips {
        let last_row = ((strip + 1) * STRIP).min(grid.along[1]);
        let length = grid.offsets[last_row * grid.along[0]] - grid.offsets[strip * STRIP * grid.along[0]];
        let ((d0, d1), (t0, t1), (r0, r1)) = (d.split_at_mut(length), t.split_at_mut(length), r.split_at_mut(length));
        runs.push((d0, t0, r0));
        (d, t, r) = (d1, t1, r1);
    }
    runs.into_par_iter().enumerate().for_each(|(strip, (depth, target, triangle))| {
        let rows = (strip * STRIP, ((strip + 1) * STRIP).min(grid.along[1]) - 1);
        let start = grid.offsets[rows.0 * grid.along[0]];
        for &n in &listed[counts[strip]..counts[strip + 1]] {
            let Some(s) = &setups[n as usize] else { continue };
            let [i0, i1, j0, j1] = s.cells.map(|c| c as usize);
            for j in j0.max(rows.0)..=j1.min(rows.1) {
                let first = grid.offsets[j * grid.along[0] + i0];
                let last = grid.offsets[j * grid.along[0] + i1 + 1];
                for (at, &[x, y]) in grid.rays[first..last].iter().enumerate() {
                    let e0 = s.ab[0] * x + s.ab[1] * y + s.ab[2];
                    let e1 = s.bc[0] * x + s.bc[1] * y + s.bc[2];
                    let e2 = s.ca[0] * x + s.ca[1] * y + s.ca[2];
                    let inside = (e0 >= 0.0 && e1 >= 0.0 && e2 >= 0.0) || (e0 <= 0.0 && e1 <= 0.0 && e2 <= 0.0);
                    if !inside {
                        continue;
                    }
                    let z = s.det / (e0 + e1 + e2);
                    // z is NaN or infinite when the ray grazes the plane
                    if !(z > 0.0 && z.is_finite() && z <= max_depth) {
                        continue;
                    }
                    let i = first + at - start;
                    let (ti, id) = (s.target as i32, s.id as i32);
                    if z < depth[i] || (z == depth[i] && (ti, id) < (target[i], triangle[i])) {
                        (depth[i], target[i], triangle[i]) = (z, ti, id);
                    }
                }
            }
        }
    });
    for z in depth.iter_mut().filter(|z| z.is_infinite()) {
        *z = f64::NAN;
    }
    // back to the image's order (another camera's cells hold its pixels in another order)
    if let Some(pixels) = &grid.pixels {
        let mut image = (vec![f64::NAN; n], vec![-1i32; n], vec![-1i32; n]);
        for (i, &p) in pixels.iter().enumerate() {
            let p = p as usize;
            (image.0[p], image.1[p], image.2[p]) = (depth[i], target[i], triangle[i]);
        }
        (depth, target, triangle) = image;
    }
    let mut out = Rendered { width: grid.width, height: grid.height, depth, target, triangle, normal: None };
    if normals {
        let normal = (0..n)
            .into_par_iter()
            .with_min_len(4096)
            .map(|p| {
                if out.target[p] < 0 {
                    return [f64::NAN; 3];
                }
                let t = &targets[out.target[p] as usize];
                let f = t.model.face_normal(out.triangle[p] as u32);
                let m = &t.model_to_camera;
                std::array::from_fn(|r| m[4 * r] * f[0] + m[4 * r + 1] * f[1] + m[4 * r + 2] * f[2])
            })
            .collect();
        out.normal = Some(normal);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A closed box from -a to a, outward wound.
    fn cube(a: f64) -> SurfaceModel {
        let v: Vec<V> = (0..8)
            .map(|k| {
                [if k & 1 == 1 { a } else { -a }, if k & 2 == 2 { a } else { -a }, if k & 4 == 4 { a } else { -a }]
            })
            .collect();
        let f = [
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ];
        SurfaceModel::new(&v, &f).unwrap()
    }

    fn shifted(z: f64) -> [f64; 16] {
        [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, z, 0.0, 0.0, 0.0, 1.0]
    }

    #[test]
    fn depths_equal_ray_casts_and_the_nearest_target_wins() {
        let k = Pinhole { fx: 80.0, fy: 90.0, cx: 31.37, cy: 23.21, skew: 0.5 };
        let (w, h) = (64, 48);
        let near = cube(10.0);
        let far = cube(30.0);
        let targets = [
            Target { model: &far, model_to_camera: shifted(120.0) },
            Target { model: &near, model_to_camera: shifted(60.0) },
        ];
        let grid = PixelGrid::new(k, w, h, None).unwrap();
        let r = render(&targets, &grid, f64::INFINITY, true).unwrap();
        let (mut hits, mut near_hits) = (0, 0);
        for p in 0..w * h {
            let [x, y] = k.ray((p % w) as f64, (p / w) as f64);
            // the reference: both models' float64 ray casts, the nearest
            let cast = |m: &SurfaceModel, z: f64| {
                m.raycast([0.0, 0.0, -z], [x, y, 1.0], f64::INFINITY, false)
                    .map(|hit| hit.distance / (x * x + y * y + 1.0).sqrt())
            };
            let (a, b) = (cast(&far, 120.0), cast(&near, 60.0));
            let want = match (a, b) {
                (Some(a), Some(b)) => Some(if b <= a { (b, 1) } else { (a, 0) }),
                (Some(a), None) => Some((a, 0)),
                (None, Some(b)) => Some((b, 1)),
                (None, None) => None,
            };
            match want {
                Some((z, t)) => {
                    assert!((r.depth[p] - z).abs() < 1e-9, "pixel {p}: {} vs {z}", r.depth[p]);
                    assert_eq!(r.target[p], t);
                    hits += 1;
                    near_hits += (t == 1) as usize;
                    let n = r.normal.as_ref().unwrap()[p];
                    assert!((dot(n, n) - 1.0).abs() < 1e-12 && n[2] < 0.0, "pixel {p}: normal {n:?} faces away");
                }
                None => assert!(r.depth[p].is_nan() && r.target[p] == -1 && r.triangle[p] == -1, "pixel {p}"),
            }
        }
        assert!(hits > w * h / 2 && near_hits > 100 && near_hits < hits, "{hits} hits, {near_hits} on the near box");
        // the same with every ray given, and the far box alone within 100 mm: nothing
        let rays: Vec<[f64; 2]> = (0..w * h).map(|p| k.ray((p % w) as f64, (p / w) as f64)).collect();
        let given = render(&targets, &PixelGrid::new(k, w, h, Some(&rays)).unwrap(), f64::INFINITY, true).unwrap();
        let bits = |r: &Rendered| {
            (r.depth.iter().map(|z| z.to_bits()).collect::<Vec<_>>(), r.target.clone(), r.triangle.clone())
        };
        assert_eq!(bits(&given), bits(&r));
        let only_far = render(&targets[..1], &grid, 80.0, false).unwrap();
        assert!(only_far.depth.iter().all(|z| z.is_nan()));
    }

    #[test]
    fn a_camera_inside_a_box_sees_its_walls() {
        let k = Pinhole { fx: 20.0, fy: 20.0, cx: 15.5, cy: 11.5, skew: 0.0 };
        let m = cube(10.0);
        let r = render(
            &[Target { model: &m, model_to_camera: shifted(0.0) }],
            &PixelGrid::new(k, 32, 24, None).unwrap(),
            f64::INFINITY,
            false,
        )
        .unwrap();
        for p in 0..32 * 24 {
            let [x, y] = k.ray((p % 32) as f64, (p / 32) as f64);
            // the wall ahead: z = 10, unless the ray leaves by a side first
            let want = 10.0f64.min(10.0 / x.abs()).min(10.0 / y.abs());
            assert!((r.depth[p] - want).abs() < 1e-9, "pixel {p}: {} vs {want}", r.depth[p]);
        }
    }

    #[test]
    fn bad_cameras_are_refused() {
        let m = cube(1.0);
        let t = [Target { model: &m, model_to_camera: shifted(10.0) }];
        let k = Pinhole { fx: 10.0, fy: 10.0, cx: 1.0, cy: 1.0, skew: 0.0 };
        assert!(PixelGrid::new(Pinhole { fx: 0.0, ..k }, 4, 4, None).is_err());
        assert!(PixelGrid::new(Pinhole { cx: f64::NAN, ..k }, 4, 4, None).is_err());
        assert!(PixelGrid::new(k, 0, 4, None).is_err());
        assert!(PixelGrid::new(k, 4, 4, Some(&[[0.0; 2]; 3])).is_err());
        assert!(render(&t, &PixelGrid::new(k, 4, 4, None).unwrap(), 0.0, false).is_err());
        let mut skewed = shifted(10.0);
        skewed[0] = 2.0;
        assert!(render(
            &[Target { model: &m, model_to_camera: skewed }],
            &PixelGrid::new(k, 4, 4, None).unwrap(),
            1.0,
            false
        )
        .is_err());
        let spread: Vec<[f64; 2]> = (0..16).map(|i| [i as f64 * 10.0, 0.0]).collect();
        assert!(PixelGrid::new(k, 4, 4, Some(&spread)).err().unwrap().to_string().contains("fisheye"));
    }
}
