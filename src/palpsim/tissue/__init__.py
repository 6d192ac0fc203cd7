"""Finite-element tissue phantom: spec -> gmsh mesh -> P2 FE -> condensed contact."""

from .spec import (BodyMesh, MeshNodule, MeshSpec, Nodule, PhantomSpec, kidney_phantom, konstantinova2017_phantom,
                   otte2016_phantom)
from .types import CapsuleProbe, ContactResult, ParaboloidProbe, Pose, ProbeShape, SphereProbe, SurfaceState

__all__ = [
    "MeshSpec", "Nodule", "PhantomSpec", "otte2016_phantom", "konstantinova2017_phantom",
    "BodyMesh", "MeshNodule", "kidney_phantom",
    "CapsuleProbe", "ContactResult", "ParaboloidProbe", "Pose", "ProbeShape", "SphereProbe", "SurfaceState",
]
