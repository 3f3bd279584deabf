"""Arithmetic per rotated vector and per composition, counted from the library's own formulas.

Nothing here re-types a formula. Each count comes from running the Python body of a ``@wp.func``
in ``quatbatch.kernels`` (``rotation.rotate_rodrigues``, ``quaternion.hamilton_product``, ...) on
counting symbols: the function's ``wp`` is swapped for a small stand-in whose ``vector``,
``matrix``, ``dot``, ``cross``, ``@`` ... build an expression graph, and the ``@wp.func``\\ s it
calls are swapped the same way. The stand-in follows Warp's native definitions (``dot`` is
``a0 b0 + a1 b1 + a2 b2``; ``cross`` 6 multiplies and 3 subtractions; ``vec / s`` one division
per component; matrix products the naive sum of products).

The graph is counted the way the compiled code executes it (Warp compiles CPU kernels without
fast-math, so no algebra is changed):

* common subexpressions are shared (an identical product is computed once; a*b is b*a), and
  results that are never used are dropped, as any optimising compiler does;
* ``compiled`` keeps multiplications by the constant 0 of the sandwich's pure quaternion
  ``(0, v)``: IEEE arithmetic forbids folding ``0 * x`` (x may be inf or NaN), so they run;
* ``zeros_folded`` folds them (what a hand-specialised sandwich would do);
* ``per_point_shared`` counts only the operations that depend on the point: the work left per
  point when one quaternion is shared by all points and its own part is computed once.

Multiply-adds: with ``fuse_fp`` (Warp's default) the compiler may fuse a multiply and a
dependent add into one FMA; the counts here are the separate multiplies and adds before fusion.

``tests/test_benchmarks.py`` checks the counter against a few counts made by hand.
"""

from __future__ import annotations

import itertools
import types
from collections.abc import Callable
from dataclasses import asdict, dataclass

from quatbatch.kernels import quaternion, rotation

from . import warp_kernels

# ------------------------------------------------------------------------------------------
# The expression graph
# ------------------------------------------------------------------------------------------

_COMMUTATIVE = {"mul", "add"}
#: graph ops tallied under another name: subtraction is an add; sine and cosine are trig
_TALLY = {"sub": "add", "sin": "trig", "cos": "trig", "abs": "neg", "floor": "neg", "max": "cmp"}


class _Graph:
    """Hash-consed nodes: identical (op, operands) give the same node (common subexpressions)."""

    def __init__(self, fold_zeros: bool):
        self.fold_zeros = fold_zeros
        self.nodes: list[tuple[str, tuple[int, ...], object]] = []  # (op, args, const value)
        self.deps: list[int] = []  # bit mask of the argument leaves each node depends on
        self.index: dict[tuple, int] = {}

    def _node(self, op, args=(), value=None, dep=0) -> int:
        key = (op, args, value)
        found = self.index.get(key)
        if found is not None:
            return found
        self.nodes.append((op, args, value))
        for a in args:
            dep |= self.deps[a]
        self.deps.append(dep)
        self.index[key] = len(self.nodes) - 1
        return len(self.nodes) - 1

    def const(self, value: float) -> int:
        return self._node("const", (), float(value))

    def leaf(self, arg_index: int, component: int) -> int:
        return self._node("leaf", (), (arg_index, component), dep=1 << arg_index)

    def is_zero(self, i: int) -> bool:
        op, _, value = self.nodes[i]
        return op == "const" and value == 0.0

    def apply(self, op: str, *args: int) -> int:
        if self.fold_zeros:
            if op == "mul" and any(self.is_zero(a) for a in args):
                return self.const(0.0)
            if op == "add" and self.is_zero(args[0]):
                return args[1]
            if op in ("add", "sub") and self.is_zero(args[1]):
                return args[0]
            if op == "sub" and self.is_zero(args[0]):
                return self.apply("neg", args[1])
            if op == "div" and self.is_zero(args[0]):
                return args[0]
        if op in _COMMUTATIVE:
            args = tuple(sorted(args))
        return self._node(op, tuple(args))


_GRAPH: list[_Graph] = []  # the graph being built (a stack: counts never nest, but be safe)


def _graph() -> _Graph:
    return _GRAPH[-1]


class Scalar:
    """A scalar expression; ``Scalar(2.0)`` (what ``type(w)(2.0)`` builds) is a constant."""

    __slots__ = ("id",)
    __hash__ = object.__hash__

    def __init__(self, value: float = 0.0, *, node: int | None = None):
        self.id = _graph().const(value) if node is None else node

    @staticmethod
    def _of(x) -> Scalar | None:
        if isinstance(x, Scalar):
            return x
        if isinstance(x, (int, float)):
            return Scalar(float(x))
        return None

    def _bin(self, op, other, reverse=False):
        o = Scalar._of(other)
        if o is None:
            return NotImplemented
        a, b = (o, self) if reverse else (self, o)
        return Scalar(node=_graph().apply(op, a.id, b.id))

    def __neg__(self):
        return Scalar(node=_graph().apply("neg", self.id))

    def _cmp(self, o, result: bool) -> bool:
        """Comparisons are counted, and take the branch of a regular input: nonzero norms, nonzero
        angles (the generic path through every formula)."""
        _graph().apply("cmp", self.id, Scalar._of(o).id)
        return result


for _py, _op in (("add", "add"), ("sub", "sub"), ("mul", "mul"), ("truediv", "div")):
    setattr(Scalar, f"__{_py}__", lambda s, o, op=_op: s._bin(op, o))
    setattr(Scalar, f"__r{_py}__", lambda s, o, op=_op: s._bin(op, o, True))
for _py, _result in (("gt", True), ("ge", True), ("lt", False), ("le", False), ("eq", False), ("ne", True)):
    setattr(Scalar, f"__{_py}__", lambda s, o, r=_result: s._cmp(o, r))


def _unary(op: str, x: Scalar) -> Scalar:
    return Scalar(node=_graph().apply(op, x.id))


class Vec:
    """A vector of scalar expressions (Warp's ``wp.vector``)."""

    __slots__ = ("c",)

    def __init__(self, comps):
        self.c = tuple(comps)

    def __len__(self):
        return len(self.c)

    def __getitem__(self, i):
        return self.c[i]

    def __add__(self, o):
        return Vec(a + b for a, b in zip(self.c, o.c))

    def __sub__(self, o):
        return Vec(a - b for a, b in zip(self.c, o.c))

    def __neg__(self):
        return Vec(-a for a in self.c)

    def __mul__(self, s):
        return NotImplemented if isinstance(s, (Vec, Mat)) else Vec(a * s for a in self.c)

    def __rmul__(self, s):
        return Vec(s * a for a in self.c)

    def __truediv__(self, s):
        return Vec(a / s for a in self.c)  # Warp's vec / scalar: one division per component


class Mat:
    """A 3x3 matrix of scalar expressions, row-major (Warp's ``wp.matrix(..., shape=(3, 3))``)."""

    __slots__ = ("r",)

    def __init__(self, rows):
        self.r = tuple(tuple(row) for row in rows)

    def __getitem__(self, rc):
        i, j = rc
        return self.r[i][j]

    def __matmul__(self, o):
        if isinstance(o, Vec):  # Warp's mat-vec: each row's dot with v
            return Vec(_dot(row, o.c) for row in self.r)
        cols = list(zip(*o.r))
        return Mat([[_dot(row, col) for col in cols] for row in self.r])


def _dot(a, b):
    total = a[0] * b[0]
    for x, y in zip(a[1:], b[1:]):
        total = total + x * y
    return total


class _WarpStandIn(types.SimpleNamespace):
    """The part of ``warp`` the formulas use, on counting symbols."""


def _vector(*comps, length=None, dtype=None):
    return Vec(comps)


def _matrix(*comps, shape=(3, 3), dtype=None):
    rows, cols = shape
    return Mat([comps[i * cols : (i + 1) * cols] for i in range(rows)])


def _cross(a, b):
    return Vec([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _normalize(v):  # Warp's builtin: v / length(v), with a guard against a zero length
    length = _unary("sqrt", _dot(v.c, v.c))
    _ = length > Scalar(0.0)
    return v / length


def _abs(x):
    return Vec(_unary("abs", c) for c in x.c) if isinstance(x, Vec) else _unary("abs", x)


def _max(x):  # Warp's max over a vector's components: one comparison per step
    m = x.c[0]
    for c in x.c[1:]:
        m = Scalar(node=_graph().apply("max", m.id, c.id))
    return m


def _where(cond, a, b):
    """A select: both sides are computed (branch-free code evaluates both), so both stay live;
    the select itself is no arithmetic, and the comparison is counted where it is made."""
    if isinstance(a, Vec):
        return Vec(_where(cond, x, y) for x, y in zip(a.c, b.c))
    a, b = Scalar._of(a), Scalar._of(b)
    return Scalar(node=_graph()._node("select", (a.id, b.id)))


_WP = _WarpStandIn(
    abs=_abs,
    max=_max,
    where=_where,
    vector=_vector,
    matrix=_matrix,
    dot=lambda a, b: _dot(a.c, b.c),
    cross=_cross,
    sqrt=lambda x: _unary("sqrt", x),
    cos=lambda x: _unary("cos", x),
    sin=lambda x: _unary("sin", x),
    floor=lambda x: _unary("floor", x),
    nan=float("nan"),
    normalize=_normalize,
    transpose=lambda m: Mat(zip(*m.r)),
    outer=lambda a, b: Mat([[x * y for y in b.c] for x in a.c]),
    static=lambda x: x,
)

# ------------------------------------------------------------------------------------------
# Rebinding @wp.func bodies onto the stand-in
# ------------------------------------------------------------------------------------------

_WARP_FUNCTION = type(quaternion.hamilton_product)  # warp's Function class, without its private path
_rebound_globals: dict[int, dict] = {}


def _patched_globals(src: dict) -> dict:
    """A copy of a kernels module's globals with ``wp`` and every user ``@wp.func`` rebound."""
    key = id(src)
    dst = _rebound_globals.get(key)
    if dst is not None:
        return dst
    dst = dict(src)
    _rebound_globals[key] = dst  # registered first: functions of one module call each other
    dst["wp"] = _WP
    for name, value in src.items():
        if isinstance(value, _WARP_FUNCTION) and getattr(value, "func", None) is not None:
            dst[name] = _rebind(value)
    return dst


def _rebind(fn) -> Callable:
    """The Python body of ``@wp.func`` ``fn``, evaluated on counting symbols."""
    py = fn.func if isinstance(fn, _WARP_FUNCTION) else fn
    return types.FunctionType(
        py.__code__, _patched_globals(py.__globals__), py.__name__, py.__defaults__, py.__closure__
    )


# ------------------------------------------------------------------------------------------
# Counting
# ------------------------------------------------------------------------------------------

#: argument kinds: how many scalars, and how they are shaped
_KIND_SIZE = {"scalar": 1, "vec3": 3, "quat": 4, "mat33": 9}


@dataclass(frozen=True)
class OpCount:
    """Operations of one evaluation: multiplies, adds (and subtractions), divisions, negations,
    square roots, sines/cosines, comparisons."""

    mul: int = 0
    add: int = 0
    div: int = 0
    neg: int = 0
    sqrt: int = 0
    trig: int = 0
    cmp: int = 0

    @property
    def flops(self) -> int:
        """Multiplies + adds + divisions (negations are sign flips the compiler folds into
        subtractions; square roots and trig functions are listed apart)."""
        return self.mul + self.add + self.div

    def to_dict(self) -> dict:
        return {**asdict(self), "flops": self.flops}


def _make_arg(g: _Graph, index: int, kind: str):
    leaves = [Scalar(node=g.leaf(index, c)) for c in range(_KIND_SIZE[kind])]
    if kind == "scalar":
        return leaves[0]
    if kind == "mat33":
        return Mat([leaves[0:3], leaves[3:6], leaves[6:9]])
    return Vec(leaves)


def _outputs(result) -> list[Scalar]:
    if isinstance(result, Scalar):
        return [result]
    if isinstance(result, Vec):
        return list(result.c)
    if isinstance(result, Mat):
        return list(itertools.chain.from_iterable(result.r))
    if isinstance(result, tuple):
        return [s for r in result for s in _outputs(r)]
    raise TypeError(f"cannot count a result of type {type(result).__name__}")


def count(fn, kinds: tuple[str, ...], *, fold_zeros: bool = False, depends_on: int | None = None) -> OpCount:
    """Operations ``fn`` executes on arguments of the given kinds.

    Args:
        fn: a ``@wp.func`` from ``quatbatch.kernels`` (or ``benchmarks.warp_kernels``), or a plain
            Python function written against the counting symbols.
        kinds: one of ``"scalar"``, ``"vec3"``, ``"quat"``, ``"mat33"`` per argument.
        fold_zeros: fold operations on the constant 0 (not what IEEE-compiled code does).
        depends_on: count only the operations that depend on this argument (by index); None
            counts all.

    Returns:
        The counts of the operations reachable from the result (dead code is not counted;
        comparisons are counted where they are evaluated).
    """
    g = _Graph(fold_zeros)
    _GRAPH.append(g)
    try:
        args = [_make_arg(g, i, k) for i, k in enumerate(kinds)]
        outs = _outputs((_rebind(fn) if isinstance(fn, _WARP_FUNCTION) else fn)(*args))
    finally:
        _GRAPH.pop()
    live = set()
    # comparisons steer selects and control flow: live, and so is what they compare
    stack = [s.id for s in outs] + [i for i, (op, _, _) in enumerate(g.nodes) if op == "cmp"]
    while stack:
        i = stack.pop()
        if i in live:
            continue
        live.add(i)
        stack.extend(g.nodes[i][1])
    totals = dict.fromkeys(("mul", "add", "div", "neg", "sqrt", "trig", "cmp"), 0)
    for i in live:
        op = g.nodes[i][0]
        if op in ("const", "leaf", "select"):
            continue
        if depends_on is not None and not (g.deps[i] >> depends_on) & 1:
            continue
        totals[_TALLY.get(op, op)] += 1
    return OpCount(**totals)


def _matrix_product(a, b):
    """R1 R2 with Warp's ``@`` (the library composes matrices with the builtin, not a @wp.func)."""
    return a @ b


#: (name: the case it belongs to or a short key, label, the @wp.func counted, argument kinds,
#: index of the point argument for the shared-quaternion column or None)
ROTATION_FORMULAS = (
    ("rotate/sandwich", "sandwich q (0, v) q^-1", rotation.rotate_sandwich, ("quat", "vec3"), 1),
    ("rotate/sandwich+unit", "sandwich, q^-1 = q*", rotation.rotate_sandwich_unit, ("quat", "vec3"), 1),
    ("rotate/rodrigues", "vector form / |q|^2", rotation.rotate_rodrigues, ("quat", "vec3"), 1),
    ("rotate/rodrigues+unit", "vector form, |q| = 1", rotation.rotate_rodrigues_unit, ("quat", "vec3"), 1),
    ("rotate/matrix", "R(q/|q|) v", rotation.rotate_matrix, ("quat", "vec3"), 1),
    ("rotate/matrix+unit", "R(q) v, 1 - 2y^2 - 2z^2 form", rotation.rotate_matrix_unit, ("quat", "vec3"), 1),
    ("apply_matrix", "R v, R given", rotation.matrix_vector, ("mat33", "vec3"), 1),
    (
        "rotate_axis_angle",
        "cos t v + sin t (n x v) + ...",
        rotation.rotate_axis_angle,
        ("vec3", "scalar", "vec3"),
        None,
    ),
)
#: building the operator once (the matrix form's setup)
SETUP_FORMULAS = (
    ("to_matrix", "q -> R(q/|q|)", rotation.quat_to_matrix, ("quat",), None),
    ("to_matrix+unit", "q -> R(q), |q| = 1", rotation.quat_to_matrix_unit, ("quat",), None),
)
#: composing two rotations (the library composes matrices with Warp's ``@``), restoring a drifted one
COMPOSITION_FORMULAS = (
    ("compose/quaternion", "quaternion product p q", quaternion.hamilton_product, ("quat", "quat"), None),
    ("compose/matrix", "3x3 matrix product R1 R2", lambda a, b: a @ b, ("mat33", "mat33"), None),
    ("renormalize/quaternion", "q / |q|", quaternion.normalize, ("quat",), None),
    ("renormalize/matrix", "Gram-Schmidt on the rows", warp_kernels.orthonormalize, ("mat33",), None),
)


def table(formulas=ROTATION_FORMULAS + SETUP_FORMULAS + COMPOSITION_FORMULAS) -> list[dict]:
    """The counts of every formula, as JSON-ready rows."""
    return [
        {
            "name": name,
            "label": label,
            "function": getattr(getattr(fn, "func", fn), "__qualname__", str(fn)),
            "compiled": count(fn, kinds).to_dict(),
            "zeros_folded": count(fn, kinds, fold_zeros=True).to_dict(),
            "per_point_shared": None if point is None else count(fn, kinds, depends_on=point).to_dict(),
        }
        for name, label, fn, kinds, point in formulas
    ]
