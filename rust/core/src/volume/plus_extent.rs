//! Where a row of frame pixels enters and leaves the output volume, computed exactly as PLUS's
//! optimised reconstructor does (`vtkUltraFindExtent` and its helpers). PLUS inserts only the
//! pixels between the two ends it finds, so a compatible implementation must find the same
//! ends, including where PLUS's approximations cut a row short.

use super::fixed::{round_fixed, Fixed};

/// Position of pixel `r` of the row along volume axis `ai`, rounded as PLUS rounds.
#[inline]
fn rounded(point: &[Fixed; 3], axis: &[Fixed; 3], ai: usize, r: i32) -> i32 {
    round_fixed(point[ai].add(axis[ai].mul_int(r)))
}

/// A start for the searches below: PLUS starts from an estimate and walks to the answer, which
/// does not depend on where the walk starts (the position is monotonic along the row).
fn estimate(point: &[Fixed; 3], axis: &[Fixed; 3], limit: i32, ai: usize, ext: [i32; 2]) -> i32 {
    let a = axis[ai].to_f64();
    if a == 0.0 {
        return ext[0];
    }
    let r = (limit as f64 - point[ai].to_f64()) / a;
    if !r.is_finite() || r < ext[0] as f64 {
        ext[0]
    } else if r > ext[1] as f64 {
        ext[1]
    } else {
        r as i32
    }
}

/// First pixel (in the direction of `sign`) whose rounded position reaches `limit[ai]`.
fn intersection_low(
    point: &[Fixed; 3],
    axis: &[Fixed; 3],
    sign: &[i32; 3],
    limit: &[i32; 3],
    ai: usize,
    ext: [i32; 2],
) -> i32 {
    let s = sign[ai];
    let mut r = estimate(point, axis, limit[ai], ai, ext);
    while ((s < 0 && r > ext[0]) || (s > 0 && r < ext[1])) && rounded(point, axis, ai, r) < limit[ai] {
        r += s;
    }
    while ((s > 0 && r > ext[0]) || (s < 0 && r < ext[1])) && rounded(point, axis, ai, r - s) >= limit[ai] {
        r -= s;
    }
    r
}

/// Last pixel (in the direction of `sign`) whose rounded position stays within `limit[ai]`.
fn intersection_high(
    point: &[Fixed; 3],
    axis: &[Fixed; 3],
    sign: &[i32; 3],
    limit: &[i32; 3],
    ai: usize,
    ext: [i32; 2],
) -> i32 {
    let s = sign[ai];
    let mut r = estimate(point, axis, limit[ai], ai, ext);
    while ((s > 0 && r > ext[0]) || (s < 0 && r < ext[1])) && rounded(point, axis, ai, r) > limit[ai] {
        r -= s;
    }
    while ((s < 0 && r > ext[0]) || (s > 0 && r < ext[1])) && rounded(point, axis, ai, r + s) <= limit[ai] {
        r += s;
    }
    r
}

/// Whether pixel `r` is inside the volume along the two axes other than `ai`.
fn is_bounded(point: &[Fixed; 3], axis: &[Fixed; 3], min: &[i32; 3], max: &[i32; 3], ai: usize, r: i32) -> bool {
    let bi = (ai + 1) % 3;
    let ci = (ai + 2) % 3;
    let bp = rounded(point, axis, bi, r);
    let cp = rounded(point, axis, ci, r);
    bp >= min[bi] && bp <= max[bi] && cp >= min[ci] && cp <= max[ci]
}

fn finish(mut start: i32, mut end: i32, sign: i32, ext: [i32; 2]) -> (i32, i32) {
    if sign < 0 {
        std::mem::swap(&mut start, &mut end);
    }
    if start < ext[0] {
        start = ext[0];
    }
    if end > ext[1] {
        end = ext[1];
    }
    if start > end {
        return (ext[0], ext[0] - 1);
    }
    (start, end)
}

/// The pixel range `[start, end]` of a row (from `point`, stepping by `axis` per pixel, in
/// volume index units) that PLUS inserts into a volume of index bounds `min..=max`; `ext` is
/// the row's pixel range. An empty range is `(ext[0], ext[0] - 1)`.
pub fn find_extent(point: &[Fixed; 3], axis: &[Fixed; 3], min: &[i32; 3], max: &[i32; 3], ext: [i32; 2]) -> (i32, i32) {
    let mut sign = [0i32; 3];
    for i in 0..3 {
        sign[i] = if point[i] <= point[i].add(axis[i]) { 1 } else { -1 };
    }
    let abs = |v: Fixed| if v.0 < 0 { Fixed(v.0.wrapping_neg()) } else { v };
    let mut ix = 0;
    for i in 1..3 {
        if abs(axis[i]) > abs(axis[ix]) {
            ix = i;
        }
    }
    let mut iy = if ix > 1 { ix - 2 } else { ix + 1 };
    let mut iz = if ix > 0 { ix - 1 } else { ix + 2 };
    if abs(axis[iy]) > abs(axis[iz]) {
        std::mem::swap(&mut iy, &mut iz);
    }

    let low = |lim: &[i32; 3], ai| intersection_low(point, axis, &sign, lim, ai, ext);
    let high = |lim: &[i32; 3], ai| intersection_high(point, axis, &sign, lim, ai, ext);
    let bounded = |ai, r| is_bounded(point, axis, min, max, ai, r);

    let mut start = low(min, ix);
    let mut end = high(max, ix);
    let mut i1 = [0i32; 3];
    let mut i2 = [0i32; 3];
    for i in 0..3 {
        i1[i] = rounded(point, axis, i, start);
        i2[i] = rounded(point, axis, i, end);
    }

    // passed through the x face: check the opposing face
    if bounded(ix, start) {
        if bounded(ix, end) {
            return finish(start, end, sign[ix], ext);
        }
        if i2[iy] < min[iy] {
            end = low(min, iy);
            if bounded(iy, end) {
                return finish(start, end, sign[ix], ext);
            }
        } else if i2[iy] > max[iy] {
            end = high(max, iy);
            if bounded(iy, end) {
                return finish(start, end, sign[ix], ext);
            }
        }
        if i2[iz] < min[iz] {
            end = low(min, iz);
            if bounded(iz, end) {
                return finish(start, end, sign[ix], ext);
            }
        } else if i2[iz] > max[iz] {
            end = high(max, iz);
            if bounded(iz, end) {
                return finish(start, end, sign[ix], ext);
            }
        }
    }

    // passed through the opposite x face
    if bounded(ix, end) {
        if i1[iy] < min[iy] {
            start = low(min, iy);
            if bounded(iy, start) {
                return finish(start, end, sign[ix], ext);
            }
        } else if i1[iy] > max[iy] {
            start = high(max, iy);
            if bounded(iy, start) {
                return finish(start, end, sign[ix], ext);
            }
        }
        if i1[iz] < min[iz] {
            start = low(min, iz);
            if bounded(iz, start) {
                return finish(start, end, sign[ix], ext);
            }
        } else if i1[iz] > max[iz] {
            start = high(max, iz);
            if bounded(iz, start) {
                return finish(start, end, sign[ix], ext);
            }
        }
    }

    // the line might pass through the bottom face
    if (i1[iy] >= min[iy] && i2[iy] < min[iy]) || (i1[iy] < min[iy] && i2[iy] >= min[iy]) {
        start = low(min, iy);
        if bounded(iy, start) {
            // and the top face
            if (i1[iy] <= max[iy] && i2[iy] > max[iy]) || (i1[iy] > max[iy] && i2[iy] <= max[iy]) {
                end = high(max, iy);
                if bounded(iy, end) {
                    return finish(start, end, sign[iy], ext);
                }
            }
            // or the in-to-screen face
            if (i1[iz] < min[iz] && i2[iy] < min[iy]) || (i2[iz] < min[iz] && i1[iy] < min[iy]) {
                end = low(min, iz);
                if bounded(iz, end) {
                    return finish(start, end, sign[iy], ext);
                }
            } else if (i1[iz] > max[iz] && i2[iy] < min[iy]) || (i2[iz] > max[iz] && i1[iy] < min[iy]) {
                end = high(max, iz);
                if bounded(iz, end) {
                    return finish(start, end, sign[iy], ext);
                }
            }
        }
    }

    // the line might pass through the top face
    if (i1[iy] <= max[iy] && i2[iy] > max[iy]) || (i1[iy] > max[iy] && i2[iy] <= max[iy]) {
        end = high(max, iy);
        if bounded(iy, end) {
            if (i1[iz] < min[iz] && i2[iy] > max[iy]) || (i2[iz] < min[iz] && i1[iy] > max[iy]) {
                start = low(min, iz);
                if bounded(iz, start) {
                    return finish(start, end, sign[iy], ext);
                }
            } else if (i1[iz] > max[iz] && i2[iy] > max[iy]) || (i2[iz] > max[iz] && i1[iy] > max[iy]) {
                start = high(max, iz);
                if bounded(iz, start) {
                    return finish(start, end, sign[iy], ext);
                }
            }
        }
    }

    // the line might pass through the in-to-screen face
    if (i1[iz] >= min[iz] && i2[iz] < min[iz]) || (i1[iz] < min[iz] && i2[iz] >= min[iz]) {
        start = low(min, iz);
        if bounded(iz, start) && (i1[iz] > max[iz] || i2[iz] > max[iz]) {
            end = high(max, iz);
            if bounded(iz, end) {
                return finish(start, end, sign[iz], ext);
            }
        }
    }

    (ext[0], ext[0] - 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fx(v: [f64; 3]) -> [Fixed; 3] {
        v.map(Fixed::from_f64)
    }

    #[test]
    fn row_inside_the_volume_is_whole() {
        let (s, e) = find_extent(&fx([1.0, 2.0, 3.0]), &fx([0.1, 0.0, 0.0]), &[0; 3], &[10, 10, 10], [0, 50]);
        assert_eq!((s, e), (0, 50));
    }

    #[test]
    fn row_is_cut_where_it_leaves() {
        // x = -2 + 0.5 r: rounds to >= 0 from r = 3 (x = -0.5 rounds up), to <= 10 until r = 24
        let (s, e) = find_extent(&fx([-2.0, 2.0, 3.0]), &fx([0.5, 0.0, 0.0]), &[0; 3], &[10, 10, 10], [0, 50]);
        assert_eq!((s, e), (3, 24));
        // the same row walked backwards
        let (s, e) = find_extent(&fx([22.0, 2.0, 3.0]), &fx([-0.5, 0.0, 0.0]), &[0; 3], &[10, 10, 10], [0, 50]);
        assert_eq!((s, e), (24, 45)); // x = -0.5 at r = 45 rounds up to 0
    }

    #[test]
    fn row_outside_is_empty() {
        let (s, e) = find_extent(&fx([1.0, 20.0, 3.0]), &fx([0.1, 0.0, 0.0]), &[0; 3], &[10, 10, 10], [0, 50]);
        assert!(s > e);
    }
}
