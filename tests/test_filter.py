import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import savgol_filter

import echovox as ev


@pytest.mark.parametrize(
    "window,polyorder,deriv", [(5, 2, 0), (11, 3, 0), (21, 4, 1), (7, 2, 2), (21, 5, 0), (3, 0, 0)]
)
def test_equals_scipy_interp_mode(window, polyorder, deriv):
    rng = np.random.default_rng(window)
    x = np.cumsum(rng.normal(size=(400, 3)), axis=0) * 10
    got = ev.savgol(x, window, polyorder, deriv=deriv, delta=0.005)
    ref = savgol_filter(x, window, polyorder, deriv=deriv, delta=0.005, axis=0, mode="interp")
    scale = np.abs(ref).max()
    np.testing.assert_allclose(got, ref, atol=1e-12 * max(scale, 1.0), rtol=0)


def _exact_weights(window, polyorder, pos):
    """Least-squares smoothing weights at ``pos`` in exact rational arithmetic."""
    from fractions import Fraction

    a = [[Fraction(k - pos) ** j for j in range(polyorder + 1)] for k in range(window)]
    m = polyorder + 1
    ata = [
        [sum(a[k][i] * a[k][j] for k in range(window)) for j in range(m)] + [Fraction(int(i == 0))] for i in range(m)
    ]
    for c in range(m):  # Gauss-Jordan on the normal equations: solve (A^T A) y = e0
        piv = next(r for r in range(c, m) if ata[r][c] != 0)
        ata[c], ata[piv] = ata[piv], ata[c]
        ata[c] = [v / ata[c][c] for v in ata[c]]
        for r in range(m):
            if r != c and ata[r][c] != 0:
                ata[r] = [vr - ata[r][c] * vc for vr, vc in zip(ata[r], ata[c])]
    y = [row[-1] for row in ata]
    return np.array([float(sum(y[j] * a[k][j] for j in range(m))) for k in range(window)])


@pytest.mark.parametrize("window,polyorder", [(31, 5), (51, 6)])
def test_large_windows_use_exact_weights(window, polyorder):
    """For large windows scipy's own weights carry errors near 1e-13 (its Vandermonde matrix is
    unscaled); echovox's match exact least squares to 1e-14, centre and edges alike."""
    n, half = 2 * window + 1, window // 2
    response = ev.savgol(np.eye(n), window, polyorder, axis=0)  # response[i, j]: weight of x[j] in y[i]
    for row, start, pos in ((window, window - half, half), (0, 0, 0), (n - 1, n - window, window - 1)):
        weights = response[row, start : start + window]
        np.testing.assert_allclose(weights, _exact_weights(window, polyorder, pos), atol=1e-14, rtol=0)


def test_any_axis_and_shape():
    x = np.random.default_rng(3).normal(size=(4, 50, 2))
    got = ev.savgol(x, 9, 3, axis=1)
    np.testing.assert_allclose(got, savgol_filter(x, 9, 3, axis=1, mode="interp"), atol=1e-12)
    np.testing.assert_allclose(ev.savgol(x[0, :, 0], 9, 3), savgol_filter(x[0, :, 0], 9, 3), atol=1e-12)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(window=4, polyorder=2), "odd"),
        (dict(window=5, polyorder=5), "polyorder"),
        (dict(window=101, polyorder=2), "exceed"),
    ],
)
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ev.savgol(np.zeros(50), **kwargs)


def test_non_finite_input():
    x = np.zeros(20)
    x[4] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        ev.savgol(x, 5, 2)


def test_stream_equals_last_point_of_a_causal_fit():
    rng = np.random.default_rng(7)
    x = np.cumsum(rng.normal(size=(60, 3)), axis=0)
    s = ev.SavgolStream(9, 2, dim=3)
    for i in range(len(x)):
        y = s.push(x[i])
        k = min(i + 1, 9)
        seg = x[i + 1 - k : i + 1]
        order = min(2, k - 1)
        tt = np.arange(k)
        ref = np.array([np.polyval(np.polyfit(tt, seg[:, c], order), k - 1) for c in range(3)])
        np.testing.assert_allclose(y, ref, atol=1e-9)
    assert s.count == 9


def test_stream_reset_and_bad_samples():
    s = ev.SavgolStream(5, 2, dim=2)
    s.push([1.0, 2.0])
    s.push([2.0, 3.0])
    with pytest.raises(ValueError, match="not finite"):
        s.push([np.nan, 0.0])
    assert s.count == 2
    with pytest.raises(ValueError, match="2 values"):
        s.push([1.0, 2.0, 3.0])
    s.reset()
    np.testing.assert_array_equal(s.push([5.0, 6.0]), [5.0, 6.0])
    with pytest.raises(ValueError):
        ev.SavgolStream(4, 2)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(1, 7).map(lambda h: 2 * h + 1), st.integers(0, 4), st.lists(st.floats(-5, 5), min_size=5, max_size=5)
)
def test_polynomials_pass_through(window, polyorder, coef):
    polyorder = min(polyorder, window - 1)
    t = np.linspace(-1, 1, 40)
    y = np.polyval(coef[: polyorder + 1], t)
    np.testing.assert_allclose(ev.savgol(y, window, polyorder), y, atol=1e-9)


def test_savgol_stream_push_takes_any_vector_form_alike():
    """A float64 vector goes straight to the engine; a list, other dtypes, a strided view, a
    big-endian array and a (3, 1) column give the same outputs; bad samples leave the state
    as it was."""
    rng = np.random.default_rng(5)
    x = rng.normal(size=(30, 3))
    forms = [
        lambda r: r.copy(),
        lambda r: r.tolist(),
        lambda r: tuple(r),
        lambda r: np.repeat(r, 2)[::2],
        lambda r: r.astype(">f8"),
        lambda r: r.reshape(3, 1),
    ]
    want = None
    for form in forms:
        s = ev.SavgolStream(7, 2, dim=3)
        got = np.array([s.push(form(row)) for row in x])
        if want is None:
            want = got
        assert np.array_equal(got, want)
    s = ev.SavgolStream(7, 2, dim=3)
    s.push(x[0])
    for bad, error in (
        ([1.0, 2.0], ValueError),
        (np.array([1.0, np.inf, 2.0]), ValueError),
        ("abc", TypeError),
        (np.zeros(4), ValueError),
    ):
        with pytest.raises(error):
            s.push(bad)
    assert s.count == 1 and np.array_equal(s.push(x[1]), want[1])
