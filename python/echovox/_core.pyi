"""Type stub of the native module echovox._core (built from rust/python)."""

import numpy as np
from numpy.typing import NDArray

__version__: str

def resample_poses(
    times: NDArray[np.float64], poses: NDArray[np.float64], query_times: NDArray[np.float64], max_gap: float
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]: ...
def nearest_indices(
    times: NDArray[np.float64], query_times: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]: ...
def savgol(x: NDArray[np.float64], window: int, polyorder: int, deriv: int, delta: float) -> NDArray[np.float64]: ...
def rigid_register(
    source: NDArray[np.float64], target: NDArray[np.float64], weights: NDArray[np.float64] | None, scale: bool
) -> tuple[NDArray[np.float64], float, float, NDArray[np.float64]]: ...

class SavgolStream:
    def __init__(self, window: int, polyorder: int, dim: int) -> None: ...
    def push(self, sample: NDArray[np.float64]) -> NDArray[np.float64]: ...
    def reset(self) -> None: ...
    @property
    def window(self) -> int: ...
    @property
    def dim(self) -> int: ...
    @property
    def count(self) -> int: ...

class Reconstructor:
    """Voxel compounding engine; use echovox.VolumeReconstructor, which checks arguments."""

    def __init__(
        self,
        dtype: str,
        origin: list[float],
        spacing: list[float],
        dims: list[int],
        width: int,
        height: int,
        comps: int,
        interpolation: str,
        compounding: str,
        clip: list[float] | None,
        fan: list[float] | None,
        pixel_rejection: float | None,
        plus_compatible: bool,
        pixel_spacing: list[float],
        importance: NDArray[np.uint8] | None,
        threads: int | None,
        max_bytes: int,
    ) -> None: ...
    def insert_many(self, frames: NDArray, matrices: NDArray[np.float64], valid: NDArray[np.bool_]) -> int: ...
    def snapshot(self) -> tuple[NDArray, NDArray]: ...
    def values(self) -> NDArray: ...
    def accumulation(self) -> NDArray: ...
    def fill_holes(self, methods: list[tuple[str, float, float, float]]) -> tuple[NDArray, int]: ...
    @property
    def frames_inserted(self) -> int: ...
    @property
    def overflow(self) -> int: ...
    @property
    def threads(self) -> int: ...

class SurfaceModel:
    def __init__(
        self,
        vertices: NDArray[np.float64],
        faces: NDArray[np.uint32],
        band: tuple[float, float, int, int] | None = None,
    ) -> None: ...
    @property
    def band_options(self) -> tuple[float, float, int, int] | None: ...
    def build_band(self) -> tuple[int, int, int, int, int, int, int] | None: ...
    @property
    def band_stats(self) -> tuple[int, int, int, int, int, int, int] | None: ...
    @property
    def mean_edge(self) -> float: ...
    def closest_points(
        self, points: NDArray[np.float64], max_distance: float, use_band: bool = True
    ) -> tuple[
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.int64],
        NDArray[np.int8],
        NDArray[np.float64],
        NDArray[np.bool_],
        NDArray[np.float64],
    ]: ...
    def nearest_vertices(
        self, points: NDArray[np.float64], max_distance: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], NDArray[np.float64], NDArray[np.bool_]]: ...
    def raycast(
        self, origins: NDArray[np.float64], directions: NDArray[np.float64], max_distance: float, cull_back_faces: bool
    ) -> tuple[
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.int64],
        NDArray[np.float64],
        NDArray[np.bool_],
        NDArray[np.bool_],
    ]: ...
    @staticmethod
    def from_points(points: NDArray[np.float64], normals: NDArray[np.float64]) -> SurfaceModel: ...
    @property
    def has_surface(self) -> bool: ...
    @property
    def degenerate_triangles(self) -> int: ...
    @property
    def n_triangles(self) -> int: ...
    @property
    def n_vertices(self) -> int: ...

def icp_register(
    model: SurfaceModel,
    points: NDArray[np.float64],
    init: NDArray[np.float64],
    weights: NDArray[np.float64] | None,
    options: IcpOptions,
) -> tuple[NDArray[np.float64], int, str, float, float, NDArray[np.bool_], float, NDArray[np.float64]]: ...

# (max_iterations, max_distance, kernel, kernel_scale, trim_fraction, correspondence, tolerance)
IcpOptions = tuple[int, float, int, float, float, int, float]

def track_status_names() -> list[str]: ...

class BoneTracker:
    def __init__(
        self,
        model: SurfaceModel,
        init: NDArray[np.float64],
        max_speed: float,
        jitter: float,
        min_points: int,
        options: IcpOptions,
    ) -> None: ...
    def update(
        self, points: NDArray[np.float64], weights: NDArray[np.float64] | None, timestamp: float
    ) -> tuple[NDArray[np.float64], str, float, float, int, bool, float, int, bool]: ...
    def update_many(
        self, points: NDArray[np.float64], weights: NDArray[np.float64] | None, timestamps: NDArray[np.float64]
    ) -> tuple[
        NDArray[np.float64],
        NDArray[np.int8],
        NDArray[np.float64],
        NDArray[np.uint32],
        NDArray[np.bool_],
        NDArray[np.float64],
        NDArray[np.uint32],
        NDArray[np.bool_],
    ]: ...
    @property
    def pose(self) -> NDArray[np.float64]: ...
    @property
    def last_time(self) -> float | None: ...
    def reset(self, pose: NDArray[np.float64]) -> None: ...

def landmark_preregister(
    points: NDArray[np.float64],
    regions: list[NDArray[np.float64]],
    weights: NDArray[np.float64] | None,
    grid: float,
    tolerance: float,
    refine_radius: float,
    keep: int,
    max_combinations: int,
) -> list[tuple[NDArray[np.float64], float, list[int]]]: ...
def multistart_icp(
    model: SurfaceModel,
    points: NDArray[np.float64],
    init: NDArray[np.float64],
    weights: NDArray[np.float64] | None,
    options: IcpOptions,
    max_angle: float,
    angle_steps: int,
    max_shift: float,
    shift_steps: int,
    merge: float,
    keep: int,
) -> list[tuple[NDArray[np.float64], float, float, int]]: ...

class EchoDetector:
    def __init__(
        self,
        n_lines: int,
        n_samples: int,
        sampling_rate: float,
        speed_of_sound: float,
        method: str,
        envelope: str,
        highpass: float,
        lowpass: float,
        tgc: float,
        ring_down: float,
        threshold: float,
        dominance: float,
        offset: float,
        template: NDArray[np.float64] | None,
        windows: NDArray[np.float64] | None,
    ) -> None: ...
    def detect(
        self, frames: NDArray[np.int16] | NDArray[np.float32] | NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]: ...
    def filtered(self, frame: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...
    offset: float
    @property
    def depth_step(self) -> float: ...
    @property
    def ranges(self) -> list[tuple[int, int]]: ...

def deflate_frame(
    data: np.ndarray, strips: int, level: int, reverse_triplets: bool, adler: int
) -> tuple[bytes, int]: ...
def hand_eye_motions(
    ra: NDArray[np.float64],
    ta: NDArray[np.float64],
    rb: NDArray[np.float64],
    tb: NDArray[np.float64],
    start: NDArray[np.float64] | None,
    refine: bool,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]: ...
def point_target_refine(
    uv: NDArray[np.float64], poses: NDArray[np.float64], start: NDArray[np.float64]
) -> NDArray[np.float64]: ...
def simd_level() -> str: ...
def set_simd_level(name: str) -> str: ...
def best_simd_level() -> str: ...
def install_interrupt_hook() -> list[str]: ...
def stop_requested() -> bool: ...
def request_stop() -> None: ...
def call_progress() -> tuple[int, int]: ...
def hand_eye_poses(
    g: NDArray[np.float64], c: NDArray[np.float64], refine: bool
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]: ...
