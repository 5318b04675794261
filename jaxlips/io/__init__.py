"""Reading and writing model files."""

from .niftysim import NiftySimModel as NiftySimModel
from .niftysim import read_niftysim as read_niftysim
from .niftysim import write_displacements as write_displacements
