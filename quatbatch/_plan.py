"""The layout engine: from the inputs' shapes and strides to the launches of one op call.

It knows nothing of torch or numpy: an operand is its shape and its element strides (in
scalars). ``make_plan`` validates the shapes (errors name the argument and quote the shape),
broadcasts the batch dimensions, gives each input a mode (``kernels.engine``: contiguous,
single or strided), and cuts the work into launches:

* *pieces*, so that no array a kernel indexes exceeds 2^31 - 1 scalars and no launch 2^31 - 1
  threads (Warp's array index is a 32-bit int). A strided launch is cut along its outermost
  dimensions, so each piece is a contiguous range of the batch with its own sub-shape, and each
  strided input's piece starts at its own offset: every offset stays small, whatever the total;
* *chunks* of a piece, run at once by CPU threads: without a strided input each chunk gets
  slices of the arrays (the kernel's index stays the bare thread index, which the vectoriser
  needs); with one, each chunk gets a thread offset.

A plan depends only on (op, shapes, strides, threads), so the fronts cache it: a repeated call
re-uses its plan and only rewrites data pointers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import warp as wp

from quatbatch.kernels.engine import CONTIGUOUS, MAX_DIMS, SINGLE, STRIDED

#: the most scalars one flat array argument may span, and the most threads of one launch
LIMIT = (1 << 31) - 1

#: below this many elements per thread, splitting a CPU launch costs more than it saves (each
#: extra launch is ~10 us of Python and ctypes work)
MIN_ELEMENTS_PER_THREAD = 1 << 15

_TRAILING_TEXT = {0: "(...)", 1: "(..., {})", 2: "(..., {}, {})"}


def shape_text(trailing: tuple[int, ...]) -> str:
    return _TRAILING_TEXT[len(trailing)].format(*trailing)


@dataclass(frozen=True)
class Launch:
    """One kernel launch of a plan: ``n`` threads, each array at a scalar ``offset`` from its
    base pointer and ``length`` scalars long, then the kernel's trailing ``values``."""

    n: int
    offsets: tuple[int, ...]
    lengths: tuple[int, ...]
    values: tuple
    slot: int


@dataclass(frozen=True)
class Plan:
    """The launches of one call (see the module docstring).

    Attributes:
        batch: the broadcast batch shape.
        n: elements in it.
        modes: one mode per input.
        out_shapes: the shape of each output (``batch + kind.shape``).
        pieces: launches run one after the other; the chunks of one piece run at once.
        prepare: None, or per input what the caller must do before asking again: None (nothing),
            ``"contiguous"`` (copy it: its element is not laid out contiguously, or a stride is
            negative) or ``"expand"`` (materialise it to the batch: more than four independent
            broadcast dimensions).
    """

    batch: tuple[int, ...]
    n: int
    modes: tuple[str, ...]
    out_shapes: tuple[tuple[int, ...], ...]
    pieces: tuple[tuple[Launch, ...], ...]
    prepare: tuple[str | None, ...] | None = None
    #: per input, the scalars from its first to the end of its last (for overlap checks)
    input_spans: tuple[int, ...] = ()


def _c_strides(shape: tuple[int, ...], size: int) -> tuple[int, ...]:
    out = []
    step = size
    for s in reversed(shape):
        out.append(step)
        step *= s
    return tuple(reversed(out))


def _is_c_contiguous(shape, strides, size: int) -> bool:
    """Whether a (batch) shape with these element strides is laid out in order, ``size`` scalars
    per element (dimensions of size 1 may have any stride)."""
    return all(st == c for s, st, c in zip(shape, strides, _c_strides(shape, size)) if s != 1)


def broadcast_shapes(named: list[tuple[str, tuple[int, ...]]]) -> tuple[int, ...]:
    """torch/numpy broadcasting of the named batch shapes, or a ValueError quoting them all."""
    first = named[0][1]
    if all(s == first for _, s in named[1:]):
        return first
    rank = max(len(s) for _, s in named)
    out = [1] * rank
    for _, s in named:
        for i, d in enumerate(s, rank - len(s)):
            if d != 1:
                if out[i] == 1:
                    out[i] = d
                elif out[i] != d:
                    shapes = ", ".join(f"`{n}` {tuple(s)}" for n, s in named)
                    raise ValueError(f"Batch shapes do not broadcast: {shapes}.")
    return tuple(out)


def _coalesce(shape: tuple[int, ...], strides: list[tuple[int, ...]]):
    """Drop size-1 dimensions and merge neighbours that every strided operand walks as one
    (stride[d] == stride[d+1] * shape[d+1]); contiguous operands and outputs always do."""
    dims = [(s, [st[d] for st in strides]) for d, s in enumerate(shape) if s != 1]
    merged: list[tuple[int, list[int]]] = []
    for size, st in dims:
        if merged:
            psize, pst = merged[-1]
            if all(p == c * size for p, c in zip(pst, st)):
                merged[-1] = (psize * size, st)
                continue
        merged.append((size, st))
    return [m[0] for m in merged], [tuple(m[1][i] for m in merged) for i in range(len(strides))]


def _span(shape, strides, size: int) -> int:
    """Scalars from an operand's first element to the end of its last (``size`` scalars each)."""
    return size + sum((s - 1) * abs(st) for s, st in zip(shape, strides) if s > 0)


def _thread_count(n: int, threads: int, cpu: bool) -> int:
    if not cpu or threads <= 1 or n < 2 * MIN_ELEMENTS_PER_THREAD:
        return 1
    return max(1, min(threads, n // MIN_ELEMENTS_PER_THREAD))


_ZERO4 = wp.vec4i(0, 0, 0, 0)
_ONES4 = wp.vec4i(1, 1, 1, 1)


def make_plan(
    names: tuple[str, ...],
    kinds: tuple,
    out_kinds: tuple,
    shapes: tuple[tuple[int, ...], ...],
    strides: tuple[tuple[int, ...], ...],
    threads: int = 1,
    cpu: bool = True,
    adjoint: bool = False,
) -> Plan:
    """The plan of one call of an op with inputs ``names``/``kinds`` of these shapes and element
    strides (see the module docstring). ``adjoint``: for Warp's adjoint launch, whose inputs must
    all be contiguous; the input and output adjoint arrays follow the outputs.

    Raises:
        ValueError: an input whose trailing shape is not its kind's, or batch shapes that do not
            broadcast.
    """
    batches, batch_strides, prepare = [], [], []
    for name, kind, shape, st in zip(names, kinds, shapes, strides):
        e = len(kind.shape)
        if len(shape) < e or tuple(shape[len(shape) - e :]) != kind.shape:
            raise ValueError(f"Expected `{name}` to have shape {shape_text(kind.shape)}, got {tuple(shape)}.")
        b = tuple(shape[: len(shape) - e])
        # an element read as consecutive scalars, strides never negative (numpy's can be); an
        # empty operand is read nowhere, whatever its strides
        inner_ok = _is_c_contiguous(kind.shape, st[len(st) - e :], 1)
        positive = all(x >= 0 for x, s in zip(st, shape) if s > 1)
        prepare.append(None if (inner_ok and positive) or math.prod(shape) == 0 else "contiguous")
        batches.append(b)
        batch_strides.append(tuple(st[: len(st) - e]))
    batch = broadcast_shapes(list(zip(names, batches)))
    if any(prepare):
        return Plan(batch, 0, (), (), (), tuple(prepare))
    n = math.prod(batch)
    out_shapes = tuple(batch + k.shape for k in out_kinds)

    modes, full_strides = [], []
    for kind, b, st in zip(kinds, batches, batch_strides):
        pad = len(batch) - len(b)
        b, st = (1,) * pad + b, (0,) * pad + st
        expanded = tuple(0 if s == 1 else x for s, x in zip(b, st))
        if math.prod(b) == 1 or all(x == 0 for x in expanded):  # one element, or one expanded
            modes.append(SINGLE)
        elif b == batch and _is_c_contiguous(b, st, kind.size):
            modes.append(CONTIGUOUS)
        else:
            modes.append(STRIDED)
        full_strides.append(expanded)
    if all(m == SINGLE for m in modes):
        # Nothing broadcasts against anything: one element (index 0 is its offset either way), or
        # one expanded element for a batch, read through zero strides. (A kernel whose every input
        # sits at a constant address also made LLVM take minutes over from_matrix.)
        modes = [CONTIGUOUS if n == 1 else STRIDED for _ in modes]
    if adjoint and any(m != CONTIGUOUS for m in modes) and n > 1:
        return Plan(batch, 0, (), (), (), tuple(None if m == CONTIGUOUS else "expand" for m in modes))
    if adjoint:
        modes = [CONTIGUOUS] * len(kinds)
    modes_t = tuple(modes)
    spans = tuple(_span(shape, st, 1) if math.prod(shape) else 0 for shape, st in zip(shapes, strides))
    if n == 0:
        return Plan(batch, 0, modes_t, out_shapes, (), input_spans=spans)

    sizes = [k.size for k in kinds] + [k.size for k in out_kinds]
    if adjoint:
        sizes += sizes[:]
    array_modes = list(modes_t) + [CONTIGUOUS] * len(out_kinds)
    if adjoint:
        array_modes += array_modes[:]
    flat_size = max([s for s, m in zip(sizes, array_modes) if m == CONTIGUOUS] or [1])

    if STRIDED not in modes_t:
        per_piece = max(1, min(LIMIT, LIMIT // flat_size))
        pieces = []
        for p0 in range(0, n, per_piece):
            m = min(per_piece, n - p0)
            k = _thread_count(m, threads, cpu)
            pieces.append(_flat_chunks(p0, m, sizes, array_modes, k, _flat_values(len(kinds))))
        return Plan(batch, n, modes_t, out_shapes, tuple(pieces), input_spans=spans)

    strided_idx = [i for i, m in enumerate(modes_t) if m == STRIDED]
    shape_c, strides_c = _coalesce(batch, [full_strides[i] for i in strided_idx])
    if len(shape_c) > MAX_DIMS:
        return Plan(batch, 0, (), (), (), tuple("expand" if m == STRIDED else None for m in modes_t))
    pad = MAX_DIMS - len(shape_c)
    shape4 = (1,) * pad + tuple(shape_c)
    strides4 = [(0,) * pad + tuple(s) for s in strides_c]
    pieces = []
    for p0, sub, bases in _strided_pieces(shape4, strides4, [kinds[i].size for i in strided_idx], flat_size):
        m = math.prod(sub)
        values_strides = [_ZERO4] * len(kinds)
        offsets, lengths = [], []
        for i, (kind, mode) in enumerate(zip(kinds, modes_t)):
            if mode == STRIDED:
                j = strided_idx.index(i)
                values_strides[i] = wp.vec4i(*strides4[j])
                offsets.append(bases[j])
                lengths.append(_span(sub, strides4[j], kind.size))
            elif mode == SINGLE:
                offsets.append(0)
                lengths.append(kind.size)
            else:
                offsets.append(p0 * kind.size)
                lengths.append(m * kind.size)
        for kind in out_kinds:
            offsets.append(p0 * kind.size)
            lengths.append(m * kind.size)
        shape_v = wp.vec4i(*sub)
        k = _thread_count(m, threads, cpu)
        step = math.ceil(m / k)
        chunks = tuple(
            Launch(min(step, m - s), tuple(offsets), tuple(lengths), (s, shape_v, *values_strides), slot)
            for slot, s in enumerate(range(0, m, step))
        )
        pieces.append(chunks)
    return Plan(batch, n, modes_t, out_shapes, tuple(pieces), input_spans=spans)


#: the trailing values of kernels without a strided input (constant, so never re-packed)
_FLAT_VALUES: dict[int, tuple] = {}


def _flat_values(n_inputs: int) -> tuple:
    v = _FLAT_VALUES.get(n_inputs)
    if v is None:
        v = _FLAT_VALUES[n_inputs] = (0, _ONES4, *([_ZERO4] * n_inputs))
    return v


def _flat_chunks(p0: int, m: int, sizes, array_modes, k: int, values: tuple) -> tuple[Launch, ...]:
    """A piece without strided inputs, cut into k chunks that slice every contiguous array."""
    step = math.ceil(m / k)
    chunks = []
    for slot, s in enumerate(range(p0, p0 + m, step)):
        c = min(step, p0 + m - s)
        offsets = tuple(s * size if mode == CONTIGUOUS else 0 for size, mode in zip(sizes, array_modes))
        lengths = tuple(c * size if mode == CONTIGUOUS else size for size, mode in zip(sizes, array_modes))
        chunks.append(Launch(c, offsets, lengths, values, slot))
    return tuple(chunks)


def _strided_pieces(shape4, strides4, sizes, flat_size):
    """Yield (first linear index, sub-shape, base offset of each strided input) for pieces of the
    4-D index space that respect ``LIMIT``: rows of the outermost dimension that still varies,
    as many per piece as fit; a single row that does not fit is cut along the next dimension."""

    def fits(sub) -> bool:
        m = math.prod(sub)
        if m > LIMIT or m * flat_size > LIMIT:
            return False
        return all(_span(sub, st, size) <= LIMIT for st, size in zip(strides4, sizes))

    def split(p0, sub, bases, d):
        if fits(sub) or d >= MAX_DIMS:
            yield p0, tuple(sub), tuple(bases)
            return
        if sub[d] == 1:
            yield from split(p0, sub, bases, d + 1)
            return
        row = list(sub)
        row[d] = 1
        row_n = math.prod(row)
        lo, hi = 0, sub[d]  # the most rows that fit, by bisection
        trial = list(sub)
        while lo < hi:
            trial[d] = (lo + hi + 1) // 2
            if fits(trial):
                lo = trial[d]
            else:
                hi = trial[d] - 1
        rows = max(lo, 1)
        for r0 in range(0, sub[d], rows):
            r = min(rows, sub[d] - r0)
            piece = list(sub)
            piece[d] = r
            piece_bases = [b + r0 * st[d] for b, st in zip(bases, strides4)]
            if r == 1 and not fits(piece):
                yield from split(p0 + r0 * row_n, piece, piece_bases, d + 1)
            else:
                yield p0 + r0 * row_n, tuple(piece), tuple(piece_bases)

    yield from split(0, list(shape4), [0] * len(strides4), 0)
