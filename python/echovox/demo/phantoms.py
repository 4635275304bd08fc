"""Mass phantoms of other makes than :mod:`echovox.demo.mass`'s, built to differ from it the
ways real B-mode does: speckle that belongs to the tissue (a scatterer volume every frame
samples, so neighbouring frames see the same speckle) with its own statistics and correlation
lengths, mass contrast from 1.5x to 3x and hypoechoic masses with posterior enhancement, a
strong reflector below or beside the mass with its shadow, attenuation with depth and a
time-gain compensation that only partly undoes it, log compression with a noise floor, and a
mass touching the search rectangle's edge.

Each phantom is a :class:`PhantomSpec` in :data:`PHANTOMS`; :func:`simulate_phantom_sweep`
sweeps it with the freehand demo's probe (0.2 mm pixels, 40 x 60 mm images) and returns the
same :class:`~echovox.demo.mass.MassSweep` as ``simulate_mass_sweep``, carrying its search
rectangle and polarity, so ``evaluate_mass_sweep`` evaluates any of them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import transforms
from .._checks import ArrayLike
from .._repr import summarised
from .mass import MassSweep, tracked_sequence
from .sweep import HEIGHT, PIXEL, WIDTH, hand_sweep, image_to_probe

__all__ = ["PhantomSpec", "PHANTOMS", "simulate_phantom_sweep", "ellipsoid_extent"]


@summarised
@dataclass(frozen=True)
class PhantomSpec:
    """One phantom. The mass: an ellipsoid (``centre`` mm, ``axes`` semi-axes mm, ``tilt``
    axis * angle rad) whose scatterers echo ``contrast`` times the tissue's amplitude (below 1:
    hypoechoic), its boundary as sharp as the scatterer field. Speckle: complex scatterers on a
    ``grid`` mm lattice (``statistics`` "rayleigh": fully developed; "k": a K-distribution,
    scatterer power gamma-distributed of shape ``k_shape``, fewer effective scatterers), blurred
    by a Gaussian point spread of ``psf`` sigmas (lateral, elevational, axial, mm; 0 for none).
    Depth: ``attenuation`` dB/mm round trip, ``tgc`` the share of it the gain undoes, the mass's
    own extra attenuation ``mass_attenuation`` dB/mm (negative: a cyst's posterior enhancement).
    Reflectors: ``reflectors`` as (depth mm, lateral from, lateral to mm, amplitude, shadow
    amplitude), a specular plate across the sweep with its shadow beneath. The image:
    ``dynamic_range`` dB of log compression (None: the envelope, linear, ``linear_gain`` grey
    levels per tissue amplitude), a noise floor ``noise_db`` below the tissue at the skin. The
    search rectangle ``roi`` (x, y, width, height px; None: the mass's extent with a margin of
    ``roi_margin`` mm, 0 for a mass touching the rectangle's edges)."""

    name: str
    description: str
    contrast: float
    centre: tuple = (1.0, 0.0, 24.0)
    axes: tuple = (7.0, 5.5, 4.5)
    tilt: tuple = (0.25, -0.15, 0.4)
    grid: float = 0.2
    statistics: str = "rayleigh"
    k_shape: float = 4.0
    psf: tuple = (0.0, 0.0, 0.0)
    attenuation: float = 0.0
    tgc: float = 1.0
    mass_attenuation: float = 0.0
    reflectors: tuple = ((42.0, -100.0, 100.0, 8.0, 0.15),)
    dynamic_range: float | None = None
    linear_gain: float = 60.0
    noise_db: float = 60.0
    roi: tuple | None = (20, 40, 160, 140)
    roi_margin: float = 3.0
    frames: int = 80
    span: float = 9.0

    @property
    def polarity(self) -> str:
        """ "bright" for a mass echoing more than the tissue, "dark" for one echoing less."""
        return "bright" if self.contrast > 1 else "dark"


PHANTOMS: dict[str, PhantomSpec] = {
    s.name: s
    for s in (
        PhantomSpec(
            "speckle-volume",
            "seed 001's phantom of another make: a speckle volume at 0.2 mm every frame samples, a mass echoing "
            "2x the tissue, a bright floor below with its shadow, 80 frames, the envelope shown linearly at a low gain "
            "(the tissue's mean "
            "about 30 of 255)",
            2.0,
            linear_gain=33.0,
        ),
        PhantomSpec(
            "faint-attenuating",
            "a faint mass (1.5x) seen by a high-frequency probe (speckle correlated over 0.25 mm laterally, "
            "0.5 mm in elevation, 0.12 mm axially), attenuation 0.1 dB/mm with a time-gain compensation undoing 80% of "
            "it, 50 dB log "
            "compression, a noise floor",
            1.5,
            psf=(0.25, 0.5, 0.12),
            attenuation=0.1,
            tgc=0.8,
            dynamic_range=50.0,
            noise_db=45.0,
        ),
        PhantomSpec(
            "hypoechoic-shadowed",
            "a hypoechoic mass (0.5x) with posterior enhancement, a strong reflector beside it and above "
            "(a plate at 14 mm from 7 mm lateral) shadowing the tissue next to it, K-distributed speckle (few "
            "scatterers a cell) "
            "correlated over 0.35 / 0.6 / 0.2 mm, attenuation 0.08 dB/mm, TGC 70%, 55 dB log compression",
            0.5,
            statistics="k",
            k_shape=3.0,
            centre=(-2.0, 0.0, 25.0),
            axes=(6.0, 5.0, 4.0),
            tilt=(-0.2, 0.3, -0.5),
            psf=(0.35, 0.6, 0.2),
            attenuation=0.08,
            tgc=0.7,
            mass_attenuation=-0.06,
            reflectors=((14.0, 7.0, 100.0, 10.0, 0.1), (44.0, -100.0, 100.0, 6.0, 0.2)),
            dynamic_range=55.0,
            noise_db=50.0,
            roi=(10, 40, 180, 150),
        ),
        PhantomSpec(
            "bright-at-edge",
            "a strongly echoing mass (3x) touching the search rectangle's edges, a reflector 2 mm beneath it with "
            "its shadow, the coarse speckle of a low-frequency probe (0.45 / 0.9 / 0.25 mm), attenuation 0.06 dB/mm "
            "fully "
            "compensated, 60 dB log compression",
            3.0,
            centre=(3.0, 0.5, 22.0),
            axes=(6.5, 5.0, 4.0),
            tilt=(0.1, 0.35, 0.2),
            psf=(0.45, 0.9, 0.25),
            attenuation=0.06,
            tgc=1.0,
            reflectors=((28.4, -100.0, 100.0, 9.0, 0.25),),
            dynamic_range=60.0,
            noise_db=55.0,
            roi=None,
            roi_margin=0.0,
        ),
    )
}


def _rotation(spec: PhantomSpec) -> np.ndarray:
    return transforms.from_rotvec(np.asarray(spec.tilt, float))[:3, :3]


def ellipsoid_extent(axes: ArrayLike, rotation: ArrayLike, direction: ArrayLike) -> float:
    """How far an ellipsoid (semi-axes, rotation) reaches from its centre along ``direction``."""
    n = np.asarray(direction, float) / np.linalg.norm(direction)
    return float(np.linalg.norm(np.asarray(axes, float) * (np.asarray(rotation, float).T @ n)))


def _roi(spec: PhantomSpec, true_i2r: np.ndarray) -> tuple[int, int, int, int]:
    """The rectangle around every frame's cut through the mass, ``roi_margin`` mm outside it."""
    if spec.roi is not None:
        return tuple(spec.roi)
    r, c, a = _rotation(spec), np.asarray(spec.centre, float), np.asarray(spec.axes, float)
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    u, v = np.meshgrid(np.arange(WIDTH, dtype=float), np.arange(HEIGHT, dtype=float))
    pix = np.stack([u.ravel(), v.ravel(), np.zeros(u.size), np.ones(u.size)])
    for m in true_i2r:
        q = ((m @ pix)[:3].T - c) @ r / a
        inside = (q * q).sum(axis=1) < 1
        if inside.any():
            uv = pix[:2, inside]
            lo, hi = np.minimum(lo, uv.min(axis=1)), np.maximum(hi, uv.max(axis=1))
    margin = spec.roi_margin / PIXEL
    x0, y0 = int(np.floor(lo[0] - margin)), int(np.floor(lo[1] - margin))
    x1, y1 = int(np.ceil(hi[0] + margin)) + 1, int(np.ceil(hi[1] + margin)) + 1
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, WIDTH), min(y1, HEIGHT)
    return x0, y0, x1 - x0, y1 - y0


def _scatterers(spec: PhantomSpec, rng, lo: np.ndarray, shape: tuple) -> np.ndarray:
    """The complex scatterer volume (z, y, x) on the ``grid``: the mass's echogenicity times
    Rayleigh or K scatterers, blurred by the point spread."""
    from scipy import ndimage

    g = spec.grid
    z, y, x = (lo[i] + g * np.arange(shape[2 - i]) for i in (2, 1, 0))
    r, c, a = _rotation(spec), np.asarray(spec.centre, float), np.asarray(spec.axes, float)
    field = (rng.standard_normal(shape, dtype=np.float32) + 1j * rng.standard_normal(shape, dtype=np.float32)).astype(
        np.complex64
    )
    if spec.statistics == "k":
        field *= np.sqrt(rng.gamma(spec.k_shape, 1.0 / spec.k_shape, size=shape)).astype(np.float32)
    # the echogenicity, plane by plane (z) to keep the memory small
    yy, xx = np.meshgrid(y, x, indexing="ij")
    for k, depth in enumerate(z):
        q = (np.stack([xx, yy, np.full_like(xx, depth)], axis=-1) - c) @ r / a
        inside = (q * q).sum(axis=-1) < 1
        field[k][inside] *= spec.contrast
    sigma = [s / g for s in (spec.psf[2], spec.psf[1], spec.psf[0])]
    if any(s > 0 for s in sigma):
        re = ndimage.gaussian_filter(field.real, sigma, mode="nearest")
        im = ndimage.gaussian_filter(field.imag, sigma, mode="nearest")
        norm = np.sqrt(np.prod([np.sqrt(4 * np.pi) * s if s > 0 else 1.0 for s in sigma]))
        field = ((re + 1j * im) * norm).astype(np.complex64)
    return field


def simulate_phantom_sweep(
    phantom: "str | PhantomSpec",
    frames: int | None = None,
    tracking_noise_mm: float = 0.0,
    tracking_noise_deg: float = 0.0,
    seed: int = 11,
) -> MassSweep:
    """A tracked sweep over ``phantom`` (a name of :data:`PHANTOMS` or a :class:`PhantomSpec`):
    ``frames`` (the phantom's by default) along y over +-``span`` mm with hand tremor, each
    frame sampling the phantom's scatterer volume; normal tracking noise per frame
    (``tracking_noise_mm``, ``tracking_noise_deg``) on the recorded poses. The result's
    ``roi`` and ``polarity`` are the phantom's."""
    from scipy import ndimage

    spec = PHANTOMS[phantom] if isinstance(phantom, str) and phantom in PHANTOMS else phantom
    if not isinstance(spec, PhantomSpec):
        raise ValueError(f"phantom must be one of {sorted(PHANTOMS)} or a PhantomSpec, got {phantom!r}")
    frames = spec.frames if frames is None else int(frames)
    if frames < 2:
        raise ValueError(f"frames must be at least 2, got {frames}")
    rng = np.random.default_rng(seed)
    probe_to_ref = hand_sweep(rng, frames, spec.span, wobble=(0.4, 0.1, 0.2), tilt_deg=(1.0, 1.0, 0.5))
    ref_to_tracker = transforms.from_euler("zyx", [0.3, 0.1, -0.05], [200.0, 50.0, -700.0])
    true_i2r = probe_to_ref @ image_to_probe()
    u, v = np.meshgrid(np.arange(WIDTH, dtype=float), np.arange(HEIGHT, dtype=float))
    pix = np.stack([u.ravel(), v.ravel(), np.zeros(u.size), np.ones(u.size)])
    corners = np.array(
        [[0, 0, 0, 1], [WIDTH - 1, 0, 0, 1], [0, HEIGHT - 1, 0, 1], [WIDTH - 1, HEIGHT - 1, 0, 1]], float
    ).T
    reach = np.concatenate([(m @ corners)[:3].T for m in true_i2r])
    lo = reach.min(axis=0) - 1.0
    shape = tuple(int(np.ceil(n)) + 1 for n in ((reach.max(axis=0) + 1.0 - lo) / spec.grid)[::-1])
    field = _scatterers(spec, rng, lo, shape)
    r, c, a = _rotation(spec), np.asarray(spec.centre, float), np.asarray(spec.axes, float)
    depth = v.ravel() * PIXEL  # along the beam, mm from the skin
    gain_db = -spec.attenuation * depth * (1.0 - spec.tgc)
    noise = 10 ** (-spec.noise_db / 20)
    images = np.empty((frames, HEIGHT, WIDTH), np.uint8)
    for i in range(frames):
        p = (true_i2r[i] @ pix)[:3].T
        idx = ((p - lo) / spec.grid)[:, ::-1].T
        s = ndimage.map_coordinates(field.real, idx, order=1, mode="nearest") + 1j * ndimage.map_coordinates(
            field.imag, idx, order=1, mode="nearest"
        )
        if not any(spec.psf):
            # between independent lattice scatterers, interpolation lowers the variance by the
            # weights' sum of squares: undone, so every pixel's speckle has the lattice's statistics
            t = idx - np.floor(idx)
            s /= np.sqrt(np.prod((1 - t) ** 2 + t**2, axis=0))
        q = (p - c) @ r / a
        inside = ((q * q).sum(axis=1) < 1).reshape(HEIGHT, WIDTH)
        # the mass's own attenuation along each column above a pixel (posterior enhancement or shadow)
        path = np.cumsum(inside, axis=0).ravel() * PIXEL
        amp_db = gain_db - spec.mass_attenuation * path
        amp = 10 ** (amp_db / 20)
        echo = np.zeros(len(p))
        shade = np.ones(len(p))
        for d0, x0, x1, strength, shadow in spec.reflectors:
            across = (p[:, 0] >= x0) & (p[:, 0] <= x1)
            d = p[:, 2] - d0
            echo += across * strength * np.exp(-0.5 * (d / 0.4) ** 2) * (0.8 + 0.4 * rng.random(len(p)))
            shade *= np.where(across & (d > 0.6), shadow, 1.0)
        # the reflector's echo and the tissue's, attenuated; the noise floor added before the gain
        rx = (s * shade + echo) * 10 ** (-spec.attenuation * depth / 20) + noise * (
            rng.standard_normal(len(p)) + 1j * rng.standard_normal(len(p))
        ) / np.sqrt(2)
        env = np.abs(rx) * amp * 10 ** (spec.attenuation * depth / 20) / np.sqrt(2)
        if spec.dynamic_range is None:
            img = env * spec.linear_gain
        else:
            # tissue at about 60% of the display, the reflector saturating
            db = 20 * np.log10(np.maximum(env, 1e-12))
            img = 255.0 * (db + 0.6 * spec.dynamic_range) / spec.dynamic_range
        images[i] = np.clip(img, 0, 255).reshape(HEIGHT, WIDTH).astype(np.uint8)
    seq, recorded = tracked_sequence(
        images, probe_to_ref, ref_to_tracker, rng, tracking_noise_mm, tracking_noise_deg, f"echovox {spec.name}"
    )
    return MassSweep(
        seq, true_i2r, recorded, c.copy(), a.copy(), r, roi=_roi(spec, true_i2r), polarity=spec.polarity, name=spec.name
    )
