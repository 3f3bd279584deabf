"""Point files rotated chunk by chunk for the command line: PLY (binary and ASCII), ``.npy``, LAS/LAZ.

One module per format (``ply``, ``npy``, ``las``), each a :class:`PointFile` that reads its header on
``open`` and writes the rotated file on ``stream``; ``common`` holds what they share (errors, exact
reads, atomic output); ``formats`` picks the format by suffix. At most one chunk of points is in
memory at a time, whatever the file's size.

Nothing here imports torch: the caller hands in ``transform``, a function from an ``(n, 3)`` float
array to the rotated ``(n, 3)`` array, so this package is plain numpy, plyfile and (for LAS, imported
on the first LAS file) laspy.
"""

from .common import InputError as InputError
from .common import OnChunk as OnChunk
from .common import OutputError as OutputError
from .common import PointFile as PointFile
from .common import Transform as Transform
from .common import atomic_output as atomic_output
from .common import open_input as open_input
from .common import output_target as output_target
from .formats import FORMATS as FORMATS
from .formats import SUFFIXES as SUFFIXES
from .formats import open_points as open_points
from .las import LasFile as LasFile
from .npy import NpyFile as NpyFile
from .ply import ROTATED_TRIPLES as ROTATED_TRIPLES
from .ply import PlyFile as PlyFile

__all__ = [
    "FORMATS",
    "ROTATED_TRIPLES",
    "SUFFIXES",
    "InputError",
    "LasFile",
    "NpyFile",
    "OnChunk",
    "OutputError",
    "PlyFile",
    "PointFile",
    "Transform",
    "atomic_output",
    "open_input",
    "open_points",
    "output_target",
]
