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

import types
from collections import namedtuple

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

    def zero(self, i: int) -> bool:
        return self.nodes[i][0] == "const" and self.nodes[i][2] == 0.0

    def apply(self, op: str, *args: int) -> int:
        if self.fold_zeros:
            if op == "mul" and any(self.zero(a) for a in args):
                return self.node("const", (), 0.0)
            if op == "add" and self.zero(args[0]):
                return args[1]
            if (op in ("add", "sub") and self.zero(args[1])) or (op == "div" and self.zero(args[0])):
                return args[0]
            if op == "sub" and self.zero(args[0]):
                return self.apply("neg", args[1])
        return self.node(op, tuple(sorted(args)) if op in ("mul", "add") else tuple(args))


_GRAPH: list[_Graph] = []  # the graph being built


def _op(op: str, *xs: Scalar) -> Scalar:
    return Scalar(node=_GRAPH[-1].apply(op, *(x.id for x in xs)))


class Scalar:
    """A scalar expression; ``Scalar(2.0)`` (what ``type(w)(2.0)`` builds) is a constant."""

    __slots__ = ("id",)
    __hash__ = object.__hash__

    def __init__(self, value: float = 0.0, *, node: int | None = None):
        self.id = _GRAPH[-1].node("const", (), float(value)) if node is None else node

    @staticmethod
    def of(x) -> Scalar | None:
        return x if isinstance(x, Scalar) else Scalar(float(x)) if isinstance(x, (int, float)) else None

    def _bin(self, op, other, reverse=False):
        if (o := Scalar.of(other)) is None:
            return NotImplemented
        return _op(op, o, self) if reverse else _op(op, self, o)

    def __neg__(self):
        return _op("neg", self)

    def _cmp(self, o, result: bool) -> bool:
        """Counted; takes the branch of a regular input (nonzero norms and angles: the generic path)."""
        _op("cmp", self, Scalar.of(o))
        return result


for _py, _op_name in (("add", "add"), ("sub", "sub"), ("mul", "mul"), ("truediv", "div")):
    setattr(Scalar, f"__{_py}__", lambda s, o, op=_op_name: s._bin(op, o))
    setattr(Scalar, f"__r{_py}__", lambda s, o, op=_op_name: s._bin(op, o, True))
for _py, _result in (("gt", True), ("ge", True), ("lt", False), ("le", False), ("eq", False), ("ne", True)):
    setattr(Scalar, f"__{_py}__", lambda s, o, r=_result: s._cmp(o, r))


class Vec(tuple):
    """A vector of scalar expressions (Warp's ``wp.vector``): vec / scalar is one division per component."""

    __neg__ = lambda s: Vec(-a for a in s)  # noqa: E731
    __add__ = lambda s, o: Vec(a + b for a, b in zip(s, o))  # noqa: E731
    __sub__ = lambda s, o: Vec(a - b for a, b in zip(s, o))  # noqa: E731
    __mul__ = lambda s, k: NotImplemented if isinstance(k, tuple) else Vec(a * k for a in s)  # noqa: E731
    __rmul__ = lambda s, k: Vec(k * a for a in s)  # noqa: E731
    __truediv__ = lambda s, k: Vec(a / k for a in s)  # noqa: E731


class Mat(tuple):
    """A matrix of scalar expressions, a tuple of rows (Warp's ``wp.matrix``); products are naive sums."""

    def __new__(cls, rows):
        return super().__new__(cls, map(tuple, rows))

    def __getitem__(self, rc):
        return tuple.__getitem__(self, rc[0])[rc[1]]

    def __matmul__(self, o):
        if isinstance(o, Vec):  # Warp's mat-vec: each row's dot with v
            return Vec(_dot(row, o) for row in self)
        return Mat([[_dot(row, col) for col in zip(*o)] for row in self])


def _dot(a, b):
    total = a[0] * b[0]
    for x, y in zip(a[1:], b[1:]):
        total = total + x * y
    return total


def _normalize(v):  # Warp's builtin: v / length(v), with a guard against a zero length
    length = _op("sqrt", _dot(v, v))
    _ = length > Scalar(0.0)
    return v / length


def _max(x):  # Warp's max over a vector's components: one comparison per step
    m = x[0]
    for c in x[1:]:
        m = _op("max", m, c)
    return m


def _where(cond, a, b):
    """A select: both sides stay live; the select is no arithmetic (the comparison is counted where made)."""
    if isinstance(a, Vec):
        return Vec(_where(cond, x, y) for x, y in zip(a, b))
    return Scalar(node=_GRAPH[-1].node("select", (Scalar.of(a).id, Scalar.of(b).id)))


#: the part of ``warp`` the formulas use, on counting symbols
_WP = types.SimpleNamespace(
    abs=lambda x: Vec(_op("abs", c) for c in x) if isinstance(x, Vec) else _op("abs", x),
    max=_max,
    where=_where,
    vector=lambda *c, length=None, dtype=None: Vec(c),
    matrix=lambda *c, shape=(3, 3), dtype=None: Mat([c[i * shape[1] : (i + 1) * shape[1]] for i in range(shape[0])]),
    dot=_dot,
    cross=lambda a, b: Vec([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]),
    **{f: lambda x, f=f: _op(f, x) for f in ("sqrt", "cos", "sin", "floor")},
    nan=float("nan"),
    normalize=_normalize,
    transpose=lambda m: Mat(zip(*m)),
    outer=lambda a, b: Mat([[x * y for y in b] for x in a]),
    static=lambda x: x,
    float32=Scalar,  # a constant written wp.float32(c) (a func overloaded per scalar type; the counter
    float64=Scalar,  # runs the first overload Warp registered, the float64 one of kernels/elementary.py)
)
_WARP_FUNCTION = type(quaternion.hamilton_product)  # warp's Function class, without its private path
_rebound_globals: dict[int, dict] = {}


def _rebind(fn):
    """The Python body of ``@wp.func`` ``fn``, on a copy of its module's globals with ``wp`` and every
    ``@wp.func`` rebound (registered before filling: functions of one module call each other)."""
    py = fn.func if isinstance(fn, _WARP_FUNCTION) else fn
    if (glob := _rebound_globals.get(id(py.__globals__))) is None:
        glob = _rebound_globals[id(py.__globals__)] = dict(py.__globals__, wp=_WP)
        for name, value in py.__globals__.items():
            if isinstance(value, _WARP_FUNCTION) and getattr(value, "func", None) is not None:
                glob[name] = _rebind(value)
    # a func a factory built (``pose.point_transform``, ``rotation.point_rotation``) reaches the funcs it
    # composes through its closure: those are rebound too
    cells = tuple(
        types.CellType(_rebind(c.cell_contents) if isinstance(c.cell_contents, _WARP_FUNCTION) else c.cell_contents)
        for c in py.__closure__ or ()
    )
    return types.FunctionType(py.__code__, glob, py.__name__, py.__defaults__, cells or None)


class OpCount(namedtuple("OpCount", "mul add div neg sqrt trig cmp")):
    """Multiplies, adds (and subtractions), divisions, negations, square roots, sines/cosines, comparisons;
    ``flops`` is mul + add + div (negations fold into subtractions; roots and trig are listed apart)."""

    flops = property(lambda self: self.mul + self.add + self.div)


def _outputs(result) -> list[Scalar]:
    if isinstance(result, Scalar):
        return [result]
    if isinstance(result, (Vec, Mat)):
        return list(result) if isinstance(result, Vec) else list(sum(result, ()))
    return [s for r in result for s in _outputs(r)]  # several results


def count(fn, kinds: tuple[str, ...], *, fold_zeros: bool = False, depends_on: int | None = None) -> OpCount:
    """Operations ``fn`` (a ``@wp.func``, or a function of counting symbols) executes on arguments of
    ``kinds`` (scalar, vec3, quat, mat33): those reachable from its result and its comparisons; with
    ``depends_on``, only those depending on that argument."""
    g = _Graph(fold_zeros)
    _GRAPH.append(g)
    try:
        args = []
        for i, k in enumerate(kinds):
            s = [Scalar(node=g.node("leaf", (), (i, c), dep=1 << i)) for c in range(_SIZE[k])]
            side = {"mat33": 3, "mat44": 4}.get(k)
            args.append(
                s[0] if k == "scalar" else Mat(s[i : i + side] for i in range(0, len(s), side)) if side else Vec(s)
            )
        outs = _outputs((_rebind(fn) if isinstance(fn, _WARP_FUNCTION) else fn)(*args))
    finally:
        _GRAPH.pop()
    live, stack = set(), [s.id for s in outs] + [i for i, (op, _, _) in enumerate(g.nodes) if op == "cmp"]
    while stack:
        if (i := stack.pop()) not in live:
            live.add(i)
            stack.extend(g.nodes[i][1])
    totals = dict.fromkeys(OpCount._fields, 0)
    for i in live:
        op = g.nodes[i][0]
        if op not in ("const", "leaf", "select") and (depends_on is None or (g.deps[i] >> depends_on) & 1):
            totals[_TALLY.get(op, op)] += 1
    return OpCount(**totals)


_SIZE = {"scalar": 1, "vec3": 3, "quat": 4, "vec8": 8, "mat33": 9, "mat44": 16}
QV, AXIS_ANGLE = ("quat", "vec3"), ("vec3", "scalar", "vec3")  # argument kinds
#: (name: its case or a short key, label, the @wp.func counted, argument kinds, the point argument or None)
ROTATION_FORMULAS = (
    ("rotate/sandwich", "sandwich q (0, v) q^-1", rotation.rotate_sandwich, QV, 1),
    ("rotate/sandwich+unit", "sandwich, q^-1 = q*", rotation.rotate_sandwich_unit, QV, 1),
    ("rotate/rodrigues", "vector form / |q|^2", rotation.rotate_rodrigues, QV, 1),
    ("rotate/rodrigues+unit", "vector form, |q| = 1", rotation.rotate_rodrigues_unit, QV, 1),
    ("rotate/matrix", "R(q/|q|) v", rotation.rotate_matrix, QV, 1),
    ("rotate/matrix+unit", "R(q) v, 1 - 2y^2 - 2z^2 form", rotation.rotate_matrix_unit, QV, 1),
    ("apply_matrix", "R v, R given", rotation.matrix_vector, ("mat33", "vec3"), 1),
    ("rotate_axis_angle", "cos t v + sin t (n x v) + ...", rotation.rotate_axis_angle, AXIS_ANGLE, None),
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


#: rigid transforms per point: each form's declared ``transform`` op (R(q) v + t) and the dual quaternion's map,
#: counted from their own funcs; the homogeneous product M [v; 1] with M given is ``pose.apply_homogeneous``'s
#: formula without its check of the last row (a branch the counter cannot follow)
POSE_FORMULAS = (
    *((f"poses/transform-{m}", f"R(q) v + t, {m} form", TRANSFORM[m, False, False].forward,
       ("quat", "vec3", "vec3"), 2) for m in ("sandwich", "rodrigues", "matrix")),
    ("poses/apply_homogeneous", "M [v; 1], M given", lambda m, v: Vec((m @ Vec((*v, Scalar(1.0))))[:3]),
     ("mat44", "vec3"), 1),
    ("poses/dual_quaternion_transform", "R(r) v + 2 vec(d r^-1)", pose.dual_quaternion_transform,
     ("vec8", "vec3"), 1),
)  # fmt: skip


def table(formulas=ROTATION_FORMULAS + SETUP_FORMULAS + COMPOSITION_FORMULAS + POSE_FORMULAS) -> list[dict]:
    """The counts of every formula, as JSON-ready rows."""

    def counted(fn, kinds, **kw) -> dict:
        return (c := count(fn, kinds, **kw))._asdict() | {"flops": c.flops}

    return [
        {"name": name, "label": label, "function": getattr(getattr(fn, "func", fn), "__qualname__", str(fn))}
        | {"compiled": counted(fn, kinds), "zeros_folded": counted(fn, kinds, fold_zeros=True)}
        | {"per_point_shared": None if point is None else counted(fn, kinds, depends_on=point)}
        for name, label, fn, kinds, point in formulas
    ]
