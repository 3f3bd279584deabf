"""Autograd and torch.func for the custom ops: reverse mode, forward mode, vmap, and a clear
error for second derivatives.

Why an ``autograd.Function`` around each custom op: ``register_autograd`` alone makes plain
``.backward()`` and ``torch.compile`` work, but ``torch.func.grad``/``jacrev`` then refuse the op
(pytorch #179652) and ``jacfwd``/``jvp`` silently return zero tangents (no forward-mode rule).
The Function below calls the same forward and backward custom ops, and adds:

* ``jvp`` (forward mode): exact, from the reverse-mode kernels. Each op is elementwise over the
  batch with at most 9 output components per element, so the per-element Jacobian row of output
  component c is one backward launch with the one-hot cotangent e_c, evaluated on inputs
  expanded (not copied) to the batch shape so that nothing is summed over broadcast dimensions;
  then tangent_out[c] = sum over inputs of <row_c, tangent_in>.
* vmap: ``register_vmap`` rules on the custom ops fold the vmapped dimension into the leading
  batch dimensions (every op broadcasts over them), and ``generate_vmap_rule`` lets functorch
  vmap the Function through those rules.
* Second derivatives raise, when something differentiates through a first derivative, a
  ``RuntimeError`` naming the op: its backward is a Warp kernel with no derivative of its own.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from quatbatch.kernels.rotate_kernels import FORMS
from quatbatch.kernels.types import KIND_SHAPE, KIND_SIZE, VEC3

from . import _ops
from ._runtime import eager_fast_path


@dataclass(frozen=True)
class Differentiable:
    """How to differentiate one custom op.

    ``forward(*tensors, *consts)`` is the forward custom op. ``vjp(tensors, grads, consts, needs)``
    returns one gradient per input tensor, summed to that input's shape (None where not needed).
    """

    name: str
    forward: Callable
    vjp: Callable
    in_kinds: Callable  # consts -> kinds of the input tensors
    out_kinds: tuple[str, ...]


def _batch(t: torch.Tensor, kind: str) -> torch.Size:
    return t.shape[: t.dim() - len(KIND_SHAPE[kind])]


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


def _second_derivative_guard(name: str, grads, sources):
    """``grads`` made to raise, naming the op, if anything differentiates through them (they were
    computed from detached ``sources``). Only built when autograd records the backward
    (create_graph=True, or inside torch.func transforms)."""
    live = [g for g in grads if g is not None]
    if not live or not torch.is_grad_enabled() or torch.compiler.is_compiling():
        return grads
    sources = [t for t in sources if t is not None]
    guarded = iter(_FirstDerivativeOnly.apply(name, len(live), *live, *sources))
    return tuple(next(guarded) if g is not None else None for g in grads)


def _jvp(spec: Differentiable, ctx, tangents, consts):
    """Exact forward-mode tangents from one backward launch per output component."""
    ins = ctx.quatbatch_inputs
    kinds = spec.in_kinds(consts)
    batch = _ops.broadcast_batch(*(_batch(t, k) for t, k in zip(ins, kinds)))
    expanded = [t.expand(tuple(batch) + KIND_SHAPE[k]) for t, k in zip(ins, kinds)]
    needs = tuple(tan is not None for tan in tangents)
    tans = [None if tan is None else tan.expand(tuple(batch) + KIND_SHAPE[k]) for tan, k in zip(tangents, kinds)]
    out_tangents = []
    for j, kind in enumerate(spec.out_kinds):
        shape, size = KIND_SHAPE[kind], KIND_SIZE[kind]
        components = []
        for c in range(size):
            grads = []
            for jj, kk in enumerate(spec.out_kinds):
                onehot = ins[0].new_zeros(KIND_SIZE[kk])
                if jj == j:
                    onehot[c] = 1
                grads.append(onehot.reshape(KIND_SHAPE[kk]).expand(tuple(batch) + KIND_SHAPE[kk]))
            rows = spec.vjp(expanded, grads, consts, needs)
            total = ins[0].new_zeros(batch)
            for row, tan in zip(rows, tans):
                if tan is not None:
                    total = total + (row * tan).reshape(tuple(batch) + (-1,)).sum(-1)
            components.append(total)
        out_tangents.append(torch.stack(components, -1).reshape(tuple(batch) + shape))
    return out_tangents[0] if len(out_tangents) == 1 else tuple(out_tangents)


def _make_function(spec: Differentiable, n_tensors: int):
    class Function(torch.autograd.Function):
        generate_vmap_rule = True

        @staticmethod
        def forward(*args):
            return spec.forward(*args)

        @staticmethod
        def setup_context(ctx, inputs, output):
            tensors, consts = inputs[:n_tensors], inputs[n_tensors:]
            ctx.save_for_backward(*tensors)
            ctx.save_for_forward(*tensors)
            ctx.quatbatch_consts = consts

        @staticmethod
        def backward(ctx, *grads):
            # Detached: the backward kernels are not themselves differentiable (see the guard),
            # and attached inputs would send the backward op through the custom op's own
            # autograd wrapper, which functorch transforms refuse.
            sources = (*ctx.saved_tensors, *grads)
            ins = [t.detach() for t in ctx.saved_tensors]
            grads = [g.detach() if g is not None else None for g in grads]
            consts = ctx.quatbatch_consts
            kinds = spec.in_kinds(consts)
            batch = _ops.broadcast_batch(*(_batch(t, k) for t, k in zip(ins, kinds)))
            grads = [
                g if g is not None else ins[0].new_zeros(tuple(batch) + KIND_SHAPE[k])
                for g, k in zip(grads, spec.out_kinds)
            ]
            needs = tuple(ctx.needs_input_grad[:n_tensors])
            result = spec.vjp(ins, grads, consts, needs)
            result = tuple(r if need else None for r, need in zip(result, needs))
            return _second_derivative_guard(spec.name, result, sources) + (None,) * len(consts)

        @staticmethod
        def jvp(ctx, *tangents):
            ctx.quatbatch_inputs = [t.detach() for t in ctx.saved_tensors]
            return _jvp(spec, ctx, tangents[:n_tensors], ctx.quatbatch_consts)

    Function.__name__ = Function.__qualname__ = f"{spec.name}_function"
    return Function


# -------------------------------------------------------------------------------------------
# The specs
# -------------------------------------------------------------------------------------------


def _elementwise_spec(name: str) -> Differentiable:
    op_spec = _ops.SPECS[name]
    forward_op = _ops.OPS[name]
    backward_op = _ops.BACKWARD_OPS[name]
    n_in = len(op_spec.in_kinds)

    def vjp(ins, grads, consts, needs):
        result = backward_op(*ins, *grads)
        return (result,) if n_in == 1 else tuple(result)

    return Differentiable(name, forward_op, vjp, lambda consts: op_spec.in_kinds, op_spec.out_kinds)


def _rotate_vjp(ins, grads, consts, needs):
    op, points = ins
    form, inverse = consts
    grad_op, grad_points = _ops.rotate_points_backward(op, points, grads[0], form, inverse, needs[0], needs[1])
    return (grad_op if needs[0] else None), (grad_points if needs[1] else None)


ROTATE = Differentiable(
    "rotate", _ops.rotate_points, _rotate_vjp, lambda consts: (FORMS[consts[0]].operator, VEC3), (VEC3,)
)
FUNCTIONS = {name: _make_function(_elementwise_spec(name), len(_ops.SPECS[name].in_kinds)) for name in _ops.SPECS}
FUNCTIONS["rotate"] = _make_function(ROTATE, 2)


def call(name: str, *tensors: torch.Tensor, consts: tuple = ()):
    """Run op ``name`` on validated inputs, by the cheapest route that keeps every feature:

    * a plain eager call that needs no gradient: the implementation itself;
    * under ``torch.compile``: the custom op, whose ``register_autograd`` Dynamo traces (Dynamo
      refuses autograd.Functions that define ``jvp``);
    * otherwise the autograd.Function: reverse and forward mode, vmap, the second-derivative guard.
    """
    if torch.compiler.is_compiling():
        return (_ops.rotate_points if name == "rotate" else _ops.OPS[name])(*tensors, *consts)
    if eager_fast_path(*tensors):
        if name == "rotate":
            return _ops.rotate_forward(*tensors, *consts)
        outs = _ops._launch_elementwise(_ops.SPECS[name], tensors)
        return outs[0] if len(outs) == 1 else tuple(outs)
    return FUNCTIONS[name].apply(*tensors, *consts)
