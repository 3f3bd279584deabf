"""The registry of measured cases: each builds a zero-argument callable on prepared inputs.

A case's ``build(inputs)`` does every conversion it needs (through the cached derived forms of
``Inputs``) and returns the callable the timer calls repeatedly; the callable returns its result
so the accuracy pass can reuse it. Adding a case (the lead's "scalar vs blocked kernel", say) is
one ``register(Case(...))`` call; names are ``group/what`` and ``--only`` filters on them.

Groups (they decide the report's tables and plot panels):

* ``form``: quatbatch's forms, one quaternion per point (``qb.rotate`` per method, with and
  without ``assume_unit``; ``apply_matrix`` with R precomputed; ``rotate_axis_angle``);
* ``peer``: the same work by other libraries or re-implementations (``peers.py``);
* ``shared`` / ``shared-peer``: one quaternion of shape ``(4,)`` for all ``(N, 3)`` points, and
  torch's ``points @ R.T``;
* ``grad`` / ``grad-peer``: forward plus backward with a real random output gradient, through
  ``torch.autograd.grad`` (gradients returned, not accumulated into ``.grad``);
* ``threads``: the default method on one CPU thread (``qb.set_num_threads(1)``, restored after
  every call);
* ``compose``: composing rotations, quaternion product vs 3x3 matrix product;
* ``half``: quatbatch's forms on float16 (and one bfloat16) storage, computed in float32 inside
  the kernel: half the bytes of float32 (float32 blocks only; the floor is the half bytes);
* ``graph``: small batches replayed from a CUDA graph (``torch.cuda.CUDAGraph``), quatbatch and
  the plain-torch peers alike, against the same calls launched one by one (CUDA only, the
  small-batch suite only);
* ``reference``: what a fresh output costs by itself (allocation and first write), for reading
  the others.

``tier``: ``"all"`` cases run at every size; ``"slow"`` ones (the slow peers) only up to
``Config.slow_max_n`` and at the reference size.
"""

from __future__ import annotations

import fnmatch
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

import quatbatch as qb

from . import floor, peers
from .inputs import Inputs

METHODS = ("sandwich", "rodrigues", "matrix")

#: the groups, in the order the report's tables and the bar chart list them
GROUP_ORDER = (
    "form",
    "out",
    "peer",
    "shared",
    "shared-peer",
    "grad",
    "grad-peer",
    "threads",
    "codegen",
    "compose",
    "half",
    "graph",
    "reference",
)


@dataclass(frozen=True)
class Case:
    """One measured thing.

    Attributes:
        name: ``group/what``, unique; ``--only`` matches it.
        label: the row label in the report.
        group: see the module docstring.
        build: inputs -> the timed callable (conversions happen in ``build``, not in the call).
        traffic: the scalars per point it must move (sets its floor); None: no floor.
        tier: ``"all"`` or ``"slow"`` (fewer sizes).
        devices: where it can run.
        latency: also measured in the small-batch suite.
        sweep: measured in the size sweep (False: the small-batch suite only).
        dtypes: the block dtypes it runs in (None: every dtype of the run).
        reference: what its output should equal, for the accuracy table: ``"per_point"``
            (rotation by ``inputs.q``), ``"shared"`` (by ``inputs.q_shared``), ``"axis_angle"``;
            None: not a rotated-points output.
        note: a caveat printed under the tables.
    """

    name: str
    label: str
    group: str
    build: Callable[[Inputs], Callable[[], object]]
    traffic: floor.Traffic | None
    tier: str = "all"
    devices: tuple[str, ...] = ("cpu", "cuda")
    latency: bool = False
    sweep: bool = True
    dtypes: tuple[str, ...] | None = None
    reference: str | None = None
    note: str = ""


CASES: list[Case] = []


def register(case: Case) -> Case:
    """Add ``case`` to the registry (names must be unique)."""
    if any(c.name == case.name for c in CASES):
        raise ValueError(f"a case named {case.name!r} is already registered")
    CASES.append(case)
    return case


def select(device: str, only: Sequence[str] | None = None) -> list[Case]:
    """The cases that run on ``device`` and match one of the ``only`` glob patterns (all if None)."""
    out = [c for c in CASES if device in c.devices]
    if only:
        out = [c for c in out if any(fnmatch.fnmatchcase(c.name, p) for p in only)]
    return out


def by_name(name: str) -> Case:
    for c in CASES:
        if c.name == name:
            return c
    raise KeyError(name)


# ------------------------------------------------------------------------------------------
# quatbatch, one quaternion per point
# ------------------------------------------------------------------------------------------


def _rotate(method: str, assume_unit: bool):
    def build(x: Inputs):
        q, v = x.q, x.points
        return lambda: qb.rotate(q, v, method=method, assume_unit=assume_unit)

    return build


for _m in METHODS:
    for _unit in (False, True):
        register(
            Case(
                name=f"rotate/{_m}" + ("+unit" if _unit else ""),
                label=f"qb.rotate {_m}" + (", assume_unit" if _unit else ""),
                group="form",
                build=_rotate(_m, _unit),
                traffic=floor.FORWARD,
                latency=not _unit,
                reference="per_point",
            )
        )


def _apply_matrix(x: Inputs):
    m, v = x.matrices, x.points
    return lambda: qb.apply_matrix(m, v)


register(
    Case(
        "apply_matrix",
        "qb.apply_matrix, R precomputed",
        "form",
        _apply_matrix,
        floor.MATRIX,
        reference="per_point",
        note="R is built by qb.to_matrix outside the timed region; it moves 9 scalars per point where a quaternion moves 4.",
    )
)


def _axis_angle(x: Inputs):
    (axis, angle), v = x.axis_angle, x.points
    return lambda: qb.rotate_axis_angle(axis, angle, v)


register(
    Case("rotate_axis_angle", "qb.rotate_axis_angle", "form", _axis_angle, floor.AXIS_ANGLE, reference="axis_angle")
)

# ------------------------------------------------------------------------------------------
# Peers, one quaternion per point
# ------------------------------------------------------------------------------------------


def _roma(x: Inputs):
    q, v = x.q_xyzw, x.points
    return lambda: peers.roma_quat_action(q, v)


def _pytorch3d(x: Inputs):
    q, v = x.q, x.points
    return lambda: peers.pytorch3d_quaternion_apply(q, v)


def _isaaclab(x: Inputs):
    q, v = x.q, x.points
    return lambda: peers.isaaclab_quat_apply(q, v)


def _scipy(x: Inputs):
    rot, v = x.scipy_rotation, x.numpy_points
    return lambda: rot.apply(v)


def _einsum(x: Inputs):
    m, v = x.matrices, x.points
    return lambda: peers.einsum_matrix(m, v)


def _warp(x: Inputs):
    return peers.warp_builtin(x.q_xyzw, x.points)


register(
    Case("peer/roma", "roma.quat_action", "peer", _roma, floor.FORWARD, "slow", latency=True, reference="per_point")
)
register(
    Case(
        "peer/pytorch3d-style",
        "pytorch3d-style quaternion_apply (re-impl.)",
        "peer",
        _pytorch3d,
        floor.FORWARD,
        "slow",
        latency=True,
        reference="per_point",
        note="a plain-torch re-implementation of pytorch3d's quaternion_apply, not pytorch3d itself",
    )
)
register(
    Case(
        "peer/isaaclab-style",
        "Isaac-Lab-style quat_apply (re-impl.)",
        "peer",
        _isaaclab,
        floor.FORWARD,
        "slow",
        latency=True,
        reference="per_point",
        note="a plain-torch re-implementation of Isaac Lab's quat_apply, not Isaac Lab itself",
    )
)
register(
    Case(
        "peer/scipy",
        "SciPy Rotation.apply",
        "peer",
        _scipy,
        floor.FORWARD,
        "slow",
        devices=("cpu",),
        latency=True,
        reference="per_point",
        note="numpy arrays in and out; SciPy computes in float64 whatever the input dtype",
    )
)
register(
    Case(
        "peer/einsum",
        "torch.einsum with R precomputed",
        "peer",
        _einsum,
        floor.MATRIX,
        "slow",
        latency=True,
        reference="per_point",
        note="R built outside the timed region, like apply_matrix",
    )
)
register(
    Case(
        "peer/warp-quat_rotate",
        "Warp kernel, wp.quat_rotate per point",
        "peer",
        _warp,
        floor.FORWARD,
        latency=True,
        reference="per_point",
        note="a plain Warp kernel: xyzw wp.quat arrays, one serial CPU launch, output allocated by torch per call",
    )
)

# ------------------------------------------------------------------------------------------
# The same, into an output allocated once (out=): the kernel's own speed, without the page
# faults a fresh large CPU result costs on every call (see reference/new-output)
# ------------------------------------------------------------------------------------------


def _into(method: str, shared: bool):
    def build(x: Inputs):
        q, v = (x.q_shared if shared else x.q), x.points
        out = torch.empty_like(v).fill_(0)
        return lambda: qb.rotate(q, v, method=method, out=out)

    return build


for _m in METHODS:
    for _shared_q in (False, True):
        register(
            Case(
                f"out/{'shared-' if _shared_q else ''}{_m}",
                f"qb.rotate {_m}, {'q of shape (4,), ' if _shared_q else ''}out= allocated once",
                "out",
                _into(_m, _shared_q),
                floor.SHARED if _shared_q else floor.FORWARD,
                reference="shared" if _shared_q else "per_point",
            )
        )


# ------------------------------------------------------------------------------------------
# One quaternion shared by all points
# ------------------------------------------------------------------------------------------


def _shared(method: str):
    def build(x: Inputs):
        q, v = x.q_shared, x.points
        return lambda: qb.rotate(q, v, method=method)

    return build


for _m in METHODS:
    register(
        Case(
            f"shared/{_m}",
            f"qb.rotate {_m}, q of shape (4,)",
            "shared",
            _shared(_m),
            floor.SHARED,
            latency=_m == qb.DEFAULT_METHOD,
            reference="shared",
        )
    )


def _matmul_shared(x: Inputs):
    v, m = x.points, x.matrix_shared
    return lambda: peers.matmul_shared(v, m)


register(
    Case(
        "shared-peer/points@R.T",
        "torch points @ R.T",
        "shared-peer",
        _matmul_shared,
        floor.SHARED,
        latency=True,
        reference="shared",
    )
)

# ------------------------------------------------------------------------------------------
# Forward + backward
# ------------------------------------------------------------------------------------------


def _grad(method: str):
    def build(x: Inputs):
        q, v, g = x.q_leaf, x.points_leaf, x.grad_out

        def call():
            out = qb.rotate(q, v, method=method)
            return torch.autograd.grad(out, (q, v), g)

        return call

    return build


for _m in METHODS:
    register(
        Case(
            f"grad/{_m}",
            f"qb.rotate {_m}, forward + backward",
            "grad",
            _grad(_m),
            floor.FORWARD_BACKWARD,
            latency=_m == qb.DEFAULT_METHOD,
        )
    )


def _grad_isaaclab(x: Inputs):
    q, v, g = x.q_leaf, x.points_leaf, x.grad_out

    def call():
        return torch.autograd.grad(peers.isaaclab_quat_apply(q, v), (q, v), g)

    return call


register(
    Case(
        "grad-peer/isaaclab-style",
        "Isaac-Lab-style quat_apply, forward + backward",
        "grad-peer",
        _grad_isaaclab,
        floor.FORWARD_BACKWARD,
        "slow",
        latency=True,
    )
)

# ------------------------------------------------------------------------------------------
# Threads, composition, reference
# ------------------------------------------------------------------------------------------


def _one_thread(x: Inputs):
    q, v = x.q, x.points

    def call():
        qb.set_num_threads(1)
        try:
            return qb.rotate(q, v)
        finally:
            qb.set_num_threads(None)  # back to torch's count (the benchmark never sets another)

    return call


register(
    Case(
        f"threads/{qb.DEFAULT_METHOD}@1",
        f"qb.rotate {qb.DEFAULT_METHOD}, 1 thread",
        "threads",
        _one_thread,
        floor.FORWARD,
        devices=("cpu",),
    )
)


def _compose_quaternion(x: Inputs):
    p, q = x.q_other, x.q
    return lambda: qb.multiply(p, q)


def _compose_matrix(x: Inputs):
    a, b = x.matrices_other, x.matrices
    return lambda: torch.matmul(a, b)


register(
    Case(
        "compose/quaternion",
        "qb.multiply (quaternion product)",
        "compose",
        _compose_quaternion,
        floor.COMPOSE_QUATERNION,
        "slow",
    )
)
register(
    Case(
        "compose/matrix", "torch.matmul (3x3 matrix product)", "compose", _compose_matrix, floor.COMPOSE_MATRIX, "slow"
    )
)


# ------------------------------------------------------------------------------------------
# Code generation on the CPU: one rotation (the library's rotate_rodrigues @wp.func) compiled
# four ways, each one launch on one thread into an output allocated beforehand, so that only the
# generated loop differs (benchmarks/codegen.py counts its SIMD instructions).
# ------------------------------------------------------------------------------------------


def _codegen(variant: str):
    def build(x: Inputs):
        import warp as wp

        from quatbatch._rotation import library_kernel
        from quatbatch._runtime import ensure_init

        from . import warp_kernels as wk

        ensure_init()
        out = torch.empty_like(x.points).fill_(0)
        scalar = wp.float64 if x.dtype == torch.float64 else wp.float32
        vec = {"vec3": wp.types.vector(3, scalar), "vec4": wp.types.vector(4, scalar)}

        def flat(t):
            return wp.from_torch(t.reshape(-1), dtype=scalar, requires_grad=False)

        if variant == "vec-typed":
            kernel, dim = wk.rodrigues_vec_typed, x.n
            args = [wp.from_torch(x.q, dtype=vec["vec4"]), wp.from_torch(x.points, dtype=vec["vec3"])]
            args = [*args, wp.from_torch(out, dtype=vec["vec3"])]
        elif variant == "blocked-8":
            if x.n % wk.BLOCK:
                raise ValueError(f"the blocked variant needs N divisible by {wk.BLOCK}")
            kernel, dim, args = wk.rodrigues_blocked, x.n // wk.BLOCK, [flat(x.q), flat(x.points), flat(out)]
        elif variant == "start-offset":
            kernel, dim, args = wk.rodrigues_start_offset, x.n, [flat(x.q), flat(x.points), flat(out), 0]
        else:  # the library's kernel, as qb.rotate launches it on each CPU thread's slice
            kernel, dim = library_kernel(scalar), x.n
            args = [flat(x.q), flat(x.points), flat(out), 0, wp.vec4i(1, 1, 1, 1), wp.vec4i(), wp.vec4i()]
        cmd = wp.launch(kernel, dim=dim, inputs=args, device="cpu", record_tape=False, record_cmd=True)
        return cmd.launch

    return build


CODEGEN_VARIANTS = {
    "library": "quatbatch's kernel: flat arrays, bare thread index (1 thread)",
    "start-offset": "the same with start + wp.tid() (1 thread)",
    "blocked-8": "8 points per thread, unrolled with wp.static (1 thread)",
    "vec-typed": "vec4/vec3 arrays, one point per thread (1 thread)",
}
for _variant, _label in CODEGEN_VARIANTS.items():
    register(
        Case(
            f"codegen/{_variant}",
            _label,
            "codegen",
            _codegen(_variant),
            floor.FORWARD,
            devices=("cpu",),
            note="one launch on one thread, output allocated beforehand: only the generated loop differs"
            if _variant == "library"
            else "",
        )
    )


# ------------------------------------------------------------------------------------------
# Half-precision storage (float32 blocks): the same rotation on half the bytes
# ------------------------------------------------------------------------------------------


def _half(method: str, dtype: torch.dtype):
    def build(x: Inputs):
        q, v = x.q.to(dtype), x.points.to(dtype)
        return lambda: qb.rotate(q, v, method=method)

    return build


for _m in METHODS:
    register(
        Case(
            f"half/{_m}",
            f"qb.rotate {_m}, float16 storage",
            "half",
            _half(_m, torch.float16),
            floor.HALF_FORWARD,
            dtypes=("float32",),
            note="float16 q and points, computed in float32 in the kernel, float16 result; floor: the half bytes"
            if _m == "sandwich"
            else "",
        )
    )
register(
    Case(
        f"half/bfloat16-{qb.DEFAULT_METHOD}",
        f"qb.rotate {qb.DEFAULT_METHOD}, bfloat16 storage",
        "half",
        _half(qb.DEFAULT_METHOD, torch.bfloat16),
        floor.HALF_FORWARD,
        dtypes=("float32",),
    )
)

# ------------------------------------------------------------------------------------------
# CUDA graphs: what replaying a captured call changes for small batches
# ------------------------------------------------------------------------------------------


def _captured(fn):
    """``fn`` captured once into a CUDA graph (after a warm-up on a side stream, torch's recipe);
    the timed call replays it."""
    side = torch.cuda.Stream()
    side.wait_stream(torch.cuda.current_stream())
    with torch.cuda.stream(side):
        fn()  # builds kernels and records quatbatch's launch commands outside the capture
    torch.cuda.current_stream().wait_stream(side)
    graph = torch.cuda.CUDAGraph()
    with torch.cuda.graph(graph):
        fn()
    return graph.replay


def _graph_rotate(x: Inputs):
    q, v = x.q, x.points
    out = torch.empty_like(v)
    return _captured(lambda: qb.rotate(q, v, out=out))


def _graph_grad(x: Inputs):
    q, v, g = x.q_leaf, x.points_leaf, x.grad_out
    return _captured(lambda: torch.autograd.grad(qb.rotate(q, v), (q, v), g))


def _graph_peer(peer):
    def build(x: Inputs):
        q, v = x.q, x.points
        return _captured(lambda: peer(q, v))

    return build


for _name, _label, _build in (
    (f"graph/{qb.DEFAULT_METHOD}", f"qb.rotate {qb.DEFAULT_METHOD} into out=, CUDA graph replay", _graph_rotate),
    (
        f"graph/grad-{qb.DEFAULT_METHOD}",
        f"qb.rotate {qb.DEFAULT_METHOD}, forward + backward, CUDA graph replay",
        _graph_grad,
    ),
    # (pytorch3d's quaternion_invert copies a constant from the host on every call, which a CUDA
    # graph cannot capture: its style is measured launched directly only)
    ("graph/isaaclab-style", "Isaac-Lab-style quat_apply, CUDA graph replay", _graph_peer(peers.isaaclab_quat_apply)),
):
    register(
        Case(
            _name,
            _label,
            "graph",
            _build,
            floor.FORWARD_BACKWARD if "grad" in _name else floor.FORWARD,
            devices=("cuda",),
            latency=True,
            sweep=False,
        )
    )


def _new_output(x: Inputs):
    v = x.points
    return lambda: torch.empty_like(v).fill_(0)


register(
    Case(
        "reference/new-output",
        "torch.empty_like(points).fill_(0)",
        "reference",
        _new_output,
        None,
        note="the cost of a fresh (N, 3) output alone: allocation, page faults on first write, the write",
    )
)
