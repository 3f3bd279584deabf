"""Every op, declared once: its operands, its results, and the formulas that compute them.

An op is one ``Op``: a name, named inputs with their kinds (what one batch element is: a
quaternion, a point, a 3x3 matrix ...), the kinds of its outputs, the ``@wp.func`` that maps one
element's inputs to its outputs, and how to differentiate it:

* ``vjp``: a hand-written ``@wp.func`` from the inputs and the outputs' gradients to the inputs'
  gradients, run by the same engine as the forward pass (it writes per-element gradients, never
  accumulates, so nothing is zero-filled); used for the hot ops;
* ``vjp=None``: Warp's generated adjoint of the forward kernel, launched over inputs laid out
  contiguously, into zeroed buffers (its loads accumulate).

Everything else is derived from the declaration by the layers above, which never name an op
in their code: the layout plan and launch (``_plan``, ``_runtime``), the torch custom op with its
fake, autograd and vmap registrations and the forward-mode rule (``_torch``), and the numpy front
(``quatbatch.numpy``). Adding an op is one declaration here plus its formulas in ``kernels/``.

This module imports Warp but not torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

from quatbatch.kernels import conversion, quaternion, rotation
from quatbatch.kernels.engine import CONTIGUOUS, KernelSpec
from quatbatch.kernels.types import MAT33, QUAT, SCALAR, VEC3, Kind

#: the note's three forms, the ``method=`` of the rotation functions
METHODS = ("sandwich", "rodrigues", "matrix")


@dataclass(frozen=True, eq=False)
class Op:
    """One batched op (see the module docstring).

    Attributes:
        name: unique; the torch custom op is ``quatbatch::<name>``.
        inputs: ``(argument name, kind)`` per tensor input, in order (the names appear in errors).
        outputs: the kinds of the results, in order.
        forward: ``@wp.func (*input values) -> result`` or a tuple of results.
        vjp: ``@wp.func (*input values, *result gradients) -> input gradient(s)``, or None for
            Warp's adjoint of ``forward``.
        half: accepts float16/bfloat16 storage (computed in float32).
        function: the public function that calls it, for messages (default: ``name``).
    """

    name: str
    inputs: tuple[tuple[str, Kind], ...]
    outputs: tuple[Kind, ...]
    forward: Any
    vjp: Any = None
    half: bool = False
    function: str = ""

    @property
    def public_name(self) -> str:
        return self.function or self.name

    @cached_property
    def input_names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.inputs)

    @cached_property
    def input_kinds(self) -> tuple[Kind, ...]:
        return tuple(k for _, k in self.inputs)

    def spec(self, modes: tuple[str, ...], scalar, stores: tuple[bool, ...] | None = None) -> KernelSpec:
        """The forward kernel over inputs in ``modes``."""
        return KernelSpec(
            self.name,
            self.forward,
            self.input_kinds,
            self.outputs,
            modes,
            stores or (True,) * len(self.outputs),
            scalar,
        )

    def adjoint_spec(self, scalar) -> KernelSpec:
        """The forward kernel with Warp's adjoint, over contiguous inputs (for ``vjp=None``)."""
        modes = (CONTIGUOUS,) * len(self.inputs)
        return KernelSpec(
            self.name, self.forward, self.input_kinds, self.outputs, modes, (True,) * len(self.outputs), scalar, True
        )

    @cached_property
    def backward_op(self) -> Op | None:
        """The vector-Jacobian product as an op of its own (inputs, then the outputs' gradients;
        results: the inputs' gradients), or None when Warp's adjoint differentiates this op."""
        if self.vjp is None:
            return None
        grads = tuple((f"grad{j}", k) for j, k in enumerate(self.outputs))
        return Op(f"{self.name}_vjp", self.inputs + grads, self.input_kinds, self.vjp, self.half, self.public_name)

    def __repr__(self) -> str:
        return f"Op({self.name})"


OPS: dict[str, Op] = {}


def declare(op: Op) -> Op:
    if op.name in OPS:
        raise ValueError(f"an op named {op.name!r} is already declared")
    OPS[op.name] = op
    return op


# ---------------------------------------------------------------------------------------------
# Quaternion algebra
# ---------------------------------------------------------------------------------------------

MULTIPLY = declare(
    Op("multiply", (("p", QUAT), ("q", QUAT)), (QUAT,), quaternion.hamilton_product, quaternion.hamilton_product_vjp)
)
CONJUGATE = declare(Op("conjugate", (("q", QUAT),), (QUAT,), quaternion.conjugate, quaternion.conjugate_vjp))
NORM_SQUARED = declare(
    Op("norm_squared", (("q", QUAT),), (SCALAR,), quaternion.norm_squared, quaternion.norm_squared_vjp)
)
NORM = declare(Op("norm", (("q", QUAT),), (SCALAR,), quaternion.norm, quaternion.norm_vjp))
INVERSE = declare(Op("inverse", (("q", QUAT),), (QUAT,), quaternion.inverse, quaternion.inverse_vjp))
NORMALIZE = declare(Op("normalize", (("q", QUAT),), (QUAT,), quaternion.normalize, quaternion.normalize_vjp))
WXYZ_TO_XYZW = declare(
    Op("wxyz_to_xyzw", (("q", QUAT),), (QUAT,), quaternion.wxyz_to_xyzw, quaternion.wxyz_to_xyzw_vjp, half=True)
)
XYZW_TO_WXYZ = declare(
    Op("xyzw_to_wxyz", (("q", QUAT),), (QUAT,), quaternion.xyzw_to_wxyz, quaternion.xyzw_to_wxyz_vjp, half=True)
)

# ---------------------------------------------------------------------------------------------
# Rotating points: the note's three forms, active and frame, normalising and unit-only
# ---------------------------------------------------------------------------------------------


def _rotation_ops() -> dict[tuple[str, bool, bool], Op]:
    ops = {}
    for (method, unit), (apply, grad) in rotation.FORMS.items():
        for frame in (False, True):
            forward, vjp = rotation.point_rotation(apply, grad, frame)
            name = f"rotate{'_frame' if frame else ''}_{method}{'_unit' if unit else ''}"
            function = "rotate_frame" if frame else "rotate"
            ops[method, unit, frame] = declare(
                Op(name, (("q", QUAT), ("points", VEC3)), (VEC3,), forward, vjp, True, function)
            )
    return ops


#: (method, assume_unit, frame) -> op
ROTATE = _rotation_ops()
APPLY_MATRIX = declare(
    Op(
        "apply_matrix",
        (("matrix", MAT33), ("points", VEC3)),
        (VEC3,),
        rotation.matrix_vector,
        rotation.matrix_vector_vjp,
        half=True,
    )
)
ROTATE_AXIS_ANGLE = declare(
    Op("rotate_axis_angle", (("axis", VEC3), ("angle", SCALAR), ("points", VEC3)), (VEC3,), rotation.rotate_axis_angle)
)

# ---------------------------------------------------------------------------------------------
# Conversions
# ---------------------------------------------------------------------------------------------

TO_MATRIX = declare(Op("to_matrix", (("q", QUAT),), (MAT33,), rotation.quat_to_matrix, rotation.quat_to_matrix_vjp))
TO_MATRIX_UNIT = declare(
    Op(
        "to_matrix_unit",
        (("q", QUAT),),
        (MAT33,),
        rotation.quat_to_matrix_unit,
        rotation.quat_to_matrix_unit_vjp,
        function="to_matrix",
    )
)
FROM_MATRIX = declare(
    Op("from_matrix", (("matrix", MAT33),), (QUAT,), conversion.from_matrix, conversion.from_matrix_vjp)
)
FROM_AXIS_ANGLE = declare(
    Op("from_axis_angle", (("axis", VEC3), ("angle", SCALAR)), (QUAT,), conversion.from_axis_angle)
)
TO_AXIS_ANGLE = declare(Op("to_axis_angle", (("q", QUAT),), (VEC3, SCALAR), conversion.to_axis_angle))
FROM_EULER_ZXZ = declare(
    Op(
        "from_euler_zxz",
        (("phi", SCALAR), ("theta", SCALAR), ("psi", SCALAR)),
        (QUAT,),
        conversion.from_euler_zxz,
    )
)
TO_EULER_ZXZ = declare(Op("to_euler_zxz", (("q", QUAT),), (VEC3,), conversion.to_euler_zxz))
