//! Which pixels of a row segment land inside an interval of positions: the exact ends of the
//! sub-segment, shared by the nearest-neighbour and trilinear insertion loops (a leaf module:
//! it depends on nothing else in the volume module).

/// Smallest `u` in `a..=b` with `pred(u)` (false then true along `u`), or `b + 1`.
fn first_true(a: i32, b: i32, pred: &dyn Fn(i32) -> bool) -> i32 {
    let (mut lo, mut hi) = (a, b + 1);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if pred(mid) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    lo
}

/// The pixels `u` of `a..=b` with `lo <= base + step * u < hi` (the position itself, as the
/// trilinear loop computes it), as an interval.
pub(super) fn position_span(base: f64, step: f64, lo: f64, hi: f64, a: i32, b: i32) -> (i32, i32) {
    span_where(|u| base + step * u as f64, step, lo, hi, a, b)
}

/// The pixels `u` of `a..=b` with `lo <= q(u) < hi` for `q(u)` close to `q(0) + step * u` and
/// monotonic along `step`'s sign. Each end is estimated in closed form and then moved to the
/// exact pixel with `q` itself (falling back to a binary search when the estimate is off).
pub(super) fn span_where(q: impl Fn(i32) -> f64, step: f64, lo: f64, hi: f64, a: i32, b: i32) -> (i32, i32) {
    if a > b {
        return (a, a - 1);
    }
    if step == 0.0 {
        let v = q(a);
        return if v >= lo && v < hi { (a, b) } else { (a, a - 1) };
    }
    let q0 = q(0);
    // the smallest u in a..=b+1 where a predicate false-then-true along u holds
    let first = |pred: &dyn Fn(i32) -> bool, target: f64| -> i32 {
        let guess = ((target - q0) / step).ceil();
        let mut u = if guess.is_finite() { guess.clamp(a as f64, b as f64 + 1.0) as i32 } else { a };
        for _ in 0..4 {
            if u > a && pred(u - 1) {
                u -= 1;
            } else if u <= b && !pred(u) {
                u += 1;
            } else {
                return u;
            }
        }
        first_true(a, b, pred)
    };
    let (start, end) = if step > 0.0 {
        (first(&|u| q(u) >= lo, lo), first(&|u| q(u) >= hi, hi))
    } else {
        (first(&|u| q(u) < hi, hi), first(&|u| q(u) < lo, lo))
    };
    (start, end - 1)
}
