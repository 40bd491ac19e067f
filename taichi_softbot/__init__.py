"""taichi-softbot: voxel soft actuators simulated in Taichi, for neuroevolution of controllers."""
import os as _os

# Taichi prints a version banner to stdout on import; it would corrupt `--json` output.
_os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")
_os.environ.setdefault("TI_LOG_LEVEL", "warn")

from .errors import MorphologyError, PresetError, SimulationError, SoftbotError
from .formats import read_design, read_morphology, write_morphology
from .library import load_morphology, load_set
from .morphology import Morphology, shell_mask
from .preset import Preset, load_preset
from .simulator import BatchResult, Simulator

__version__ = "0.1.0"

__all__ = ["Morphology", "MorphologyError", "Preset", "PresetError", "SimulationError",
           "SoftbotError", "Simulator", "BatchResult", "load_morphology", "load_set",
           "load_preset", "shell_mask", "read_design", "read_morphology", "write_morphology"]
