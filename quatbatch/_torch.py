"""The torch front: every declared op (``_op``) as a differentiable, compilable torch op.

One call takes one straight path: validate (a few attribute reads when the call is well formed;
typed errors naming the argument otherwise), choose a route, run.

Routes, from the cheapest:

* **direct**: a plain eager call that needs no gradient: the plan is looked up (``_plan``, cached
  by shapes and strides) and the kernel launched on the tensors' memory, no dispatcher involved
  (the custom op's dispatch alone costs as much as a 64-point rotation);
* **Function**: gradients, forward-mode AD (dual tensors) or ``torch.func`` transforms: an
  ``autograd.Function`` per op with the op's backward and a forward-mode rule (``jvp``), built
  from the vector-Jacobian product with one-hot cotangents; under ``torch.func`` transforms its
  variant that calls the custom ops, whose vmap rules fold the mapped dimension into the batch;
* **custom op**: under ``torch.compile`` and dispatch or function modes: ``quatbatch::<op>``
  (``torch.library.custom_op``) with ``register_fake``, ``register_autograd`` and
  ``register_vmap``, so ``torch.compile(fullgraph=True)`` traces it without graph breaks.

Backward passes (``vjp``): an op with a hand-written VJP runs it through the same engine, one
element per thread, writing each input's per-element gradient (never accumulating); an op without
one launches Warp's adjoint of its forward kernel over inputs laid out contiguously, into zeroed
buffers. Either way the gradient of a broadcast input is then summed to its shape.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
import warp as wp

from . import _compat, _plan, _runtime
from ._op import OPS, Op
from ._public import Front
from .kernels.engine import elementwise_kernel

FLOATS = (torch.float32, torch.float64)
HALVES = (torch.float16, torch.bfloat16)
_SCALARS = {
    torch.float32: wp.float32,
    torch.float64: wp.float64,
    torch.float16: wp.float16,
    torch.bfloat16: wp.bfloat16,
}
_DTYPE_TEXT = {False: "float32 or float64", True: "float16, bfloat16, float32 or float64"}

_modes_active = _compat.transforms_or_modes_check()
_functorch_active = _compat.functorch_check()
_forward_ad_active = _compat.forward_ad_check()


# -------------------------------------------------------------------------------------------
# Validation
# -------------------------------------------------------------------------------------------


def _autocast(device_type: str) -> bool:
    try:
        return torch.is_autocast_enabled(device_type)
    except (TypeError, RuntimeError):  # device types autocast does not know
        return False


def validate(op: Op, args: Sequence) -> tuple[torch.Tensor, ...]:
    """The inputs of ``op`` checked one by one, each error naming its argument: tensors, dense,
    floating point of a dtype ``op`` supports, one dtype and one device for all. Inside an
    autocast region half and bfloat16 inputs are computed in float32 (autocast's rule for
    precision-sensitive ops), and the result is float32. Shapes are checked by the plan."""
    out = []
    for name, a in zip(op.input_names, args):
        if not isinstance(a, torch.Tensor):
            raise TypeError(f"Expected `{name}` to be a torch.Tensor, got {type(a).__name__}.")
        if a.layout != torch.strided:
            raise TypeError(f"Expected `{name}` to be a dense tensor, got layout {a.layout}.")
        if a.dtype in HALVES and _autocast(a.device.type):
            a = a.float()
        elif a.dtype not in FLOATS and not (op.half and a.dtype in HALVES):
            raise TypeError(f"Expected `{name}` to be {_DTYPE_TEXT[op.half]}, got {a.dtype}.")
        out.append(a)
    (n0, t0) = op.input_names[0], out[0]
    for name, a in zip(op.input_names[1:], out[1:]):
        if a.dtype != t0.dtype:
            raise TypeError(f"Expected `{n0}` and `{name}` to have the same dtype, got {t0.dtype} and {a.dtype}.")
        if a.device != t0.device:
            raise TypeError(f"Expected `{n0}` and `{name}` on the same device, got {t0.device} and {a.device}.")
    return tuple(out)


def _well_formed(op: Op, args: Sequence) -> bool:
    """The common call in a few attribute reads: plain dense tensors of one supported dtype on
    one CPU or CUDA device (anything else takes ``validate``, which names the problem)."""
    a0 = args[0]
    if type(a0) is not torch.Tensor or a0.layout is not torch.strided:
        return False
    dtype, dev = a0.dtype, a0.get_device()
    if dtype is not torch.float32 and dtype is not torch.float64:
        if not (op.half and dtype in HALVES) or _autocast(a0.device.type):
            return False
    if dev < 0 and not a0.is_cpu:  # meta and other devices
        return False
    for a in args[1:]:
        if (
            type(a) is not torch.Tensor
            or a.dtype is not dtype
            or a.get_device() != dev
            or a.layout is not torch.strided
        ):
            return False
        if dev < 0 and not a.is_cpu:  # get_device() is -1 for meta tensors too
            return False
    return True


# -------------------------------------------------------------------------------------------
# The direct route: plan, allocate, launch
# -------------------------------------------------------------------------------------------

_device_names: dict[torch.device, str] = {}


def device_name(device: torch.device) -> str:
    """Warp's name of a torch device (a bare ``cuda`` is the current one)."""
    name = _device_names.get(device)
    if name is None:
        if device.type == "cuda":
            index = device.index if device.index is not None else torch.cuda.current_device()
            name = f"cuda:{index}"
        elif device.type == "cpu":
            name = "cpu"
        else:
            raise TypeError(f"quatbatch runs on CPU and CUDA tensors, got a tensor on {device}.")
        _device_names[device] = name
    return name


_streams: dict[tuple[int, int], Any] = {}


def _warp_stream(device: torch.device):
    """Warp's view of torch's current stream on a CUDA device (cached: building one per call
    costs more than the launch), so work is ordered with the caller's torch work without a sync."""
    ts = torch.cuda.current_stream(device)
    key = (ts.device_index, ts.cuda_stream)
    stream = _streams.get(key)
    if stream is None:
        _runtime.ensure_init()
        stream = _streams[key] = wp.stream_from_torch(ts)
    return stream


_plans: dict[tuple, _runtime.Prepared | _plan.Plan] = {}
_MAX_PLANS = 4096


def _prepared(args, plan: _plan.Plan, kinds) -> list[torch.Tensor]:
    out = []
    for a, how, kind in zip(args, plan.prepare or (), kinds):
        if how == "contiguous":
            a = a.contiguous()
        elif how == "expand":
            a = a.expand(plan.batch + kind.shape).contiguous()
        out.append(a)
    return out


def _entry(op: Op, args, stores=None, adjoint=False) -> _runtime.Prepared | _plan.Plan:
    """The cached plan of this call's shapes and strides (or the copies to make first)."""
    a0 = args[0]
    dev = a0.get_device()
    threads = _runtime.get_num_threads() if dev < 0 else 1
    if len(args) == 1:
        key: tuple = (op, stores, adjoint, a0.dtype, dev, threads, a0.shape, a0.stride())
    elif len(args) == 2:
        a1 = args[1]
        key = (op, stores, adjoint, a0.dtype, dev, threads, a0.shape, a0.stride(), a1.shape, a1.stride())
    else:
        key = (op, stores, adjoint, a0.dtype, dev, threads, *[(a.shape, a.stride()) for a in args])
    entry = _plans.get(key)
    if entry is None:
        entry = _new_entry(op, args, stores, adjoint, threads)
        if len(_plans) >= _MAX_PLANS:
            _plans.clear()
        _plans[key] = entry
    return entry


def _new_entry(op: Op, args, stores, adjoint, threads) -> _runtime.Prepared | _plan.Plan:
    a0 = args[0]
    plan = _plan.make_plan(
        op.input_names,
        op.input_kinds,
        op.outputs,
        tuple(tuple(a.shape) for a in args),
        tuple(a.stride() for a in args),
        threads,
        a0.device.type == "cpu",
        adjoint,
    )
    if plan.prepare is not None:
        return plan
    scalar = _SCALARS[a0.dtype]
    spec = op.adjoint_spec(scalar) if adjoint else op.spec(plan.modes, scalar, stores)
    kernel = elementwise_kernel(spec) if plan.n else None
    device = _runtime.warp_device(device_name(a0.device))
    n_adj = len(op.inputs) + len(op.outputs) if adjoint else 0
    return _runtime.Prepared(plan, kernel, device, scalar, a0.element_size(), n_adj)


def _empty_outputs(op: Op, plan: _plan.Plan, like: torch.Tensor, stores=None) -> list[torch.Tensor]:
    if stores is None:
        return [torch.empty(shape, dtype=like.dtype, device=like.device) for shape in plan.out_shapes]
    return [
        torch.empty(shape, dtype=like.dtype, device=like.device) if store else like.new_empty(0)
        for shape, store in zip(plan.out_shapes, stores)
    ]


def direct(op: Op, args: Sequence[torch.Tensor], outs: list | None = None, stores=None) -> list[torch.Tensor]:
    """Run ``op`` on validated tensors, into ``outs`` (validated by the caller) or new tensors."""
    entry = _entry(op, args, stores)
    if isinstance(entry, _plan.Plan):  # copies first (see Plan.prepare), then the plan of the copies
        return direct(op, _prepared(args, entry, op.input_kinds), outs, stores)
    a0 = args[0]
    plan = entry.plan
    if outs is None:
        outs = _empty_outputs(op, plan, a0, stores)
    if plan.n:
        ptrs = [a.data_ptr() for a in args] + [o.data_ptr() for o in outs]
        entry(ptrs, _warp_stream(a0.device) if a0.is_cuda else None)
    return outs


# -------------------------------------------------------------------------------------------
# Gradients: the vector-Jacobian product of any op
# -------------------------------------------------------------------------------------------


def _batch(a: torch.Tensor, kind) -> tuple:
    return tuple(a.shape[: a.dim() - len(kind.shape)])


def _zeros_like_output(like: torch.Tensor, shape) -> torch.Tensor:
    return like.new_zeros(()).expand(shape)  # read as one element (stride 0): nothing is allocated


def vjp_rows(op: Op, args, grads, needs) -> list[torch.Tensor | None]:
    """Per-element input gradients over the broadcast batch (``batch + kind.shape`` each), or
    None where not needed. ``grads`` may hold None for an output nobody used."""
    batch = tuple(_plan.broadcast_shapes([(n, _batch(a, k)) for (n, k), a in zip(op.inputs, args)]))
    grads = [g if g is not None else _zeros_like_output(args[0], batch + k.shape) for g, k in zip(grads, op.outputs)]
    if op.backward_op is not None:
        stores = tuple(bool(n) for n in needs)
        rows = direct(op.backward_op, list(args) + list(grads), stores=stores)
        return [r if n else None for r, n in zip(rows, needs)]
    # Warp's adjoint of the forward kernel: contiguous inputs and zeroed adjoint buffers
    xs = [a if _batch(a, k) == batch and a.is_contiguous() else a.expand(batch + k.shape).contiguous()
          for a, k in zip(args, op.input_kinds)]  # fmt: skip
    gs = [g.expand(batch + k.shape).contiguous() for g, k in zip(grads, op.outputs)]
    adj = [torch.zeros(batch + k.shape, dtype=args[0].dtype, device=args[0].device) for k in op.input_kinds]
    if math.prod(batch):
        entry = _entry(op, xs, adjoint=True)
        if isinstance(entry, _plan.Plan):  # cannot happen: xs are contiguous and full-size
            raise AssertionError(f"{op.name}: adjoint inputs not laid out contiguously")
        scratch = _empty_outputs(op, entry.plan, xs[0])  # the adjoint's forward replay writes here
        ptrs = [t.data_ptr() for t in xs + scratch + adj + gs]
        entry(ptrs, _warp_stream(xs[0].device) if xs[0].is_cuda else None)
    return [a if n else None for a, n in zip(adj, needs)]


def vjp(op: Op, args, grads, needs) -> list[torch.Tensor | None]:
    """Input gradients, each summed to its input's shape (None where not needed)."""
    rows = vjp_rows(op, args, grads, needs)
    return [r.sum_to_size(a.shape) if r is not None else None for r, a in zip(rows, args)]


def jvp(op: Op, args, tangents, vjp_fn=None) -> list[torch.Tensor]:
    """Exact forward-mode tangents from the VJP: the Jacobian row of output component c is the
    VJP with the one-hot cotangent e_c (at most 16 components per element), so
    tangent_out[c] = sum over inputs of <row_c, tangent_in>, per element. The inputs are expanded
    (not copied) to the batch first, so the VJP sums nothing over broadcast dimensions;
    ``vjp_fn`` is ``vjp`` or, under torch.func transforms, the custom backward op."""
    vjp_fn = vjp_fn or vjp
    batch = tuple(_plan.broadcast_shapes([(n, _batch(a, k)) for (n, k), a in zip(op.inputs, args)]))
    args = [a.expand(batch + k.shape) for a, k in zip(args, op.input_kinds)]
    needs = tuple(t is not None for t in tangents)
    tans = [None if t is None else t.expand(batch + k.shape) for t, k in zip(tangents, op.input_kinds)]
    results = []
    for j, kind in enumerate(op.outputs):
        components = []
        for c in range(kind.size):
            grads = []
            for jj, kk in enumerate(op.outputs):
                onehot = args[0].new_zeros(kk.size)
                if jj == j:
                    onehot[c] = 1
                grads.append(onehot.reshape(kk.shape).expand(batch + kk.shape))
            rows = vjp_fn(args, grads, needs)
            total = args[0].new_zeros(batch)
            for row, tan in zip(rows, tans):
                if tan is not None:
                    total = total + (row * tan).reshape(batch + (-1,)).sum(-1)
            components.append(total)
        results.append(torch.stack(components, -1).reshape(batch + kind.shape))
    return results


def _no_second_derivative(name: str) -> RuntimeError:
    return RuntimeError(
        f"quatbatch.{name} has no second derivative: its backward pass is a Warp kernel, so "
        "differentiating through its gradient (create_graph=True then backward, gradgradcheck, "
        "torch.func.hessian) is not supported."
    )


class _FirstDerivativeOnly(torch.autograd.Function):
    """Identity on gradients whose own backward and forward-mode rule raise, naming the op.
    (torch's DelayedError node does the same for backward, but fails under vmap.)"""

    generate_vmap_rule = True

    @staticmethod
    def forward(name, n_grads, *tensors):
        # ``tensors`` = the gradients, then the tensors they were computed from (the op's inputs
        # and incoming gradients), which tie the clones into the graph being recorded
        return tuple(g.clone() for g in tensors[:n_grads])

    @staticmethod
    def setup_context(ctx, inputs, output):
        ctx.quatbatch_name = inputs[0]

    @staticmethod
    def backward(ctx, *grads):
        raise _no_second_derivative(ctx.quatbatch_name)

    @staticmethod
    def jvp(ctx, *tangents):
        raise _no_second_derivative(ctx.quatbatch_name)


def _guard(name: str, grads, sources):
    """``grads`` made to raise, naming the op, if anything differentiates through them. Only built
    when autograd records the backward (create_graph=True, or inside torch.func transforms)."""
    live = [g for g in grads if g is not None]
    if not live or not torch.is_grad_enabled() or torch.compiler.is_compiling():
        return tuple(grads)
    sources = [t for t in sources if t is not None]
    guarded = iter(_FirstDerivativeOnly.apply(name, len(live), *live, *sources))
    return tuple(next(guarded) if g is not None else None for g in grads)


# -------------------------------------------------------------------------------------------
# Custom ops (torch.compile, dispatch modes) and autograd Functions, generated per op
# -------------------------------------------------------------------------------------------


def _fold_vmap_rule(op, kinds, grads_of=None):
    """A ``register_vmap`` rule that folds the vmapped dimension into the leading batch
    dimensions, which every op broadcasts over: one launch for the whole vmapped batch.

    Batched arguments move their vmapped dimension to the front and gain singleton dimensions
    after it, so every argument's batch dimensions align from the right under it. For a backward
    op (``grads_of[i]`` = the input whose gradient output i is), unbatched inputs are expanded
    (stride 0) to the vmapped size so that their gradients come out per vmapped entry, and each
    gradient is reshaped back to its input's own shape (an empty 1-D placeholder stands for a
    gradient not asked for)."""

    def rule(info, in_dims, *args):
        size = info.batch_size
        tensors = [a for a in args if isinstance(a, torch.Tensor)]
        dims = [d for a, d in zip(args, in_dims) if isinstance(a, torch.Tensor)]
        logical = []
        for a, d, k in zip(tensors, dims, kinds):
            shape = tuple(a.shape[:d]) + tuple(a.shape[d + 1 :]) if d is not None else tuple(a.shape)
            logical.append(shape[: len(shape) - len(k.shape)])
        rank = max(len(b) for b in logical)
        folded = []
        for a, d, b in zip(tensors, dims, logical):
            x = a.movedim(d, 0) if d is not None else a.unsqueeze(0)
            x = x.reshape((x.shape[0],) + (1,) * (rank - len(b)) + tuple(x.shape[1:]))
            if d is None and grads_of is not None:
                x = x.expand((size,) + tuple(x.shape[1:]))
            folded.append(x)
        extra = [a for a in args if not isinstance(a, torch.Tensor)]
        out = op(*folded, *extra)
        if grads_of is None:
            return out, (0 if isinstance(out, torch.Tensor) else (0,) * len(out))
        outs = (out,) if isinstance(out, torch.Tensor) else tuple(out)
        results: list[torch.Tensor] = []
        out_dims: list[int | None] = []
        for o, src in zip(outs, grads_of):
            if o.numel() == 0 and o.dim() == 1:  # a gradient not asked for
                results.append(o)
                out_dims.append(None)
                continue
            results.append(o.reshape((size,) + tuple(logical[src]) + kinds[src].shape))
            out_dims.append(0)
        if isinstance(out, torch.Tensor):
            return results[0], out_dims[0]
        return tuple(results), tuple(out_dims)

    return rule


def _schema(names: Sequence[str], n_out: int, extra: str = "") -> str:
    args = ", ".join([f"Tensor {n}" for n in names] + ([extra] if extra else []))
    ret = "Tensor" if n_out == 1 else "(" + ", ".join(["Tensor"] * n_out) + ")"
    return f"({args}) -> {ret}"


class Compiled:
    """The custom ops and autograd Functions of one op (built on first use)."""

    def __init__(self, op: Op):
        self.op = op
        n_in, n_out = len(op.inputs), len(op.outputs)
        names = op.input_names
        grad_names = [f"grad{j}" for j in range(n_out)]
        need_names = ", ".join(f"bool need{i}" for i in range(n_in))
        single = n_out == 1

        def forward_impl(*args):
            outs = direct(op, args)
            return outs[0] if single else tuple(outs)

        def forward_fake(*args):
            batch = torch.broadcast_shapes(*(_batch(a, k) for a, k in zip(args, op.input_kinds)))
            outs = [args[0].new_empty(tuple(batch) + k.shape) for k in op.outputs]
            return outs[0] if single else tuple(outs)

        def backward_impl(*args):
            ins, grads, needs = args[:n_in], args[n_in : n_in + n_out], args[n_in + n_out :]
            res = vjp(op, ins, grads, needs)
            res = [r if r is not None else ins[0].new_empty(0) for r in res]
            return res[0] if n_in == 1 else tuple(res)

        def backward_fake(*args):
            ins, needs = args[:n_in], args[n_in + n_out :]
            res = [a.new_empty(a.shape) if need else a.new_empty(0) for a, need in zip(ins, needs)]
            return res[0] if n_in == 1 else tuple(res)

        self.forward = torch.library.custom_op(
            f"quatbatch::{op.name}", forward_impl, mutates_args=(), schema=_schema(names, n_out)
        )
        self.forward.register_fake(forward_fake)
        self.backward = torch.library.custom_op(
            f"quatbatch::{op.name}_backward",
            backward_impl,
            mutates_args=(),
            schema=_schema(list(names) + grad_names, n_in, need_names),
        )
        self.backward.register_fake(backward_fake)

        backward_op = self.backward

        def setup_context(ctx, inputs, output):
            ctx.save_for_backward(*inputs)

        def autograd_backward(ctx, *grads):
            ins = ctx.saved_tensors
            needs = [bool(n) for n in ctx.needs_input_grad]
            batch = torch.broadcast_shapes(*(_batch(a, k) for a, k in zip(ins, op.input_kinds)))
            grads = tuple(
                g if g is not None else ins[0].new_zeros(tuple(batch) + k.shape) for g, k in zip(grads, op.outputs)
            )
            res = backward_op(*ins, *grads, *needs)
            res = (res,) if n_in == 1 else res
            return tuple(r if need else None for r, need in zip(res, needs))

        self.forward.register_autograd(autograd_backward, setup_context=setup_context)
        self.forward.register_vmap(_fold_vmap_rule(self.forward, op.input_kinds))
        self.backward.register_vmap(
            _fold_vmap_rule(self.backward, op.input_kinds + op.outputs, grads_of=list(range(n_in)))
        )
        self.function = _function(op, self, traceable=False)
        self.traceable = _function(op, self, traceable=True)


def _function(op: Op, compiled: Compiled, traceable: bool):
    """The autograd.Function of ``op``: eager (engine calls) or traceable (custom-op calls, so
    functorch's vmap runs through their vmap rules)."""
    n_in = len(op.inputs)
    single = len(op.outputs) == 1

    def run_forward(args):
        if traceable:
            return compiled.forward(*args)
        outs = direct(op, args)
        return outs[0] if single else tuple(outs)

    def run_vjp(args, grads, needs):
        if traceable:
            grads = list(grads)
            batch = torch.broadcast_shapes(*(_batch(a, k) for a, k in zip(args, op.input_kinds)))
            grads = [
                g if g is not None else args[0].new_zeros(tuple(batch) + k.shape) for g, k in zip(grads, op.outputs)
            ]
            res = compiled.backward(*args, *grads, *needs)
            res = (res,) if n_in == 1 else tuple(res)
            return [r if n else None for r, n in zip(res, needs)]
        return vjp(op, args, grads, needs)

    class Function(torch.autograd.Function):
        generate_vmap_rule = True

        @staticmethod
        def forward(*args):
            return run_forward(args)

        @staticmethod
        def setup_context(ctx, inputs, output):
            ctx.save_for_backward(*inputs)
            ctx.save_for_forward(*inputs)

        @staticmethod
        def backward(ctx, *grads):
            # Detached: the backward kernels are not themselves differentiable (see the guard).
            sources = (*ctx.saved_tensors, *grads)
            ins = [t.detach() for t in ctx.saved_tensors]
            grads = tuple(g.detach() if g is not None else None for g in grads)
            needs = tuple(bool(n) for n in ctx.needs_input_grad[:n_in])
            result = run_vjp(ins, grads, needs)
            return _guard(op.public_name, result, sources)

        @staticmethod
        def jvp(ctx, *tangents):
            ins = [t.detach() for t in ctx.saved_tensors]
            out = jvp(op, ins, tangents[:n_in], run_vjp)
            return out[0] if single else tuple(out)

    Function.__name__ = Function.__qualname__ = f"{op.name}_{'traceable' if traceable else 'function'}"
    return Function


_compiled: dict[Op, Compiled] = {}


def compiled(op: Op) -> Compiled:
    c = _compiled.get(op)
    if c is None:
        c = _compiled[op] = Compiled(op)
    return c


def register_all() -> None:
    """Build every declared op's custom ops now (torch.compile must not meet a registration
    mid-trace); the concept modules that declare them are imported by then."""
    for op in OPS.values():
        compiled(op)


# -------------------------------------------------------------------------------------------
# The entry point of every public function
# -------------------------------------------------------------------------------------------


def _outputs(op: Op, out) -> list:
    if len(op.outputs) == 1:
        return [out]
    if not isinstance(out, (tuple, list)) or len(out) != len(op.outputs):
        raise TypeError(f"Expected `out` to be a tuple of {len(op.outputs)} tensors, got {type(out).__name__}.")
    return list(out)


def _check_out(outs, shapes, like: torch.Tensor, args) -> None:
    """``out=``: tensors of the result's shape, dtype and device, contiguous, and no gradient
    wanted (out= is not differentiable)."""
    for o, shape in zip(outs, shapes):
        if not isinstance(o, torch.Tensor):
            raise TypeError(f"Expected `out` to be a torch.Tensor, got {type(o).__name__}.")
        if o.dtype is not like.dtype or o.device != like.device:
            raise TypeError(
                f"Expected `out` to be {like.dtype} on {like.device} like the inputs, got {o.dtype} on {o.device}."
            )
        if o.shape != shape:
            raise ValueError(f"Expected `out` to have shape {tuple(shape)}, got {tuple(o.shape)}.")
        if not o.is_contiguous():
            raise ValueError(f"Expected `out` to be contiguous, got strides {o.stride()}.")
    if torch.is_grad_enabled() and (any(o.requires_grad for o in outs) or any(a.requires_grad for a in args)):
        raise RuntimeError(
            "out= is not differentiable: call without out= when an input requires grad (or under torch.no_grad())."
        )


def _check_disjoint(op: Op, outs, args, spans, itemsize: int) -> None:
    """An output written by the kernel overlaps no input, except that it may be exactly an input
    of its own kind and layout (each element is read before its result is written, by the same
    thread: ``out=points`` rotates in place)."""
    for o, kind in zip(outs, op.outputs):
        o0 = o.data_ptr()
        o1 = o0 + o.numel() * itemsize
        for (name, k), a, span in zip(op.inputs, args, spans):
            a0 = a.data_ptr()
            if not (o0 < a0 + span * itemsize and a0 < o1) or o0 == o1 or span == 0:
                continue
            if not (k == kind and a0 == o0 and a.shape == o.shape and a.stride() == o.stride()):
                raise ValueError(
                    f"Expected `out` not to overlap `{name}` (only an input of the result's own shape and "
                    "layout, such as `out=points`, may share memory)."
                )


def _direct_into(op: Op, args, out):
    entry = _entry(op, args)
    if isinstance(entry, _plan.Plan):
        args = _prepared(args, entry, op.input_kinds)
        entry = _entry(op, args)
    if isinstance(entry, _plan.Plan):  # cannot happen: the copies are laid out as planned
        raise AssertionError(f"{op.name}: the copies still need copying")
    outs = _outputs(op, out)
    _check_out(outs, entry.plan.out_shapes, args[0], args)
    _check_disjoint(op, outs, args, entry.plan.input_spans, entry.itemsize)
    direct(op, args, outs)
    return out


def run(op: Op, args: Sequence, out=None):
    """Call ``op`` on ``args`` (validated here) by the cheapest route that keeps every feature,
    into ``out`` if given; returns the result (a tuple for several outputs)."""
    plain = _well_formed(op, args)
    if not plain:
        args = validate(op, args)
        plain = all(type(a) is torch.Tensor for a in args) and (args[0].is_cpu or args[0].is_cuda)
    if torch.compiler.is_compiling():
        result = compiled(op).forward(*args)
        return result if out is None else _copy_out(op, out, result, args)
    needs_grad = False
    if torch.is_grad_enabled():
        for a in args:
            if a.requires_grad:
                needs_grad = True
                break
    if needs_grad or not plain or _modes_active():
        if _functorch_active():
            result = compiled(op).traceable.apply(*args)
        elif needs_grad or _forward_ad_active():
            result = compiled(op).function.apply(*args)
        else:  # dispatch or function modes, meta tensors, tensor subclasses
            result = compiled(op).forward(*args)
        return result if out is None else _copy_out(op, out, result, args)
    if out is None:
        outs = direct(op, args)
        return outs[0] if len(outs) == 1 else tuple(outs)
    return _direct_into(op, args, out)


def _copy_out(op: Op, out, result, args):
    """out= where the kernel cannot write it directly (compiling, transforms): the functional
    result copied in, after the same checks."""
    results = [result] if len(op.outputs) == 1 else list(result)
    outs = _outputs(op, out)
    _check_out(outs, [r.shape for r in results], args[0], args)
    for o, r in zip(outs, results):
        o.copy_(r)
    return out


# -------------------------------------------------------------------------------------------
# The front the public functions are bound to (``_public.bind``)
# -------------------------------------------------------------------------------------------


class TorchFront(Front):
    """Arrays are torch tensors, on any device quatbatch runs on."""

    array_type = torch.Tensor
    an_array = "a torch.Tensor"

    run = staticmethod(run)

    @staticmethod
    def scalar(value: float, like: torch.Tensor) -> torch.Tensor:
        dtype = like.dtype if like.dtype.is_floating_point else torch.float64
        return torch.tensor(value, dtype=dtype, device=like.device)

    # --- array operations the templates of reductions need (quatbatch._averaging) ------------

    @staticmethod
    def concat(parts: list, axis: int) -> torch.Tensor:
        return torch.cat(parts, axis)

    @staticmethod
    def nonnegative(name: str, x: torch.Tensor) -> torch.Tensor:
        """``x`` itself, or a ValueError naming ``name`` and quoting its smallest entry if one is
        negative. Where values cannot be read without breaking the trace (``torch.compile``,
        ``torch.func`` transforms, meta tensors) negative entries become NaN instead, so the sets
        they enter come out NaN (SciPy's rule under jit)."""
        if torch.compiler.is_compiling() or _functorch_active() or x.is_meta:
            return torch.where(x < 0, torch.full_like(x, math.nan), x)
        if x.numel() and bool((x < 0).any()):
            raise ValueError(f"Expected `{name}` to be non-negative, got a smallest value of {float(x.min()):g}.")
        return x

    @staticmethod
    def top_eigenvector(a: torch.Tensor) -> torch.Tensor:
        """The unit eigenvector of the largest eigenvalue of each symmetric matrix ``a[..., :, :]``
        (``torch.linalg.eigh``), ``(...)`` + ``(n,)``, with a deterministic sign: the first nonzero
        component positive (for a quaternion, SciPy's canonical form, ``w > 0`` where ``w != 0``).
        NaN where ``a`` has a non-finite entry or is all zeros; those rows are replaced by the
        identity before the solve, so nothing raises.

        Differentiable (backward, forward mode, vmap, compile) where the top eigenvalue is simple:
        eigh runs without gradient and the result is re-attached to ``a`` through first-order
        perturbation theory, ``dv = (lambda I - A)^+ dA v`` with the pseudo-inverse
        ``sum_i v_i v_i^T / (lambda - lambda_i)`` over the other eigenpairs. This differs from
        differentiating eigh itself, whose backward divides by every eigenvalue gap and so gives
        NaN whenever two of the *other* eigenvalues coincide (the mean of identical rotations,
        noise-free alignment), although the top eigenvector's derivative is well defined there.
        Where the top eigenvalue is not simple the answer is not unique and the gradient has no
        meaning (zero where the gap is exactly zero, huge near it). Without a gradient to carry
        (no input requiring one, no forward-mode or torch.func transform) that step is skipped."""
        with torch.no_grad():
            d = a.detach()
            bad = ~torch.isfinite(d).all(-1).all(-1) | (d == 0).all(-1).all(-1)
            eye = torch.eye(d.shape[-1], dtype=d.dtype, device=d.device)
            lam, vec = torch.linalg.eigh(torch.where(bad[..., None, None], eye, d))
            v = vec[..., -1]
            first = v.gather(-1, (v != 0).to(torch.int8).argmax(-1, keepdim=True))
            # + 0.0 turns the -0.0 of a flipped zero into 0.0 (a canonical vector has no negative zero)
            v = torch.where(bad[..., None], math.nan, v * torch.where(first < 0, -1.0, 1.0).to(v.dtype) + 0.0)
        if not (a.requires_grad or _forward_ad_active() or _functorch_active()):
            return v
        with torch.no_grad():
            gap = lam[..., -1:] - lam[..., :-1]
            inverse_gap = torch.where(gap > 0, 1 / gap, torch.zeros_like(gap))
            inverse_gap = torch.where(torch.isfinite(inverse_gap), inverse_gap, torch.zeros_like(gap))
            others = vec[..., :-1]
            pinv = (others * inverse_gap[..., None, :]) @ others.mT
        # value v (the product is zero), derivative dv = pinv dA v; NaN rows stay NaN
        return v + (pinv @ ((a - d) @ torch.where(bad[..., None], 0.0, v)[..., None]))[..., 0]

    @staticmethod
    def reject_rows(name: str, value, flags: Op, expected: str, part: tuple = ()) -> None:
        """A value check (a value, unlike a shape, is known only by reading the data): run the
        declared op ``flags`` (one input, one scalar output per row: nonzero marks a bad row) on
        ``value`` and raise a ValueError naming the first bad row, ``"Expected `{name}` to have
        {expected}, got {value[index][part]} at index {index}."``. Called before the op that
        needs the check, so nothing is written (``out=`` included) when it raises.

        Cost: one read of ``value`` at kernel speed and a sum over one flag per row (the fastest
        reduction here: 0/1 flags sum to 0 exactly when none is set); on CUDA the sum's one
        number comes back to the host, a synchronisation. Skipped where values cannot be read
        eagerly: under ``torch.compile`` (a graph break), ``torch.func`` transforms
        (data-dependent control flow), for tensor subclasses (fake tensors) and meta tensors; the
        ops themselves write NaN into such rows there. ``value`` of the wrong shape or dtype gets
        the same typed error from ``flags``' validation as from the op's own."""
        if torch.compiler.is_compiling() or _functorch_active():  # first: dynamo folds the rest away
            return
        if type(value) is not torch.Tensor or value.device.type == "meta":
            return
        bad = run(flags, (value.detach(),))
        if bad.numel() and bool(bad.sum() > 0):
            index = tuple(int(i) for i in bad.nonzero()[0])
            got = tuple(float(x) for x in value[index][part].reshape(-1).tolist())
            raise ValueError(f"Expected `{name}` to have {expected}, got {got} at index {index}.")


FRONT = TorchFront()
