"""torch custom ops over the Warp kernels: forward, backward, fake (meta) implementations.

Two families:

* elementwise ops (algebra, conversions, ``rotate_axis_angle``): one ``@wp.func`` per element,
  backward through Warp's generated adjoint of the same kernel;
* the point-rotation op (``rotate``, ``rotate_frame``, ``apply_matrix``): flat-array kernels with a
  hand-written backward (``kernels/rotate_kernels.py``), because it is the hot path.

Each op is a ``torch.library.custom_op`` with ``register_fake`` (shapes only, built with
``new_empty`` so the device follows the inputs) and ``register_autograd`` (whose backward is a
second custom op), so ``torch.compile(fullgraph=True)`` traces them without graph breaks.
Validation happens before these ops, in the public functions; here inputs are trusted.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import torch
import warp as wp

from quatbatch.kernels import conversion, quaternion, rotation
from quatbatch.kernels.elementwise import elementwise_kernel
from quatbatch.kernels.rotate_kernels import FORMS, rotation_backward_kernel, rotation_kernel
from quatbatch.kernels.types import KIND_SHAPE, KIND_SIZE, MAT33, QUAT, SCALAR, VEC3, warp_type

from . import _runtime as rt

# -------------------------------------------------------------------------------------------
# Batch layout helpers
# -------------------------------------------------------------------------------------------


def _batch_shape(t: torch.Tensor, kind: str) -> torch.Size:
    return t.shape[: t.dim() - len(KIND_SHAPE[kind])]


def broadcast_batch(*shapes: torch.Size) -> torch.Size:
    """torch.broadcast_shapes, answered in plain Python for concrete shapes: torch's version
    goes through torch._refs and costs ~10 us, as much as a 64-point rotation. Symbolic shapes
    (torch.compile's fake tensors) and mismatches go to torch, which also words the error."""
    first = shapes[0]
    if all(s == first for s in shapes[1:]):
        return first
    rank = max(len(s) for s in shapes)
    out = [1] * rank
    for s in shapes:
        for i, d in enumerate(s, rank - len(s)):
            if type(d) is not int:
                return torch.broadcast_shapes(*shapes)
            if d != 1:
                if out[i] == 1:
                    out[i] = d
                elif out[i] != d:
                    return torch.broadcast_shapes(*shapes)  # raises, naming the sizes
    return torch.Size(out)


def _coalesce(shape: tuple[int, ...], strides: list[tuple[int, ...]]):
    """Drop size-1 dimensions and merge neighbours that every operand walks as one (stride[d] ==
    stride[d+1] * shape[d+1]), so most broadcast patterns fit in few dimensions."""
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


def _broadcast_views(tensors, kinds, batch, ndim=4):
    """Views of ``tensors`` over the common ``batch`` with at most ``ndim`` batch dimensions
    (stride 0 where broadcast), or None when the pattern does not coalesce that far."""
    expanded = [t.expand(tuple(batch) + KIND_SHAPE[k]) for t, k in zip(tensors, kinds)]
    nb = len(batch)
    shape, strides = _coalesce(tuple(batch), [e.stride()[:nb] for e in expanded])
    if len(shape) > ndim:
        return None
    pad = ndim - len(shape)
    shape = [1] * pad + shape
    views = []
    for e, k, st in zip(expanded, kinds, strides):
        st = [0] * pad + list(st)
        views.append(e.as_strided(tuple(shape) + KIND_SHAPE[k], tuple(st) + e.stride()[nb:]))
    return views


def _unit_inner(t: torch.Tensor, kind: str) -> torch.Tensor:
    """Warp's vector and matrix elements need their components contiguous; copy if they are not
    (a transposed (N, 3) tensor, say). Outer strides, slices and expands stay views."""
    k = len(KIND_SHAPE[kind])
    if k == 0:
        return t
    expected = 1
    for size, stride in zip(reversed(t.shape[-k:]), reversed(t.stride()[-k:])):
        if size != 1 and stride != expected:
            return t.contiguous()
        expected *= size
    return t


def fold_vmap_rule(op, kinds, grads_of=None, optional_grads=False):
    """A ``register_vmap`` rule that folds the vmapped dimension into the leading batch dimensions,
    which every quatbatch op broadcasts over: one launch for the whole vmapped batch.

    ``kinds`` gives the element kind of each tensor argument (a tuple, or a function of the
    arguments when it depends on a constant such as the rotation form); other arguments pass
    through. Batched arguments move their vmapped dimension to the front and gain singleton
    dimensions after it, so that every argument's batch dimensions align from the right under it.
    For a backward op (``grads_of[i]`` = the input whose gradient output i is), unbatched inputs are
    expanded (stride 0) to the vmapped size, so that their gradients come out per vmapped entry,
    and each gradient is reshaped back to its input's own shape (``optional_grads``: the op
    returns an empty 1-D placeholder for a gradient not asked for).
    """

    def rule(info, in_dims, *args):
        ks = kinds(args) if callable(kinds) else kinds
        size = info.batch_size
        logical = []
        for a, d, k in zip(args, in_dims, ks):
            shape = tuple(a.shape[:d]) + tuple(a.shape[d + 1 :]) if d is not None else tuple(a.shape)
            logical.append(shape[: len(shape) - len(KIND_SHAPE[k])])
        rank = max(len(b) for b in logical)
        folded = list(args)
        for i, (a, d, b) in enumerate(zip(args, in_dims, logical)):
            x = a.movedim(d, 0) if d is not None else a.unsqueeze(0)
            x = x.reshape((x.shape[0],) + (1,) * (rank - len(b)) + tuple(x.shape[1:]))
            if d is None and grads_of is not None:
                x = x.expand((size,) + tuple(x.shape[1:]))
            folded[i] = x
        out = op(*folded)
        if grads_of is None:
            return out, (0 if isinstance(out, torch.Tensor) else (0,) * len(out))
        outs = (out,) if isinstance(out, torch.Tensor) else tuple(out)
        results, dims = [], []
        for o, src in zip(outs, grads_of):
            if optional_grads and o.numel() == 0 and o.dim() == 1:  # a gradient not asked for
                results.append(o)
                dims.append(None)
                continue
            results.append(o.reshape((size,) + tuple(logical[src]) + KIND_SHAPE[ks[src]]))
            dims.append(0)
        return (results[0], dims[0]) if isinstance(out, torch.Tensor) else (tuple(results), tuple(dims))

    return rule


# -------------------------------------------------------------------------------------------
# Elementwise ops
# -------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Elementwise:
    name: str
    func: object  # @wp.func
    in_kinds: tuple[str, ...]
    out_kinds: tuple[str, ...]


def _elementwise_layout(ins, in_kinds):
    """(batch, n, arrays-builder inputs, ndim) for an elementwise launch."""
    batches = [_batch_shape(t, k) for t, k in zip(ins, in_kinds)]
    batch = broadcast_batch(*batches)
    n = math.prod(batch)
    if all(b == batch for b in batches) and all(t.is_contiguous() for t in ins):  # the common case
        return batch, n, [t.reshape((n,) + KIND_SHAPE[k]) for t, k in zip(ins, in_kinds)], 1
    ins = [_unit_inner(t, k) for t, k in zip(ins, in_kinds)]
    same = all(_batch_shape(t, k) == batch and t.is_contiguous() for t, k in zip(ins, in_kinds))
    if same:
        return batch, n, [t.reshape((n,) + KIND_SHAPE[k]) for t, k in zip(ins, in_kinds)], 1
    views = _broadcast_views(ins, in_kinds, batch)
    if views is None:  # more than four independent broadcast dimensions: copy, then go 1-D
        views = [t.expand(tuple(batch) + KIND_SHAPE[k]).reshape((n,) + KIND_SHAPE[k]) for t, k in zip(ins, in_kinds)]
        return batch, n, views, 1
    return batch, n, views, 4


def _out_views(outs, out_kinds, n, ndim, like_view):
    if ndim == 1:
        return [o.view((n,) + KIND_SHAPE[k]) for o, k in zip(outs, out_kinds)]
    shape4 = like_view.shape[:4]
    return [o.view(tuple(shape4) + KIND_SHAPE[k]) for o, k in zip(outs, out_kinds)]


def _launch_elementwise(spec: Elementwise, ins, outs=None, grads=None):
    """Run ``spec`` forward (``grads`` None: returns the outputs) or backward (returns the input
    gradients, summed over broadcast dimensions to each input's shape)."""
    device, dtype = ins[0].device, ins[0].dtype
    scalar = rt.scalar_type(dtype)
    batch, n, views, ndim = _elementwise_layout(ins, spec.in_kinds)
    if outs is None:
        outs = [ins[0].new_empty(tuple(batch) + KIND_SHAPE[k]) for k in spec.out_kinds]
    if n == 0:
        if grads is None:
            return outs
        return [torch.zeros_like(t) for t in ins]
    kernel = elementwise_kernel(spec.func, spec.in_kinds, spec.out_kinds, ndim)
    in_types = [warp_type(k, scalar) for k in spec.in_kinds]
    out_types = [warp_type(k, scalar) for k in spec.out_kinds]
    out_views = _out_views(outs, spec.out_kinds, n, ndim, views[0])
    args = [rt.typed(v, ty) for v, ty in zip(views, in_types)]
    args += [rt.typed(o, ty) for o, ty in zip(out_views, out_types)]
    # 1-D launches split across CPU threads by slicing every array (one element per thread)
    dim, split = (n, [1] * len(args)) if ndim == 1 else (tuple(views[0].shape[:4]), None)
    if grads is None:
        rt.launch(kernel, dim, args, device, split=split)
        return outs

    # Backward: full-size adjoint buffers per input (zeroed: Warp adjoints accumulate), the
    # incoming gradients as adjoint outputs, then a reduction over broadcast dimensions.
    adj_ins = [torch.zeros(tuple(batch) + KIND_SHAPE[k], dtype=dtype, device=device) for k in spec.in_kinds]
    adj_in_views = _out_views(adj_ins, spec.in_kinds, n, ndim, views[0])
    grad_views = _out_views([g.contiguous() for g in grads], spec.out_kinds, n, ndim, views[0])
    adj = [rt.typed(a, ty) for a, ty in zip(adj_in_views, in_types)]
    adj += [rt.typed(g, ty) for g, ty in zip(grad_views, out_types)]
    rt.launch(kernel, dim, args, device, split=split, adj_arrays=adj)
    return [a.sum_to_size(t.shape) for a, t in zip(adj_ins, ins)]


def _schema(names, n_out):
    args = ", ".join(f"Tensor {n}" for n in names)
    ret = "Tensor" if n_out == 1 else "(" + ", ".join(["Tensor"] * n_out) + ")"
    return f"({args}) -> {ret}"


def _define_elementwise(spec: Elementwise):
    n_in, n_out = len(spec.in_kinds), len(spec.out_kinds)
    in_names = [f"x{i}" for i in range(n_in)]
    grad_names = [f"grad{i}" for i in range(n_out)]

    def forward(*ins):
        outs = _launch_elementwise(spec, ins)
        return outs[0] if n_out == 1 else tuple(outs)

    def forward_fake(*ins):
        batch = broadcast_batch(*(_batch_shape(t, k) for t, k in zip(ins, spec.in_kinds)))
        outs = [ins[0].new_empty(tuple(batch) + KIND_SHAPE[k]) for k in spec.out_kinds]
        return outs[0] if n_out == 1 else tuple(outs)

    def backward_impl(*args):
        ins, grads = args[:n_in], args[n_in:]
        res = _launch_elementwise(spec, ins, grads=grads)
        return res[0] if n_in == 1 else tuple(res)

    def backward_fake(*args):
        res = [t.new_empty(t.shape) for t in args[:n_in]]
        return res[0] if n_in == 1 else tuple(res)

    op = torch.library.custom_op(f"quatbatch::{spec.name}", forward, mutates_args=(), schema=_schema(in_names, n_out))
    op.register_fake(forward_fake)
    op_backward = torch.library.custom_op(
        f"quatbatch::{spec.name}_backward", backward_impl, mutates_args=(), schema=_schema(in_names + grad_names, n_in)
    )
    op_backward.register_fake(backward_fake)

    def setup_context(ctx, inputs, output):
        ctx.save_for_backward(*inputs)

    def backward(ctx, *grads):
        ins = ctx.saved_tensors
        batch = broadcast_batch(*(_batch_shape(t, k) for t, k in zip(ins, spec.in_kinds)))
        grads = [
            g if g is not None else ins[0].new_zeros(tuple(batch) + KIND_SHAPE[k])
            for g, k in zip(grads, spec.out_kinds)
        ]
        res = op_backward(*ins, *grads)
        res = (res,) if n_in == 1 else res
        return tuple(r if need else None for r, need in zip(res, ctx.needs_input_grad))

    op.register_autograd(backward, setup_context=setup_context)
    op.register_vmap(fold_vmap_rule(op, spec.in_kinds))
    op_backward.register_vmap(fold_vmap_rule(op_backward, spec.in_kinds + spec.out_kinds, grads_of=list(range(n_in))))
    return op, op_backward


ELEMENTWISE = [
    Elementwise("multiply", quaternion.hamilton_product, (QUAT, QUAT), (QUAT,)),
    Elementwise("conjugate", quaternion.conjugate, (QUAT,), (QUAT,)),
    Elementwise("norm_squared", quaternion.norm_squared, (QUAT,), (SCALAR,)),
    Elementwise("norm", quaternion.norm, (QUAT,), (SCALAR,)),
    Elementwise("inverse", quaternion.inverse, (QUAT,), (QUAT,)),
    Elementwise("normalize", quaternion.normalize, (QUAT,), (QUAT,)),
    Elementwise("to_matrix", rotation.quat_to_matrix, (QUAT,), (MAT33,)),
    Elementwise("to_matrix_unit", rotation.quat_to_matrix_unit, (QUAT,), (MAT33,)),
    Elementwise("from_matrix", conversion.from_matrix, (MAT33,), (QUAT,)),
    Elementwise("from_axis_angle", conversion.from_axis_angle, (VEC3, SCALAR), (QUAT,)),
    Elementwise("to_axis_angle", conversion.to_axis_angle, (QUAT,), (VEC3, SCALAR)),
    Elementwise("from_euler_zxz", conversion.from_euler_zxz, (SCALAR, SCALAR, SCALAR), (QUAT,)),
    Elementwise("to_euler_zxz", conversion.to_euler_zxz, (QUAT,), (VEC3,)),
    Elementwise("rotate_axis_angle", rotation.rotate_axis_angle, (VEC3, SCALAR, VEC3), (VEC3,)),
]
SPECS = {spec.name: spec for spec in ELEMENTWISE}
_DEFINED = {spec.name: _define_elementwise(spec) for spec in ELEMENTWISE}
OPS = {name: pair[0] for name, pair in _DEFINED.items()}
BACKWARD_OPS = {name: pair[1] for name, pair in _DEFINED.items()}


# -------------------------------------------------------------------------------------------
# The point-rotation op
# -------------------------------------------------------------------------------------------

#: flat offsets are int32 inside the kernels: pieces stay below this many operator scalars
_MAX_FLAT = (1 << 31) - 1


@dataclass
class _RotationLayout:
    layout: str
    batch: tuple[int, ...]
    n: int
    op: torch.Tensor  # flat-array source for the operator
    points: torch.Tensor  # flat-array source for the points
    shape: tuple[int, int, int, int] = (1, 1, 1, 1)
    op_strides: tuple[int, int, int, int] = (0, 0, 0, 0)
    point_strides: tuple[int, int, int, int] = (0, 0, 0, 0)


def _rotation_layout(op: torch.Tensor, points: torch.Tensor, op_kind: str) -> _RotationLayout:
    op_batch, point_batch = _batch_shape(op, op_kind), points.shape[:-1]
    if op_batch == point_batch and op.is_contiguous() and points.is_contiguous():  # the common case first
        return _RotationLayout("paired", tuple(point_batch), points.numel() // 3, op, points)
    size = KIND_SIZE[op_kind]
    if op.numel() == size and len(op_batch) <= len(point_batch) and points.is_contiguous():  # the next one
        return _RotationLayout("shared", tuple(point_batch), points.numel() // 3, op.reshape(size), points)
    batch = tuple(broadcast_batch(op_batch, point_batch))
    n = math.prod(batch)
    op, points = _unit_inner(op, op_kind), _unit_inner(points, VEC3)
    if op.numel() == size and points.shape[:-1] == batch and points.is_contiguous():
        return _RotationLayout("shared", batch, n, op.contiguous(), points)
    if (
        _batch_shape(op, op_kind) == batch
        and points.shape[:-1] == batch
        and op.is_contiguous()
        and points.is_contiguous()
    ):
        return _RotationLayout("paired", batch, n, op, points)
    views = _broadcast_views([op, points], [op_kind, VEC3], batch)
    if views is None:  # more than four independent broadcast dimensions: copy them
        full = [t.expand(batch + KIND_SHAPE[k]).contiguous() for t, k in ((op, op_kind), (points, VEC3))]
        return _RotationLayout("paired", batch, n, *full)
    vo, vp = views
    return _RotationLayout(
        "strided", batch, n, vo, vp, tuple(vo.shape[:4]), tuple(vo.stride()[:4]), tuple(vp.stride()[:4])
    )


def _pieces(lay: _RotationLayout, op_src: torch.Tensor, op_kind: str, *per_point: torch.Tensor):
    """Yield (count, operator, points, *per_point) pieces small enough for int32 flat offsets
    (a paired batch of 4e8 quaternions is 1.6e9 scalars; beyond 2^31 it is launched in pieces).
    ``per_point`` are buffers sliced alongside (outputs, gradients)."""
    per_piece = _MAX_FLAT // KIND_SIZE[op_kind]
    if lay.layout == "strided" or lay.n <= per_piece:
        yield (lay.n, op_src, lay.points, *per_point)
        return
    per_point = [b.view(lay.n, -1) if b.numel() else b for b in per_point]
    ops = op_src.reshape((-1,) + KIND_SHAPE[op_kind])
    pts = lay.points.reshape(-1, 3)
    for s in range(0, lay.n, per_piece):
        m = min(per_piece, lay.n - s)
        piece = [b[s : s + m] if b.numel() else b for b in per_point]
        yield (m, op_src if lay.layout == "shared" else ops[s : s + m], pts[s : s + m], *piece)


@functools.cache
def _split(layout: str, op_size: int, *per_point):
    """How a CPU launch is cut across threads, as (split, start_index): the paired and shared
    layouts slice every per-point array (the operator too, when paired; ``per_point`` gives the
    scalars per point of the arrays after the operator, None for an empty placeholder); the
    strided layout offsets its thread index instead (``start``, the first of its values)."""
    if layout == "strided":
        return None, 0
    return (op_size if layout == "paired" else None, *per_point), None


def _layout_values(lay: _RotationLayout):
    """The kernels' trailing values: thread offset, batch shape, element strides."""
    if lay.layout != "strided":
        return _UNUSED_LAYOUT_VALUES
    return [0, wp.vec4i(*lay.shape), wp.vec4i(*lay.op_strides), wp.vec4i(*lay.point_strides)]


#: paired and shared kernels ignore these: one constant tuple, so launches never re-pack it
_UNUSED_LAYOUT_VALUES = (0, wp.vec4i(1, 1, 1, 1), wp.vec4i(0, 0, 0, 0), wp.vec4i(0, 0, 0, 0))


def _form_name(method: str, assume_unit: bool) -> str:
    return method + ("_unit" if assume_unit else "")


def rotate_forward(
    op: torch.Tensor, points: torch.Tensor, form: str, inverse: bool, out: torch.Tensor | None = None
) -> torch.Tensor:
    """Rotate into ``out`` (validated by the caller: contiguous, the batch shape, not overlapping
    the operator, and either disjoint from the points or exactly them) or a new tensor.

    A new large CPU result comes straight from the OS, and its first write faults every 4 KiB
    page in: for 4e6 points that costs longer than the rotation, which is what ``out=`` avoids.
    (Advising transparent huge pages was tried: faster until memory fragmented, then direct
    compaction stalled calls for 100+ ms.)"""
    spec = FORMS[form]
    lay = _rotation_layout(op, points, spec.operator)
    if out is None:
        out = points.new_empty(lay.batch + (3,))
    if lay.n == 0:
        return out
    op_src, kernel_form, op_kind = lay.op, form, spec.operator
    scalar = rt.scalar_type(points.dtype)
    if lay.layout == "shared" and form in ("matrix", "matrix_unit") and scalar in (wp.float32, wp.float64):
        # One quaternion for every point: build its matrix once, then apply that matrix. (Not
        # for half-precision storage: a float16 matrix would round R before it is applied, and
        # the per-point kernel builds R in float32.)
        to_matrix = SPECS["to_matrix_unit" if form == "matrix_unit" else "to_matrix"]
        op_src = _launch_elementwise(to_matrix, [op_src.reshape(1, 4)])[0]
        kernel_form, op_kind = "apply_matrix", MAT33
    kernel = rotation_kernel(kernel_form, lay.layout, inverse, scalar)
    split, start = _split(lay.layout, KIND_SIZE[op_kind], 3, 3)
    values = _layout_values(lay)
    if lay.n <= _MAX_FLAT // KIND_SIZE[op_kind]:  # one piece: the common case, without _pieces
        arrays = [rt.flat(op_src), rt.flat(lay.points), rt.flat(out)]
        rt.launch(kernel, lay.n, arrays, out.device, values=values, split=split, start_index=start)
        return out
    for m, op_piece, points_piece, out_piece in _pieces(lay, op_src, op_kind, out):
        arrays = [rt.flat(op_piece), rt.flat(points_piece), rt.flat(out_piece)]
        rt.launch(kernel, m, arrays, out.device, values=values, split=split, start_index=start)
    return out


def rotate_backward(
    op: torch.Tensor,
    points: torch.Tensor,
    grad: torch.Tensor,
    form: str,
    inverse: bool,
    need_op: bool,
    need_points: bool,
):
    spec = FORMS[form]
    lay = _rotation_layout(op, points, spec.operator)
    size = KIND_SIZE[spec.operator]
    op_shape = KIND_SHAPE[spec.operator]
    grad_op = op.new_empty(lay.batch + op_shape) if need_op else op.new_empty(0)
    grad_points = points.new_empty(lay.batch + (3,)) if need_points else points.new_empty(0)
    if lay.n > 0 and (need_op or need_points):
        kernel = rotation_backward_kernel(form, lay.layout, inverse, need_op, need_points, rt.scalar_type(points.dtype))
        # incoming gradients are often expanded (the gradient of a .sum()): one contiguous copy
        g = grad.expand(lay.batch + (3,)).contiguous().view(-1, 3)
        gop = grad_op.view((-1,) + op_shape) if need_op else grad_op
        gpt = grad_points.view(-1, 3) if need_points else grad_points
        split, start = _split(lay.layout, size, 3, 3, size if need_op else None, 3 if need_points else None)
        values = _layout_values(lay)
        for m, *pieces in _pieces(lay, lay.op, spec.operator, g, gop, gpt):
            arrays = [rt.flat(p) for p in pieces]
            rt.launch(kernel, m, arrays, points.device, values=values, split=split, start_index=start)
    if need_op:
        grad_op = grad_op.sum_to_size(op.shape)
    if need_points:
        grad_points = grad_points.sum_to_size(points.shape)
    return grad_op, grad_points


@torch.library.custom_op("quatbatch::rotate_points", mutates_args=())
def rotate_points(op: torch.Tensor, points: torch.Tensor, form: str, inverse: bool) -> torch.Tensor:
    return rotate_forward(op, points, form, inverse)


@rotate_points.register_fake
def _(op, points, form, inverse):
    kind = FORMS[form].operator
    batch = torch.broadcast_shapes(_batch_shape(op, kind), points.shape[:-1])
    return points.new_empty(tuple(batch) + (3,))


@torch.library.custom_op("quatbatch::rotate_points_backward", mutates_args=())
def rotate_points_backward(
    op: torch.Tensor,
    points: torch.Tensor,
    grad: torch.Tensor,
    form: str,
    inverse: bool,
    need_op: bool,
    need_points: bool,
) -> tuple[torch.Tensor, torch.Tensor]:
    return rotate_backward(op, points, grad, form, inverse, need_op, need_points)


@rotate_points_backward.register_fake
def _(op, points, grad, form, inverse, need_op, need_points):
    return (op.new_empty(op.shape) if need_op else op.new_empty(0)), (
        points.new_empty(points.shape) if need_points else points.new_empty(0)
    )


def _rotate_setup_context(ctx, inputs, output):
    op, points, form, inverse = inputs
    ctx.save_for_backward(op, points)
    ctx.form, ctx.inverse = form, inverse


def _rotate_backward(ctx, grad):
    op, points = ctx.saved_tensors
    need_op, need_points = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
    grad_op, grad_points = rotate_points_backward(op, points, grad, ctx.form, ctx.inverse, need_op, need_points)
    return (grad_op if need_op else None), (grad_points if need_points else None), None, None


rotate_points.register_autograd(_rotate_backward, setup_context=_rotate_setup_context)


# tensor kinds from the form argument: (op, points, form, ...) and (op, points, grad, form, ...)
rotate_points.register_vmap(fold_vmap_rule(rotate_points, lambda args: [FORMS[args[2]].operator, VEC3]))
rotate_points_backward.register_vmap(
    fold_vmap_rule(
        rotate_points_backward,
        lambda args: [FORMS[args[3]].operator, VEC3, VEC3],
        grads_of=[0, 1],
        optional_grads=True,
    )
)
