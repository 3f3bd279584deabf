"""quatbatch.kernels: the Warp layer (no torch import).

``quaternion``, ``rotation`` and ``conversion`` hold the note's formulas, each once, as
``@wp.func``; ``elementwise`` and ``rotate_kernels`` build the thin kernels that apply them to
batches; ``types`` names the value kinds and their flat loads and stores.
"""

from . import conversion, elementwise, factory, quaternion, rotate_kernels, rotation, types

__all__ = ["conversion", "elementwise", "factory", "quaternion", "rotate_kernels", "rotation", "types"]
