"""quatbatch.kernels: the Warp layer (no torch import).

``quaternion``, ``rotation``, ``conversion``, ``euler``, ``interpolation`` and ``averaging`` hold
the formulas and their gradients, each once, as ``@wp.func``; ``elementary`` the branch-free
polynomial trigonometry the hot ones use; ``engine`` renders the one thin kernel shape that applies
any of them to a batch; ``types`` names the value kinds and their flat loads and stores;
``factory`` builds each kernel once.
"""

from . import averaging, conversion, elementary, engine, euler, factory, interpolation, quaternion, rotation, types

__all__ = [
    "averaging",
    "conversion",
    "elementary",
    "engine",
    "euler",
    "factory",
    "interpolation",
    "quaternion",
    "rotation",
    "types",
]
