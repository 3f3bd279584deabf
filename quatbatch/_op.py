"""An op, declared once: its operands, its results, and the formulas that compute them.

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
(``quatbatch.numpy``). The declarations live beside the public functions that call them, one
module per concept (``_algebra``, ``_rotation``, ``_conversion``, ...); adding an op is one
``declare(Op(...))`` there plus its formulas in ``kernels/``.

This module imports Warp but not torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

from quatbatch.kernels.engine import CONTIGUOUS, KernelSpec
from quatbatch.kernels.types import Kind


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
        wide: whether the CPU loop may use 512-bit vectors (``KernelSpec.wide``); False where
            they measured slower (``conjugate``, which only moves bytes).
        function: the public function that calls it, for messages (default: ``name``).
    """

    name: str
    inputs: tuple[tuple[str, Kind], ...]
    outputs: tuple[Kind, ...]
    forward: Any
    vjp: Any = None
    half: bool = False
    function: str = ""
    wide: bool = True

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
            wide=self.wide,
        )

    def adjoint_spec(self, scalar) -> KernelSpec:
        """The forward kernel with Warp's adjoint, over contiguous inputs (for ``vjp=None``)."""
        modes = (CONTIGUOUS,) * len(self.inputs)
        return KernelSpec(
            self.name,
            self.forward,
            self.input_kinds,
            self.outputs,
            modes,
            (True,) * len(self.outputs),
            scalar,
            True,
            wide=self.wide,
        )

    @cached_property
    def backward_op(self) -> Op | None:
        """The vector-Jacobian product as an op of its own (inputs, then the outputs' gradients;
        results: the inputs' gradients), or None when Warp's adjoint differentiates this op."""
        if self.vjp is None:
            return None
        grads = tuple((f"grad{j}", k) for j, k in enumerate(self.outputs))
        return Op(
            f"{self.name}_vjp",
            self.inputs + grads,
            self.input_kinds,
            self.vjp,
            half=self.half,
            function=self.public_name,
            wide=self.wide,
        )

    def __repr__(self) -> str:
        return f"Op({self.name})"


OPS: dict[str, Op] = {}


def declare(op: Op) -> Op:
    if op.name in OPS:
        raise ValueError(f"an op named {op.name!r} is already declared")
    OPS[op.name] = op
    return op
