"""Arithmetic per rotated vector and per composition, counted from the library's own formulas.

Nothing re-types a formula: the Python body of each ``@wp.func`` runs with ``wp`` (and every ``@wp.func``
it calls) swapped for a stand-in that builds an expression graph after Warp's native definitions (``dot``
a0 b0 + a1 b1 + a2 b2, ``cross`` 6 mul 3 sub, ``vec / s`` one division per component). The graph is
counted as the compiled code runs it (Warp builds CPU kernels without fast-math): common subexpressions
once, dead results dropped, both sides of a select and every comparison kept. ``zeros_folded`` folds the
multiplications by the 0 of ``(0, v)`` that IEEE keeps; ``per_point_shared`` counts only what depends on
the point. Multiplies and adds are counted before FMA fusion; the tests check a few counts made by hand.
"""

from __future__ import annotations

import functools
import math
import types
from collections import Counter, namedtuple

import numpy as np

from quatbatch._pose import TRANSFORM
from quatbatch.kernels import pose, quaternion, rotation

from . import warp_kernels

#: graph ops tallied under another name: subtraction is an add; sine and cosine are trig
_TALLY = {"sub": "add", "sin": "trig", "cos": "trig", "abs": "neg", "floor": "neg", "max": "cmp"}


class _Graph:
    """Hash-consed nodes (op, operands, constant): identical ones are one node (a*b is b*a)."""

    def __init__(self, fold_zeros: bool):
        self.fold_zeros, self.nodes, self.deps, self.index = fold_zeros, [], [], {}

    def node(self, op, args=(), value=None, dep=0) -> int:
        key = (op, args, value)
        if key not in self.index:
            for a in args:
                dep |= self.deps[a]  # bit mask of the arguments each node depends on
            self.index[key] = len(self.nodes)
            self.nodes.append(key)
            self.deps.append(dep)
        return self.index[key]

    def apply(self, op: str, *args: int) -> int:
        if self.fold_zeros:
            zero = self.node("const", (), 0.0)  # the one node of 0 (and -0)
            if op == "mul" and zero in args:
                return zero
            if op == "add" and args[0] == zero:
                return args[1]
            if (op in ("add", "sub") and args[1] == zero) or (op == "div" and args[0] == zero):
                return args[0]
            if op == "sub" and args[0] == zero:
                return self.apply("neg", args[1])
        return self.node(op, tuple(sorted(args)) if op in ("mul", "add") else tuple(args))


_GRAPH: list[_Graph] = []  # the graph being built


def _op(op: str, *xs) -> Scalar:
    """The node ``op`` of scalars ``xs`` (a number among them is a constant)."""
    return Scalar(node=_GRAPH[-1].apply(op, *(x.id if isinstance(x, Scalar) else Scalar(x).id for x in xs)))


class Scalar:
    """A scalar expression; ``Scalar(2.0)`` (what ``type(w)(2.0)`` builds) is a constant. Warp's vectors
    and matrices are numpy arrays of them (``dtype=object``): arithmetic per component (vec / s is one
    division each), ``@`` and ``dot`` the naive sums, a0 b0 + a1 b1 + ..."""

    __slots__ = ("id",)

    def __init__(self, value: float = 0.0, *, node: int | None = None):
        self.id = _GRAPH[-1].node("const", (), float(value)) if node is None else node

    def _bin(self, op, other, reverse=False):
        if isinstance(other, np.ndarray):
            return NotImplemented  # numpy applies it per component
        return _op(op, other, self) if reverse else _op(op, self, other)

    def _cmp(self, o, result: bool) -> bool:
        """Counted; takes the branch of a regular input (nonzero norms and angles: the generic path)."""
        _op("cmp", self, o)
        return result


for _py in ("neg", "abs"):  # numpy's abs of an array calls __abs__ per component
    setattr(Scalar, f"__{_py}__", lambda s, op=_py: _op(op, s))
for _py, _op_name in (("add", "add"), ("sub", "sub"), ("mul", "mul"), ("truediv", "div")):
    setattr(Scalar, f"__{_py}__", lambda s, o, op=_op_name: s._bin(op, o))
    setattr(Scalar, f"__r{_py}__", lambda s, o, op=_op_name: s._bin(op, o, True))
for _py, _result in (("gt", True), ("ge", True), ("lt", False), ("le", False), ("eq", False), ("ne", True)):
    setattr(Scalar, f"__{_py}__", lambda s, o, r=_result: s._cmp(o, r))


def _normalize(v):  # Warp's builtin: v / length(v), with a guard against a zero length
    length = _op("sqrt", np.dot(v, v))
    _ = length > 0.0
    return v / length


#: the part of ``warp`` the formulas use, on counting symbols
_WP = types.SimpleNamespace(
    vector=lambda *c, length=None, dtype=None: np.array(c, dtype=object),
    matrix=lambda *c, shape=(3, 3), dtype=None: np.array(c, dtype=object).reshape(shape),
    **{f: getattr(np, f) for f in ("dot", "cross", "transpose", "outer")},
    **{f: lambda x, f=f: _op(f, x) for f in ("sqrt", "cos", "sin", "floor")},
    abs=abs,
    max=lambda x: functools.reduce(lambda m, c: _op("max", m, c), x),  # over a vector: one comparison a step
    # a select (per component) keeps both sides live and is no arithmetic; its comparison is counted where made
    where=np.frompyfunc(lambda cond, a, b: _op("select", a, b), 3, 1),
    normalize=_normalize,
    nan=float("nan"),
    static=lambda x: x,
    float32=Scalar,  # a constant written wp.float32(c) (a func overloaded per scalar type; the counter
    float64=Scalar,  # runs the first overload Warp registered, the float64 one of kernels/elementary.py)
)
_WARP_FUNCTION = type(quaternion.hamilton_product)  # warp's Function class, without its private path
_rebound_globals: dict[int, dict] = {}


def _rebind(fn):
    """The Python body of ``@wp.func`` ``fn``, on a copy of its module's globals with ``wp`` and every
    ``@wp.func`` rebound (registered before filling: functions of one module call each other)."""
    py = fn.func
    if (glob := _rebound_globals.get(id(py.__globals__))) is None:
        glob = _rebound_globals[id(py.__globals__)] = dict(py.__globals__, wp=_WP)
        for name, value in py.__globals__.items():
            if isinstance(value, _WARP_FUNCTION) and getattr(value, "func", None) is not None:
                glob[name] = _rebind(value)
    # a func a factory built (``pose.point_transform``) reaches the funcs it composes through its closure
    cells = [c.cell_contents for c in py.__closure__ or ()]
    cells = [types.CellType(_rebind(c) if isinstance(c, _WARP_FUNCTION) else c) for c in cells]
    return types.FunctionType(py.__code__, glob, py.__name__, py.__defaults__, tuple(cells) or None)


class OpCount(namedtuple("OpCount", "mul add div neg sqrt trig cmp")):
    """Multiplies, adds (and subtractions), divisions, negations, square roots, sines/cosines, comparisons;
    a row's ``flops`` is mul + add + div (negations fold into subtractions; roots and trig are listed apart)."""

    def row(self) -> dict:
        return self._asdict() | {"flops": self.mul + self.add + self.div}


_SHAPE = {"scalar": (), "vec3": (3,), "quat": (4,), "vec8": (8,), "mat33": (3, 3), "mat44": (4, 4)}


def count(fn, kinds: tuple[str, ...], *, fold_zeros: bool = False, depends_on: int | None = None) -> OpCount:
    """Operations ``fn`` (a ``@wp.func``, or a function of counting symbols) executes on arguments of
    ``kinds`` (keys of ``_SHAPE``): those reachable from its result and its comparisons; with
    ``depends_on``, only those depending on that argument."""
    g = _Graph(fold_zeros)
    _GRAPH.append(g)
    try:
        args = []
        for i, kind in enumerate(kinds):
            leaves = [Scalar(node=g.node("leaf", (), (i, c), dep=1 << i)) for c in range(math.prod(_SHAPE[kind]))]
            args.append(np.array(leaves, dtype=object).reshape(_SHAPE[kind])[()])  # [()]: a scalar's one leaf
        result = (_rebind(fn) if isinstance(fn, _WARP_FUNCTION) else fn)(*args)
    finally:
        _GRAPH.pop()
    live = {s.id for r in (result if isinstance(result, tuple) else (result,)) for s in np.ravel(r)}
    live |= {i for i, (op, _, _) in enumerate(g.nodes) if op == "cmp"}
    for i in reversed(range(len(g.nodes))):  # a node's operands come before it
        if i in live:
            live.update(g.nodes[i][1])
    ops = [g.nodes[i][0] for i in live if depends_on is None or (g.deps[i] >> depends_on) & 1]
    tally = Counter(_TALLY.get(op, op) for op in ops if op not in ("const", "leaf", "select"))
    return OpCount(*(tally[f] for f in OpCount._fields))


QV, QVT, AXIS_ANGLE = ("quat", "vec3"), ("quat", "vec3", "vec3"), ("vec3", "scalar", "vec3")  # argument kinds
#: (name: its case or a short key, label, the @wp.func counted, argument kinds, the point argument or None)
FORMULAS = (
    ("rotate/sandwich", "sandwich q (0, v) q^-1", rotation.rotate_sandwich, QV, 1),
    ("rotate/sandwich+unit", "sandwich, q^-1 = q*", rotation.rotate_sandwich_unit, QV, 1),
    ("rotate/rodrigues", "vector form / |q|^2", rotation.rotate_rodrigues, QV, 1),
    ("rotate/rodrigues+unit", "vector form, |q| = 1", rotation.rotate_rodrigues_unit, QV, 1),
    ("rotate/matrix", "R(q/|q|) v", rotation.rotate_matrix, QV, 1),
    ("rotate/matrix+unit", "R(q) v, 1 - 2y^2 - 2z^2 form", rotation.rotate_matrix_unit, QV, 1),
    ("apply_matrix", "R v, R given", rotation.matrix_vector, ("mat33", "vec3"), 1),
    ("rotate_axis_angle", "cos t v + sin t (n x v) + ...", rotation.rotate_axis_angle, AXIS_ANGLE, None),
    # building the operator once (the matrix form's setup)
    ("to_matrix", "q -> R(q/|q|)", rotation.quat_to_matrix, ("quat",), None),
    ("to_matrix+unit", "q -> R(q), |q| = 1", rotation.quat_to_matrix_unit, ("quat",), None),
    # composing two rotations (the library composes matrices with Warp's ``@``), restoring a drifted one
    ("compose/quaternion", "quaternion product p q", quaternion.hamilton_product, ("quat", "quat"), None),
    ("compose/matrix", "3x3 matrix product R1 R2", lambda a, b: a @ b, ("mat33", "mat33"), None),
    ("renormalize/quaternion", "q / |q|", quaternion.normalize, ("quat",), None),
    ("renormalize/matrix", "Gram-Schmidt on the rows", warp_kernels.orthonormalize, ("mat33",), None),
    # rigid transforms per point: each form's declared ``transform`` op (R(q) v + t) and the dual quaternion's
    # map, from their own funcs; M [v; 1] with M given is ``pose.apply_homogeneous``'s formula without its
    # check of the last row (a branch the counter cannot follow)
    ("poses/transform-sandwich", "R(q) v + t, sandwich form", TRANSFORM["sandwich", False, False].forward, QVT, 2),
    ("poses/transform-rodrigues", "R(q) v + t, rodrigues form", TRANSFORM["rodrigues", False, False].forward, QVT, 2),
    ("poses/transform-matrix", "R(q) v + t, matrix form", TRANSFORM["matrix", False, False].forward, QVT, 2),
    ("poses/apply_homogeneous", "M [v; 1], M given", lambda m, v: (m @ np.append(v, 1.0))[:3], ("mat44", "vec3"), 1),
    ("poses/dual_quaternion_transform", "R(r) v + 2 vec(d r^-1)", pose.dual_quaternion_transform, ("vec8", "vec3"), 1),
)


def table() -> list[dict]:
    """The counts of every formula, as JSON-ready rows."""
    return [
        {"name": name, "label": label, "function": getattr(getattr(fn, "func", fn), "__qualname__", str(fn))}
        | {"compiled": count(fn, kinds).row(), "zeros_folded": count(fn, kinds, fold_zeros=True).row()}
        | {"per_point_shared": None if point is None else count(fn, kinds, depends_on=point).row()}
        for name, label, fn, kinds, point in FORMULAS
    ]
