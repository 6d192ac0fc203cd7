"""SD-OCT A-scan emulator (Thorlabs Telesto class), physics-based.

Volumes of the current simulation state: ray casting against the deformed tissue
surface mesh and MuJoCo rigid geoms, Fresnel surface peak, single-scattering
attenuation μ_b·exp(−2 μ_t z) per material, confocal gate, sensitivity roll-off,
material-attached speckle, complex Gaussian noise floor, log compression.
See docs/oct.md for the model, the sources and the ground-truth layout.
"""

from .config import CLEAR_GELATIN, GELATIN_TIO2, OCTConfig, OpticalMaterial, SphereRegion
from .raycast import SurfaceMesh, cast_rigid, cast_surface, plane_mesh, vertex_normals
from .sim_adapter import scan_simulation, tissue_from_simulation
from .scanner import VOLUME_AXES, GroundTruth, OCTScanner, OCTVolume, TissueInput, pose_matrix, tissue_from_surface_state

__all__ = [
    "OCTConfig",
    "OpticalMaterial",
    "SphereRegion",
    "GELATIN_TIO2",
    "CLEAR_GELATIN",
    "OCTScanner",
    "OCTVolume",
    "VOLUME_AXES",
    "GroundTruth",
    "TissueInput",
    "tissue_from_surface_state",
    "pose_matrix",
    "SurfaceMesh",
    "cast_surface",
    "cast_rigid",
    "plane_mesh",
    "vertex_normals",
    "scan_simulation",
    "tissue_from_simulation",
]
