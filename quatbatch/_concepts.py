"""Every concept module, imported: each declares its ops and registers its public templates on
import (``_public.TEMPLATES``), in this order, which is the order of ``bind``'s functions. Both
fronts import this one module, so a new concept module is added in one place.
"""

from . import _algebra, _averaging, _conversion, _euler, _interpolation, _pose, _rotation

MODULES = (_algebra, _rotation, _conversion, _euler, _pose, _interpolation, _averaging)
