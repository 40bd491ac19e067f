"""taichi-softbot: voxel soft actuators simulated in Taichi, for neuroevolution of controllers."""
from .errors import MorphologyError, PresetError, SimulationError, SoftbotError
from .library import load_morphology, load_set
from .morphology import Morphology, shell_mask
from .preset import Preset, load_preset
from .simulator import BatchResult, Simulator

__version__ = "0.1.0"

__all__ = ["Morphology", "MorphologyError", "Preset", "PresetError", "SimulationError",
           "SoftbotError", "Simulator", "BatchResult", "load_morphology", "load_set",
           "load_preset", "shell_mask"]
