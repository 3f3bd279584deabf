"""The measured cases, their memory traffic and their inputs, as data tables.

A case is one row of ``CASES``: a name (``group/what``; ``--only`` matches it), a label, a group (the
report's tables and plot panels), a ``build(inputs)`` doing every conversion outside the timed region
and returning the timed callable, and its traffic: what it must move per point, ``"reads > writes"``
per pass with each operand's scalars (``"q4 v3 > out3"``: 40 B in float32), which sets its **floor**,
a plain torch copy of the same bytes over the same working set. Efficiency = floor time / case time.
The "re-impl." peers are plain-torch re-implementations after the libraries' public code (pytorch3d
needs a matching compiled build, Isaac Lab needs Isaac Sim; its ``torch.jit.script`` does not fuse on
the CPU, so it runs plain here).
"""

from __future__ import annotations

import fnmatch
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property

import torch

import quatbatch as qb

METHODS = ("sandwich", "rodrigues", "matrix")
DEFAULT = qb.DEFAULT_METHOD
#: the groups, in the order the report's tables and the bar chart list them, with their titles
GROUPS = {
    "form": "quatbatch, one quaternion per point",
    "out": "quatbatch into out= (allocated once)",
    "peer": "peers, one quaternion per point",
    "shared": "quatbatch, one shared quaternion",
    "shared-peer": "peer, one shared matrix",
    "grad": "quatbatch, forward + backward",
    "grad-peer": "peer, forward + backward",
    "threads": "quatbatch, one thread",
    "codegen": "one rotation compiled four ways (one thread, output allocated beforehand)",
    "compose": "composing rotations",
    "half": "quatbatch, half-precision storage (computed in float32)",
    "graph": "small batches replayed from a CUDA graph",
    "reference": "reference",
}

#: key: (passes "reads > writes", separated by ";", each operand with its scalars per point; scale)
TRAFFIC = {
    "forward": ("q4 v3 > out3", 1.0),
    "shared": ("v3 > out3", 1.0),
    "matrix": ("R9 v3 > out3", 1.0),
    "forward_backward": ("q4 v3 > out3; q4 v3 dout3 > dq4 dv3", 1.0),
    "compose_quaternion": ("p4 q4 > pq4", 1.0),
    "compose_matrix": ("A9 B9 > AB9", 1.0),
    "half": ("q4 v3 > out3", 0.5),
}


def traffic(key: str) -> dict:
    """``TRAFFIC[key]`` as JSON: ``passes`` [[read, written] scalars per point], ``working_set`` (distinct ones)."""
    spec, scale = TRAFFIC[key]
    passes, seen = [], {}
    for p in spec.split(";"):
        sides = [[(name, int(k)) for name, k in re.findall(r"([A-Za-z]+)(\d+)", side)] for side in p.split(">")]
        seen.update(x for side in sides for x in side)
        passes.append([scale * sum(c for _, c in side) for side in sides])
    return {"spec": spec, "scale": scale, "passes": passes, "working_set": scale * sum(seen.values())}


def bytes_per_point(t: dict, itemsize: int) -> int:
    return round(sum(r + w for r, w in t["passes"]) * itemsize)


def floor_callable(t: dict, n: int, dtype: torch.dtype, device) -> Callable[[], object]:
    """One ``dst.copy_(src)`` per pass, each moving half the pass's scalars one way (so source plus
    destination span the case's working set); buffers allocated and touched here, untimed."""
    pairs = [
        (torch.rand(m, dtype=dtype, device=device), torch.zeros(m, dtype=dtype, device=device))
        for m in (max(1, round(n * (r + w) / 2)) for r, w in t["passes"])
    ]

    def copy_all():
        for src, dst in pairs:
            dst.copy_(src)

    return copy_all


class Inputs:
    """``n`` unit quaternions (scalar first) and points from seed ``seed`` (drawn on the CPU, the
    same values on every device), and the derived forms a case needs, each built once."""

    def __init__(self, n: int, dtype: torch.dtype, device, seed: int = 0):
        self.n, self.dtype, self.device = n, dtype, torch.device(device)
        self._g = g = torch.Generator().manual_seed(seed)
        self.q = qb.random(n, dtype=dtype, generator=g).to(self.device)
        self.points = torch.randn(n, 3, dtype=dtype, generator=g).to(self.device)
        self.grad_out = torch.randn(n, 3, dtype=dtype, generator=g).to(self.device)
        self.q_shared = qb.random((), dtype=dtype, generator=g).to(self.device)  # shape (4,)

    matrices = cached_property(lambda s: qb.to_matrix(s.q))
    matrix_shared = cached_property(lambda s: qb.to_matrix(s.q_shared))
    axis_angle = cached_property(lambda s: qb.to_axis_angle(s.q))
    q_leaf = cached_property(lambda s: s.q.clone().requires_grad_(True))
    points_leaf = cached_property(lambda s: s.points.clone().requires_grad_(True))
    q_other = cached_property(lambda s: qb.random(s.n, dtype=s.dtype, generator=s._g).to(s.device))
    matrices_other = cached_property(lambda s: qb.to_matrix(s.q_other))
    q_xyzw = cached_property(lambda s: qb.wxyz_to_xyzw(s.q).contiguous())  # roma's, Warp's, SciPy's order
    numpy_points = cached_property(lambda s: s.points.cpu().numpy())

    @cached_property
    def scipy_rotation(self):
        from scipy.spatial.transform import Rotation

        return Rotation.from_quat(self.q.cpu().numpy(), scalar_first=True)


def sets_needed(device: torch.device, working_set_bytes: int, cache_bytes: int | None, max_sets: int = 256) -> int:
    """Input sets a CUDA loop cycles through so no call finds its inputs in L2 (together twice the
    cache); one on the CPU, where the report states each working set's cache level instead."""
    if device.type != "cuda" or not cache_bytes or working_set_bytes <= 0:
        return 1
    return int(min(max_sets, max(1, -(-2 * cache_bytes // working_set_bytes))))


# --- peers --------------------------------------------------------------------------------


def _hamilton(a, b):
    aw, ax, ay, az = torch.unbind(a, -1)
    bw, bx, by, bz = torch.unbind(b, -1)
    # fmt: off
    return torch.stack(
        (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
         aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw), -1)
    # fmt: on


def pytorch3d_quaternion_apply(quaternion, point):
    """Re-implementation of pytorch3d's ``quaternion_apply``: ``q (0, v) q*``."""
    point_q = torch.cat((point.new_zeros(point.shape[:-1] + (1,)), point), -1)
    inverse = quaternion * quaternion.new_tensor([1, -1, -1, -1])
    return _hamilton(_hamilton(quaternion, point_q), inverse)[..., 1:]


def isaaclab_quat_apply(quat, vec):
    """Re-implementation of Isaac Lab's ``quat_apply``: ``t = 2 u x v; v + w t + u x t``."""
    shape, quat, vec = vec.shape, quat.reshape(-1, 4), vec.reshape(-1, 3)
    xyz = quat[:, 1:]
    t = xyz.cross(vec, dim=-1) * 2
    return (vec + quat[:, 0:1] * t + xyz.cross(t, dim=-1)).view(shape)


def _roma(x):
    import roma

    return lambda q=x.q_xyzw, v=x.points: roma.quat_action(q, v, is_normalized=True)


def _warp(x):
    """Warp's built-in ``wp.quat_rotate`` once per point (inputs wrapped once; each call allocates
    its output with torch and launches one kernel, on torch's stream on CUDA)."""
    import warp as wp

    from . import warp_kernels as wk

    scalar = wp.float64 if x.dtype == torch.float64 else wp.float32
    wp.init()
    device = wp.device_from_torch(x.device)
    stream = wp.stream_from_torch(torch.cuda.current_stream(x.device)) if x.device.type == "cuda" else None
    qa = wp.from_torch(x.q_xyzw, dtype=wk.QUAT[scalar], requires_grad=False)
    va = wp.from_torch(x.points, dtype=wk.VEC3[scalar], requires_grad=False)

    def call():
        out = torch.empty_like(x.points)
        oa = wp.from_torch(out, dtype=wk.VEC3[scalar], requires_grad=False)
        wp.launch(wk.warp_quat_rotate, dim=x.n, inputs=[qa, va, oa], device=device, stream=stream, record_tape=False)
        return out

    return call


# --- builders -----------------------------------------------------------------------------


def _rotate(method, unit=False, shared=False, out=False, dtype=None):
    def build(x):
        q, v = (x.q_shared if shared else x.q), x.points
        if dtype is not None:
            q, v = q.to(dtype), v.to(dtype)
        o = torch.empty_like(v).fill_(0) if out else None
        return lambda: qb.rotate(q, v, method=method, assume_unit=unit, out=o)

    return build


def _grad(fn):
    return lambda x: lambda q=x.q_leaf, v=x.points_leaf, g=x.grad_out: torch.autograd.grad(fn(q, v), (q, v), g)


def _one_thread(x):
    def call(q=x.q, v=x.points):
        qb.set_num_threads(1)
        try:
            return qb.rotate(q, v)
        finally:
            qb.set_num_threads(None)  # back to torch's count (the benchmark never sets another)

    return call


def _codegen(variant: str):
    """One launch of the library's ``rotate_rodrigues`` compiled four ways, on one thread, into an
    output allocated beforehand: only the generated loop differs."""

    def build(x):
        import warp as wp

        from quatbatch._rotation import library_kernel
        from quatbatch._runtime import ensure_init

        from . import warp_kernels as wk

        ensure_init()
        out = torch.empty_like(x.points).fill_(0)
        s = wp.float64 if x.dtype == torch.float64 else wp.float32
        flat = [wp.from_torch(t.reshape(-1), dtype=s, requires_grad=False) for t in (x.q, x.points, out)]
        if variant == "vec-typed":
            vec = (wp.types.vector(4, s), wp.types.vector(3, s), wp.types.vector(3, s))
            kernel, dim, args = (
                wk.rodrigues_vec_typed,
                x.n,
                [wp.from_torch(t, dtype=d) for t, d in zip((x.q, x.points, out), vec)],
            )
        elif variant == "blocked-8":
            if x.n % wk.BLOCK:
                raise ValueError(f"the blocked variant needs N divisible by {wk.BLOCK}")
            kernel, dim, args = wk.rodrigues_blocked, x.n // wk.BLOCK, flat
        elif variant == "start-offset":
            kernel, dim, args = wk.rodrigues_start_offset, x.n, [*flat, 0]
        else:  # the library's kernel, as qb.rotate launches it on each CPU thread's slice
            kernel, dim, args = library_kernel(s), x.n, [*flat, 0, wp.vec4i(1, 1, 1, 1), wp.vec4i(), wp.vec4i()]
        return wp.launch(kernel, dim=dim, inputs=args, device="cpu", record_tape=False, record_cmd=True).launch

    return build


def _captured(make):
    """``make(x)``'s call captured once into a CUDA graph (warmed up on a side stream first, torch's
    recipe); the timed call replays it."""

    def build(x):
        fn = make(x)
        side = torch.cuda.Stream()
        side.wait_stream(torch.cuda.current_stream())
        with torch.cuda.stream(side):
            fn()  # builds kernels and records quatbatch's launch commands outside the capture
        torch.cuda.current_stream().wait_stream(side)
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            fn()
        return graph.replay

    return build


@dataclass(frozen=True)
class Case:
    """One measured thing. ``tier="slow"``: only up to ``Config.slow_max_n`` and at the reference
    size; ``latency``: also in the small-batch suite; ``sweep=False``: only there; ``dtypes``: the
    block dtypes it runs in (None: all); ``reference``: what its output equals for the accuracy
    table (``per_point``, ``shared``, ``axis_angle``; None: not rotated points)."""

    name: str
    label: str
    group: str
    build: Callable[[Inputs], Callable[[], object]]
    traffic: str | None
    tier: str = "all"
    devices: tuple[str, ...] = ("cpu", "cuda")
    latency: bool = False
    sweep: bool = True
    dtypes: tuple[str, ...] | None = None
    reference: str | None = None
    note: str = ""


# fmt: off
CPU, CUDA, PP = ("cpu",), ("cuda",), "per_point"
_REIMPL = "a plain-torch re-implementation of {}, not {} itself"
CODEGEN = {
    "library": "quatbatch's kernel: flat arrays, bare thread index (1 thread)",
    "start-offset": "the same with start + wp.tid() (1 thread)",
    "blocked-8": "8 points per thread, unrolled with wp.static (1 thread)",
    "vec-typed": "vec4/vec3 arrays, one point per thread (1 thread)",
}
CASES = [
    *(Case(f"rotate/{m}" + "+unit" * u, f"qb.rotate {m}" + ", assume_unit" * u, "form", _rotate(m, u), "forward",
           latency=not u, reference=PP) for m in METHODS for u in (False, True)),
    Case("apply_matrix", "qb.apply_matrix, R precomputed", "form",
         lambda x: lambda m=x.matrices, v=x.points: qb.apply_matrix(m, v), "matrix", reference=PP,
         note="R is built by qb.to_matrix outside the timed region; it moves 9 scalars per point where a quaternion moves 4"),
    Case("rotate_axis_angle", "qb.rotate_axis_angle", "form",
         lambda x: lambda a=x.axis_angle, v=x.points: qb.rotate_axis_angle(*a, v), "forward", reference="axis_angle",
         note="axis (3) and angle (1) read in place of the quaternion (4): the forward bytes"),
    Case("peer/roma", "roma.quat_action", "peer", _roma, "forward", "slow", latency=True, reference=PP),
    Case("peer/pytorch3d-style", "pytorch3d-style quaternion_apply (re-impl.)", "peer",
         lambda x: lambda q=x.q, v=x.points: pytorch3d_quaternion_apply(q, v), "forward", "slow", latency=True,
         reference=PP, note=_REIMPL.format("pytorch3d's quaternion_apply", "pytorch3d")),
    Case("peer/isaaclab-style", "Isaac-Lab-style quat_apply (re-impl.)", "peer",
         lambda x: lambda q=x.q, v=x.points: isaaclab_quat_apply(q, v), "forward", "slow", latency=True,
         reference=PP, note=_REIMPL.format("Isaac Lab's quat_apply", "Isaac Lab")),
    Case("peer/scipy", "SciPy Rotation.apply", "peer", lambda x: lambda r=x.scipy_rotation, v=x.numpy_points: r.apply(v),
         "forward", "slow", CPU, latency=True, reference=PP,
         note="numpy arrays in and out; SciPy computes in float64 whatever the input dtype"),
    Case("peer/einsum", "torch.einsum with R precomputed", "peer",
         lambda x: lambda m=x.matrices, v=x.points: torch.einsum("nij,nj->ni", m, v), "matrix", "slow", latency=True,
         reference=PP, note="R built outside the timed region, like apply_matrix"),
    Case("peer/warp-quat_rotate", "Warp kernel, wp.quat_rotate per point", "peer", _warp, "forward", latency=True,
         reference=PP, note="a plain Warp kernel: xyzw wp.quat arrays, one serial CPU launch, output allocated by torch per call"),
    # into an output allocated once: the kernel's own speed, without a fresh large result's page faults
    *(Case(f"out/{'shared-' * s}{m}", f"qb.rotate {m}, {'q of shape (4,), ' * s}out= allocated once", "out",
           _rotate(m, shared=s, out=True), "shared" if s else "forward", reference="shared" if s else PP)
      for m in METHODS for s in (False, True)),
    *(Case(f"shared/{m}", f"qb.rotate {m}, q of shape (4,)", "shared", _rotate(m, shared=True), "shared",
           latency=m == DEFAULT, reference="shared") for m in METHODS),
    Case("shared-peer/points@R.T", "torch points @ R.T", "shared-peer",
         lambda x: lambda v=x.points, m=x.matrix_shared: v @ m.T, "shared", latency=True, reference="shared"),
    # forward + backward with a random output gradient, gradients returned (torch.autograd.grad)
    *(Case(f"grad/{m}", f"qb.rotate {m}, forward + backward", "grad",
           _grad(lambda q, v, m=m: qb.rotate(q, v, method=m)), "forward_backward", latency=m == DEFAULT) for m in METHODS),
    Case("grad-peer/isaaclab-style", "Isaac-Lab-style quat_apply, forward + backward", "grad-peer",
         _grad(isaaclab_quat_apply), "forward_backward", "slow", latency=True),
    Case(f"threads/{DEFAULT}@1", f"qb.rotate {DEFAULT}, 1 thread", "threads", _one_thread, "forward", devices=CPU),
    *(Case(f"codegen/{k}", label, "codegen", _codegen(k), "forward", devices=CPU,
           note="one launch on one thread, output allocated beforehand: only the generated loop differs" * (k == "library"))
      for k, label in CODEGEN.items()),
    Case("compose/quaternion", "qb.multiply (quaternion product)", "compose",
         lambda x: lambda p=x.q_other, q=x.q: qb.multiply(p, q), "compose_quaternion", "slow"),
    Case("compose/matrix", "torch.matmul (3x3 matrix product)", "compose",
         lambda x: lambda a=x.matrices_other, b=x.matrices: torch.matmul(a, b), "compose_matrix", "slow"),
    *(Case(f"half/{m}", f"qb.rotate {m}, float16 storage", "half", _rotate(m, dtype=torch.float16), "half",
           dtypes=("float32",), note="float16 q and points, computed in float32 in the kernel, float16 result; "
           "floor: the half bytes" * (m == "sandwich")) for m in METHODS),
    Case(f"half/bfloat16-{DEFAULT}", f"qb.rotate {DEFAULT}, bfloat16 storage", "half",
         _rotate(DEFAULT, dtype=torch.bfloat16), "half", dtypes=("float32",)),
    # CUDA graphs for small batches (pytorch3d's quaternion_invert copies a constant from the host on
    # every call, which a graph cannot capture: its style runs launched directly only)
    Case(f"graph/{DEFAULT}", f"qb.rotate {DEFAULT} into out=, CUDA graph replay", "graph",
         _captured(_rotate(DEFAULT, out=True)), "forward", devices=CUDA, latency=True, sweep=False),
    Case(f"graph/grad-{DEFAULT}", f"qb.rotate {DEFAULT}, forward + backward, CUDA graph replay", "graph",
         _captured(_grad(qb.rotate)), "forward_backward", devices=CUDA, latency=True, sweep=False),
    Case("graph/isaaclab-style", "Isaac-Lab-style quat_apply, CUDA graph replay", "graph",
         _captured(lambda x: lambda q=x.q, v=x.points: isaaclab_quat_apply(q, v)), "forward", devices=CUDA,
         latency=True, sweep=False),
    Case("reference/new-output", "torch.empty_like(points).fill_(0)", "reference",
         lambda x: lambda v=x.points: torch.empty_like(v).fill_(0), None,
         note="the cost of a fresh (N, 3) output alone: allocation, page faults on first write, the write"),
]
# fmt: on
assert len({c.name for c in CASES}) == len(CASES), "case names must be unique"


def select(device: str, only: Sequence[str] | None = None) -> list[Case]:
    """The cases that run on ``device`` and match one of the ``only`` glob patterns (all if None)."""
    return [c for c in CASES if device in c.devices and (not only or any(fnmatch.fnmatchcase(c.name, p) for p in only))]


def by_name(name: str) -> Case:
    return next(c for c in CASES if c.name == name)
