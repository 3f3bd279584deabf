"""One kernel shape for every op: one batch element per thread over flat scalar arrays.

An op is a ``@wp.func`` from its input values to its output values (``func(a0, a1, ...) ->
r0`` or ``(r0, r1, ...)``). The kernel that applies it to a batch loads each input element from a
flat 1-D array of scalars at an offset fixed by that input's *mode*, calls the func, and stores
each output element contiguously:

* ``contiguous``: element ``p`` of the batch at ``p * size`` (an operand with the full batch
  shape, laid out in order: the common case);
* ``single``: one element for the whole batch, at offset 0 (one quaternion for N points: read
  once per thread from the same address, never copied N times);
* ``strided``: any other view or broadcast pattern of up to four batch dimensions, at
  ``dot(index(p), strides)`` with per-operand element strides (0 along broadcast dimensions).

Why flat arrays and the bare thread index: Warp 1.20 compiles a contiguous 1-D CPU launch into a
plain loop over the thread index with constant strides, which LLVM's loop vectoriser turns into
SIMD code across threads; a runtime offset (``start + wp.tid()``) stopped the vectoriser (0 packed
instructions, 2x slower), so without a strided operand the index is ``wp.tid()`` and CPU threads
get slices of the arrays; only kernels with a strided operand, which unravel their index with
divisions anyway, take ``start``.
One element per thread is also what a GPU wants.

Warp kernels take a fixed argument list, so the kernel of each (func, kinds, modes) is rendered
from one template (``kernel_source`` shows it) and compiled by Warp like a kernel written in a
file: its source is registered with ``linecache``, where Warp reads kernel sources from.
"""

from __future__ import annotations

import linecache
import platform
from dataclasses import dataclass
from typing import Any

import warp as wp

from .factory import kernel_factory
from .types import Kind

CONTIGUOUS, SINGLE, STRIDED = "contiguous", "single", "strided"
MODES = (CONTIGUOUS, SINGLE, STRIDED)

_MODE_LETTER = {CONTIGUOUS: "c", SINGLE: "1", STRIDED: "s"}

#: most batch dimensions a strided launch unravels (more coalesce, or get copied by the caller)
MAX_DIMS = 4


@wp.func
def unravel(p: int, shape: wp.vec4i):
    """The 4-D (row-major) index of linear position ``p`` in ``shape``."""
    i3 = p % shape[3]
    r = p / shape[3]
    i2 = r % shape[2]
    r = r / shape[2]
    i1 = r % shape[1]
    i0 = r / shape[1]
    return wp.vec4i(i0, i1, i2, i3)


@dataclass(frozen=True)
class KernelSpec:
    """Everything that fixes one compiled kernel.

    Attributes:
        name: the op's name (the kernel's name starts with it).
        func: the ``@wp.func`` applied per element.
        inputs: the kinds of its arguments, in order.
        outputs: the kinds of its results, in order.
        modes: one of ``MODES`` per input.
        stores: per output, whether the kernel writes it (a backward pass writes only the
            gradients asked for; the others cost nothing).
        scalar: the Warp scalar type of every array (float16/bfloat16 compute in float32).
        backward: also build Warp's adjoint (for ops differentiated by it; see ``quatbatch._ops``).
        wide: on x86-64, let the CPU loop use 512-bit vectors where the CPU has them
            (``cpu_flags``); LLVM stops at 256 bits by default (``quatbatch._op.Op.wide``).
    """

    name: str
    func: Any
    inputs: tuple[Kind, ...]
    outputs: tuple[Kind, ...]
    modes: tuple[str, ...]
    stores: tuple[bool, ...]
    scalar: Any
    backward: bool = False
    wide: bool = False

    @property
    def strided(self) -> bool:
        """Whether the kernel unravels its index (then it takes a thread offset, ``start``)."""
        return STRIDED in self.modes

    @property
    def kernel_name(self) -> str:
        letters = "".join(_MODE_LETTER[m] for m in self.modes)
        stores = "".join("w" if s else "x" for s in self.stores)
        return f"{self.name}__{letters}__{stores}__{self.scalar.__name__}" + "__adj" * self.backward


def kernel_source(spec: KernelSpec) -> str:
    """The Python source of the kernel for ``spec`` (what Warp compiles).

    Its arguments: the input arrays ``x0, x1, ...``, the output arrays ``y0, y1, ...``, then
    ``start`` (thread offset), ``shape`` (the batch, for unravelling) and one ``wp.vec4i`` of
    element strides per input (read only for strided inputs).
    """
    k, m = len(spec.inputs), len(spec.outputs)
    args = [f"x{i}: wp.array(dtype=Any)" for i in range(k)] + [f"y{j}: wp.array(dtype=Any)" for j in range(m)]
    args += ["start: int", "shape: wp.vec4i"] + [f"s{i}: wp.vec4i" for i in range(k)]
    if spec.strided:
        body = ["p = wp.tid() + start", "i = unravel(p, shape)"]
    else:
        body = ["p = wp.tid()"]
    for i, (kind, mode) in enumerate(zip(spec.inputs, spec.modes)):
        offset = {CONTIGUOUS: f"p * {kind.size}", SINGLE: "0", STRIDED: f"wp.dot(i, s{i})"}[mode]
        body.append(f"a{i} = load_{i}(x{i}, {offset})")
    results = ", ".join(f"r{j}" for j in range(m))
    body.append(f"{results} = func({', '.join(f'a{i}' for i in range(k))})")
    for j, kind in enumerate(spec.outputs):
        if spec.stores[j]:
            body.append(f"store_{j}(y{j}, p * {kind.size}, r{j})")
    return f"def {spec.kernel_name}({', '.join(args)}):\n" + "".join(f"    {line}\n" for line in body)


#: appended to the CPU compiler flags of a ``wide`` kernel: on CPUs with AVX-512, LLVM's cost
#: model otherwise keeps to 256-bit vectors; with 512 the arithmetic-bound ops (the conversions
#: through atan2, sin and cos, slerp, the rotations) ran 1.1x to 1.9x faster into out= at 4e6
#: float32 on this project's two-core Xeon VM, and conjugate, which only moves bytes, 10%
#: slower: it opts out (``quatbatch._op.Op.wide``)
WIDE_FLAG = "-mprefer-vector-width=512"

#: appended to every kernel's CPU compiler flags: LLVM's loop vectoriser turns the strided loads
#: and stores of one element into shuffles only for groups of up to 8 scalars by default, so a
#: 3x3 matrix (9) went through gathers and scatters (16 admits every operand kind; the 4x4 ops
#: measured the same either way). Into out= at 4e6 float32, alternating runs on the two-core
#: Xeon VM: apply_matrix 11.2 -> 8.2 ns, to_matrix 10.2 -> 7.3, from_matrix 41 -> 31,
#: from_matrix(assume_valid=True) 20 -> 8.8 (apply_matrix's loop was kept scalar before, and
#: to_matrix at 256-bit vectors: both now vectorise like every op)
INTERLEAVE_FLAG = "-mllvm -max-interleave-group-factor=16"


def cpu_flags(wide: bool) -> str | None:
    """The ``cpu_compiler_flags`` module option of a kernel on x86-64: Warp's global setting
    (whatever the user chose; ``-march=native`` when None, Warp's default) with
    ``INTERLEAVE_FLAG`` and, if ``wide``, ``WIDE_FLAG`` appended. None (the global setting
    alone) elsewhere: the flags were measured on x86-64 only."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return None
    base = wp.config.cpu_compiler_flags
    flags = ["-march=native" if base is None else base, INTERLEAVE_FLAG, WIDE_FLAG if wide else ""]
    return " ".join(f for f in flags if f)


@kernel_factory
def elementwise_kernel(spec: KernelSpec) -> wp.Kernel:
    """The compiled kernel of ``spec``, overloaded for its scalar type only (built once)."""
    if len(spec.modes) != len(spec.inputs) or len(spec.stores) != len(spec.outputs):
        raise ValueError(f"{spec.name}: one mode per input and one store flag per output")
    source = kernel_source(spec)
    filename = f"<quatbatch kernel {spec.kernel_name}>"
    linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
    namespace: dict[str, Any] = {"__name__": "quatbatch.kernels.generated", "wp": wp, "Any": Any}
    namespace.update(func=spec.func, unravel=unravel)
    namespace.update({f"load_{i}": kind.load for i, kind in enumerate(spec.inputs)})
    namespace.update({f"store_{j}": kind.store for j, kind in enumerate(spec.outputs)})
    exec(compile(source, filename, "exec"), namespace)
    options = {"cpu_compiler_flags": flags} if (flags := cpu_flags(spec.wide)) is not None else None
    kernel = wp.kernel(
        namespace[spec.kernel_name], enable_backward=spec.backward, module="unique", module_options=options
    )
    n_arrays = len(spec.inputs) + len(spec.outputs)
    wp.overload(kernel, [wp.array(dtype=spec.scalar)] * n_arrays + [int, wp.vec4i] + [wp.vec4i] * len(spec.inputs))
    return kernel
