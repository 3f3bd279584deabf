"""Thin elementwise kernels: one thread per batch element applies one ``@wp.func``.

Two index spaces, chosen by the torch layer:

* 1-D: every operand already has the output's batch shape, laid out contiguously (the common
  case, and every unary op). Warp compiles a contiguous 1-D CPU launch into a plain loop the C
  compiler can vectorise (the index must stay the bare thread index for that), and the CPU can
  run disjoint slices of the arrays from several threads.
* 4-D: genuine broadcasting. Operands are views with stride 0 along broadcast dimensions, read in
  place (nothing is materialised). Unravelling a 4-D thread index costs integer divisions, which
  is why the 1-D form exists.

These kernels keep Warp's generated adjoint: the backward pass launches the same kernel with
``adjoint=True``. Adjoint arrays carry their own (contiguous, full-size) strides, so the gradient
of a broadcast operand lands per element and the torch layer reduces it: no two threads
accumulate into one address.
"""

from typing import Any

import warp as wp

from .factory import kernel_factory
from .types import SCALAR_TYPES, warp_type


def _overloads(kernel, kinds: tuple[str, ...], ndim: int) -> None:
    for scalar in SCALAR_TYPES:
        wp.overload(kernel, [wp.array(dtype=warp_type(k, scalar), ndim=ndim) for k in kinds])


@kernel_factory
def elementwise_kernel(func, in_kinds: tuple[str, ...], out_kinds: tuple[str, ...], ndim: int) -> wp.Kernel:
    """A kernel computing ``outs = func(*ins)`` per element, for 1 to 3 inputs and 1 or 2 outputs.

    Its arguments are the inputs, then the outputs.
    """
    arity = (len(in_kinds), len(out_kinds))
    kinds = in_kinds + out_kinds
    if ndim not in (1, 4):
        raise ValueError(f"ndim must be 1 or 4, got {ndim}")

    # Warp kernels take a fixed argument list, so each arity spells out its own signature; the
    # bodies are the same three lines.
    if arity == (1, 1) and ndim == 1:

        @wp.kernel(module="unique")
        def kernel(a: wp.array(dtype=Any), out: wp.array(dtype=Any)):
            i = wp.tid()
            out[i] = func(a[i])

    elif arity == (1, 1):

        @wp.kernel(module="unique")
        def kernel(a: wp.array4d(dtype=Any), out: wp.array4d(dtype=Any)):
            i, j, k, m = wp.tid()
            out[i, j, k, m] = func(a[i, j, k, m])

    elif arity == (2, 1) and ndim == 1:

        @wp.kernel(module="unique")
        def kernel(a: wp.array(dtype=Any), b: wp.array(dtype=Any), out: wp.array(dtype=Any)):
            i = wp.tid()
            out[i] = func(a[i], b[i])

    elif arity == (2, 1):

        @wp.kernel(module="unique")
        def kernel(a: wp.array4d(dtype=Any), b: wp.array4d(dtype=Any), out: wp.array4d(dtype=Any)):
            i, j, k, m = wp.tid()
            out[i, j, k, m] = func(a[i, j, k, m], b[i, j, k, m])

    elif arity == (3, 1) and ndim == 1:

        @wp.kernel(module="unique")
        def kernel(a: wp.array(dtype=Any), b: wp.array(dtype=Any), c: wp.array(dtype=Any), out: wp.array(dtype=Any)):
            i = wp.tid()
            out[i] = func(a[i], b[i], c[i])

    elif arity == (3, 1):

        @wp.kernel(module="unique")
        def kernel(
            a: wp.array4d(dtype=Any), b: wp.array4d(dtype=Any), c: wp.array4d(dtype=Any), out: wp.array4d(dtype=Any)
        ):
            i, j, k, m = wp.tid()
            out[i, j, k, m] = func(a[i, j, k, m], b[i, j, k, m], c[i, j, k, m])

    elif arity == (1, 2) and ndim == 1:

        @wp.kernel(module="unique")
        def kernel(a: wp.array(dtype=Any), out0: wp.array(dtype=Any), out1: wp.array(dtype=Any)):
            i = wp.tid()
            r0, r1 = func(a[i])
            out0[i] = r0
            out1[i] = r1

    elif arity == (1, 2):

        @wp.kernel(module="unique")
        def kernel(a: wp.array4d(dtype=Any), out0: wp.array4d(dtype=Any), out1: wp.array4d(dtype=Any)):
            i, j, k, m = wp.tid()
            r0, r1 = func(a[i, j, k, m])
            out0[i, j, k, m] = r0
            out1[i, j, k, m] = r1

    else:
        raise ValueError(f"no elementwise kernel for {arity[0]} inputs and {arity[1]} outputs")

    _overloads(kernel, kinds, ndim)
    return kernel
