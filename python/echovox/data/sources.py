"""Where each file of the reference data comes from: the public project, the commit, the licence, and
the file's path there (a byte copy) or why it has none (a file echovox's maintainers derived from the
project's tests or measured here, which only a mirror of the data folder holds)."""

from __future__ import annotations

from dataclasses import dataclass, field

from .._repr import summarised

__all__ = ["Source", "SOURCES", "source_of"]


@summarised
@dataclass(frozen=True)
class Source:
    """A public project whose files are in the data folder under ``folder``: ``repo`` on GitHub at
    ``commit``, under ``licence``. ``prefixes`` maps a local folder (relative to ``folder``) to the
    project's folder of the same files; ``files`` maps single local files to their paths upstream;
    a file in neither has no public URL of its own."""

    name: str
    folder: str
    repo: str
    commit: str
    licence: str
    what: str
    prefixes: dict[str, str] = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)

    def upstream(self, local: str) -> str | None:
        """The path in ``repo`` of the file at ``local`` (relative to the data folder), or None."""
        rel = local[len(self.folder) :].lstrip("/")
        if rel in self.files:
            return self.files[rel]
        for mine, theirs in self.prefixes.items():
            if rel.startswith(mine):
                return theirs + rel[len(mine) :]
        return None

    def url(self, local: str) -> str | None:
        """The download address of the file at ``local``, or None when it has none."""
        path = self.upstream(local)
        return None if path is None else f"https://github.com/{self.repo}/raw/{self.commit}/{path}"


_TWENTE_TRIALS = {
    "test2_static/": "data/experiment_wo_mocap/test2/static/",
    "test2_dorsiflexion/": "data/experiment_wo_mocap/test2/dorsiflexion/",
    "mocap_testAmode2/": "data/experiment_w_mocap/Amode/testAmode2/",
}

SOURCES = [
    Source(
        "plus",
        "plus",
        "PlusToolkit/PlusLibData",
        "51dcbb76d9f29fad94cf80788a7a0b7c704fb5dc",
        "BSD-3-Clause",
        "PLUS's test recordings, reference volumes and configurations",
        prefixes={"TestImages/": "TestImages/", "ConfigFiles/": "ConfigFiles/"},
    ),
    Source(
        "twente",
        "amode/twente",
        "dennisaprilla/amodeUSprocess_toolbox",
        "9082f7702ac65ded4711f8d4cd9723835eca3d52",
        "none stated upstream (for testing only)",
        "three A-mode trials of the Twente lab's 30-transducer rig with the lab's own detections",
        prefixes=_TWENTE_TRIALS,
        files={
            "test2_static/transducerconfig_default.ini": "data/experiment_wo_mocap/transducerconfig_default.ini",
            "test2_dorsiflexion/transducerconfig_default.ini": "data/experiment_wo_mocap/transducerconfig_default.ini",
            "mocap_testAmode2/transducerconfig.csv": "examplecodes/amode3Dtrajectory/transducerconfig.csv",
            "mocap_testAmode2/T_holder_usttip.mat": "examplecodes/amode3Dtrajectory/T_holder_usttip.mat",
            "mocap_testAmode2/Tibia_R_Guillaume.stl": "experiments/Tibia_R_Guillaume.stl",
        },
    ),
    Source(
        "vhf-bones",
        "meshes",
        "ingvilddevold/muscle-growth",
        "e299f62",
        "CC-BY-4.0 (University of Denver Center for Orthopaedic Biomechanics; Andreassen et al., Sci Data 2022)",
        "the Visible Human Female's left tibia and fibula",
        files={
            "VHF_Left_Bone_Tibia_smooth.stl": "data/VHF_surfaces/Left/VHF_Left_Bone_Tibia_smooth.stl",
            "VHF_Left_Bone_Fibula_smooth.stl": "data/VHF_surfaces/Left/VHF_Left_Bone_Fibula_smooth.stl",
        },
    ),
    Source(
        "aruco-sksurgery",
        "aruco/sksurgeryarucotracker",
        "SciKit-Surgery/scikit-surgeryarucotracker",
        "8fb3282a9de688c8268776f0e3fd2bdf15b26869",
        "BSD-3-Clause",
        "webcam clips of ArUco rigid bodies with their tag geometry and camera files",
        files={"tag_0.txt": "data/tag_0.txt"},
    ),
    Source(
        "aruco-opencv",
        "aruco/opencv_tutorial",
        "opencv/opencv_contrib",
        "ae9a95ecdd8b4014a45b38c5576adf73c5d96f35",
        "Apache-2.0",
        "OpenCV's ArUco tutorial photos and ChArUco calibration images",
    ),
    Source(
        "aruco-dodecapen",
        "aruco/dodecapen_realsense",
        "Sanjay-htic/Aruco_dodecapen",
        "5fd60754d382e36cacbcd56c5f21fe2be52b5af9",
        "Apache-2.0",
        "RealSense frames of a hand-held ArUco dodecahedron with its bundle-adjusted layout",
        prefixes={"images/": "dodeca_dataset/"},
        files={"optimized_marker_object_poses_SQPNP.json": "Rigid/optimized_marker_object_poses_SQPNP.json"},
    ),
    Source(
        "pivot-sksurgery",
        "calib/pivot_sksurgerycore",
        "SciKit-Surgery/scikit-surgerycore",
        "400dd411fc25d4a405644627648f368d322c14d1",
        "BSD-3-Clause",
        "a pivoting pointer's 1151 tracked poses and a rank-deficient case",
        files={"test_case_data.txt": "tests/data/test_case_data.txt"},
    ),
    Source(
        "lsqrrecipes",
        "calib/lsqrrecipes",
        "zivy/LSQRRecipes",
        "a0df28450f2c6b74fceed99aab0d3bfb7f43ac3a",
        "BSD-3-Clause",
        "pivot and cross-wire calibration recordings",
        prefixes={"": "testing/Data/"},
    ),
    Source(
        "calibration-cases",
        "calib",
        "",
        "",
        "as their projects' (BSD-3-Clause: scikit-surgery; Apache-2.0: OpenCV)",
        "hand-eye, point-registration and sphere-fitting cases taken from scikit-surgery's and OpenCV's tests",
    ),
    Source(
        "plus-timings",
        "plus/peer_timings.json",
        "",
        "",
        "BSD-3-Clause (echovox)",
        "PLUS's C++ reconstructor timed beside echovox (measured for echovox)",
    ),
]


def source_of(local: str) -> Source | None:
    """The source of the file at ``local`` (relative to the data folder): the one with the longest
    folder that holds it."""
    best = None
    for s in SOURCES:
        if local == s.folder or local.startswith(s.folder.rstrip("/") + "/"):
            if best is None or len(s.folder) > len(best.folder):
                best = s
    return best
