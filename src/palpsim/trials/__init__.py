"""Paper trial kinds registered with the campaign machinery."""

from . import konstantinova2017  # noqa: F401  (registers konstantinova2017_palpation)
from . import otte2016  # noqa: F401  (registers otte2016_pose_set)
from . import closed_loop  # noqa: F401  (registers closed_loop_indentation)
from . import oct_palpation  # noqa: F401  (registers arm_oct_training, oct_ar_palpation)
from . import global_palpation  # noqa: F401  (registers global_palpation)
from . import mesh_palpation  # noqa: F401  (registers mesh_palpation)
