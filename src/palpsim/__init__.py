"""palpsim: physics-simulated robotic palpation and OCT testbed.

MuJoCo owns the rigid world (robots, instruments, sensor bodies); palpsim's
finite-element tissue module owns the phantom's mechanics; the two are coupled
through the contact wrench every physics step. SI units everywhere.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("palpsim")
except PackageNotFoundError:  # running from a source tree without install
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
