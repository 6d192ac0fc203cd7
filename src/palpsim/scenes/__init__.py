"""Scene builders (registered with :func:`palpsim.scene.register_scene`) and model lookup.

Importing this package registers ``oct_indentation`` and ``robotic_palpation``.
"""

from ..assets import model_path, models_dir
from . import oct_indentation, robotic_palpation  # noqa: E402,F401  (register the builders)
from .arm_rig import ArmRig, ArmServo
from .oct_indentation import HexapodRig, build_oct_indentation
from .robotic_palpation import arm_kinematics, build_robotic_palpation

__all__ = ["models_dir", "model_path", "build_oct_indentation", "build_robotic_palpation",
           "HexapodRig", "ArmRig", "ArmServo", "arm_kinematics"]
