"""quatbatch.kernels: the Warp layer (no torch import).

``quaternion``, ``rotation`` and ``conversion`` hold the note's formulas and their gradients,
each once, as ``@wp.func``; ``engine`` renders the one thin kernel shape that applies any of them
to a batch; ``types`` names the value kinds and their flat loads and stores; ``factory`` builds
each kernel once.
"""

from . import conversion, engine, factory, quaternion, rotation, types

__all__ = ["conversion", "engine", "factory", "quaternion", "rotation", "types"]
