"""The measured cases, their memory traffic and their inputs, as data tables.

A case's ``build(inputs)`` does every conversion outside the timed region and returns the timed call; its
traffic, what it must move per point (``"reads > writes"`` per pass with each operand's scalars:
``"q4 v3 > out3"`` is 40 B in float32), sets its **floor**, a plain torch copy of the same bytes over the same
working set. Efficiency = floor time / case time. The "re-impl." peers are plain-torch re-implementations after
the libraries' public code (pytorch3d needs a matching compiled build, Isaac Lab needs Isaac Sim; its
``torch.jit.script`` does not fuse on the CPU, so it runs plain here).
"""

from __future__ import annotations

import fnmatch
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property, partial

import torch
import warp as wp

import quatbatch as qb
from quatbatch._rotation import library_kernel
from quatbatch._runtime import ensure_init

from . import warp_kernels as wk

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
    "frames": "quatbatch, frame ops (composition, conversion)",
    "frames-peer": "peers, frame ops",
    "poses": "quatbatch, rigid transforms",
    "poses-peer": "peers, rigid transforms",
    "interp": "quatbatch, interpolation, averaging, conversions",
    "interp-peer": "peers, interpolation, averaging, conversions",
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
    "q>q": ("q4 > out4", 1.0),
    "q>R": ("q4 > R9", 1.0),
    "R>q": ("R9 > q4", 1.0),
    "q>aa": ("q4 > axis3 angle1", 1.0),
    "aa>q": ("axis3 angle1 > q4", 1.0),
    "q>e": ("q4 > e3", 1.0),
    "e>q": ("e3 > q4", 1.0),
    "pose": ("q4 t3 v3 > out3", 1.0),
    "homogeneous": ("T16 v3 > out3", 1.0),
    "homogeneous_built": ("q4 t3 > T16; T16 v3 > out3", 1.0),
    "dual": ("dq8 v3 > out3", 1.0),
    "interp": ("q4 r4 s1 > out4", 1.0),
    "mean": ("q4 > m0.5", 1.0),  # sets of 8 quaternions, one mean each
    "align": ("a3 b3 > q0.5", 1.0),
}


def traffic(key: str) -> dict:
    """``TRAFFIC[key]`` as JSON: ``passes`` [[read, written] scalars per point], ``working_set`` (distinct ones)."""
    spec, scale = TRAFFIC[key]
    passes, seen = [], {}
    for p in spec.split(";"):
        sides = [[(name, float(k)) for name, k in re.findall(r"([A-Za-z]+)([\d.]+)", side)] for side in p.split(">")]
        seen.update(x for side in sides for x in side)
        passes.append([scale * sum(c for _, c in side) for side in sides])
    return {"spec": spec, "scale": scale, "passes": passes, "working_set": scale * sum(seen.values())}


def bytes_per_point(t: dict, itemsize: int) -> int:
    return round(sum(r + w for r, w in t["passes"]) * itemsize)


def floor_callable(t: dict, n: int, dtype: torch.dtype, device) -> Callable[[], object]:
    """One ``dst.copy_(src)`` per pass, each moving half the pass's scalars one way (so source plus
    destination span the case's working set); buffers allocated and touched here, untimed. The
    source holds ones: a copy's speed does not depend on the values, and ``torch.rand`` of every
    floor's buffers, rebuilt each pass, was nearly a quarter of the default run."""
    sizes = [max(1, round(n * (r + w) / 2)) for r, w in t["passes"]]
    pairs = [(torch.ones(m, dtype=dtype, device=device), torch.zeros(m, dtype=dtype, device=device)) for m in sizes]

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
    q_other_xyzw = cached_property(lambda s: qb.wxyz_to_xyzw(s.q_other).contiguous())
    axis = cached_property(lambda s: s.axis_angle[0])
    angle = cached_property(lambda s: s.axis_angle[1])
    rotvec = cached_property(lambda s: qb.to_rotvec(s.q))
    zxz = cached_property(lambda s: qb.to_euler_zxz(s.q))
    phi = cached_property(lambda s: s.zxz[:, 0].contiguous())
    theta = cached_property(lambda s: s.zxz[:, 1].contiguous())
    psi = cached_property(lambda s: s.zxz[:, 2].contiguous())
    xyz = cached_property(lambda s: qb.to_euler(s.q, "xyz"))
    t = cached_property(lambda s: torch.randn(s.n, 3, dtype=s.dtype, generator=s._g).to(s.device))
    t_shared = cached_property(lambda s: torch.randn(3, dtype=s.dtype, generator=s._g).to(s.device))
    poses = cached_property(lambda s: qb.pose_to_matrix(s.q, s.t))
    pose_shared = cached_property(lambda s: qb.pose_to_matrix(s.q_shared, s.t_shared))
    dual = cached_property(lambda s: qb.to_dual_quaternion(s.q, s.t))
    warp_poses = cached_property(lambda s: qb.to_warp_transform(s.q, s.t))  # (p, q xyzw): wp.transform's layout
    fraction = cached_property(lambda s: torch.rand(s.n, dtype=s.dtype, generator=s._g).to(s.device))
    sets = cached_property(lambda s: s.q.reshape(-1, 8, 4))  # N/8 sets of 8 (N is a multiple of 8)
    source_sets = cached_property(lambda s: s.points.reshape(-1, 8, 3))
    target_sets = cached_property(lambda s: qb.rotate(s.q_shared, s.points).reshape(-1, 8, 3))

    def get(self, name: str):
        """An input by name; ``"name!"`` for its numpy copy (SciPy's peers), ``"name@xyzw"`` where
        the name is a quaternion in Warp's, roma's and SciPy's order."""
        if name.endswith("!"):
            return self.get(name[:-1]).cpu().numpy()
        return getattr(self, name.replace("@xyzw", "_xyzw"))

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


def pytorch3d_quaternion_to_matrix(q):
    """Re-implementation of pytorch3d's ``quaternion_to_matrix`` (two_s = 2 / |q|^2)."""
    r, i, j, k = torch.unbind(q, -1)
    s = 2.0 / (q * q).sum(-1)
    # fmt: off
    m = (1 - s * (j * j + k * k), s * (i * j - k * r), s * (i * k + j * r),
         s * (i * j + k * r), 1 - s * (i * i + k * k), s * (j * k - i * r),
         s * (i * k - j * r), s * (j * k + i * r), 1 - s * (i * i + j * j))
    # fmt: on
    return torch.stack(m, -1).reshape(q.shape[:-1] + (3, 3))


def pytorch3d_transform_points(matrix, points):
    """pytorch3d's ``Transform3d.transform_points`` on column-vector 4x4s: pad with ones, multiply."""
    ones = points.new_ones(points.shape[:-1] + (1,))
    return (matrix @ torch.cat((points, ones), -1)[..., None])[..., :3, 0]


def torch_slerp(q0, q1, s):
    """The textbook slerp in plain torch (roma's ``unitquat_slerp`` takes one step list for all pairs)."""
    d = (q0 * q1).sum(-1, keepdim=True)
    q1, d = torch.where(d < 0, -q1, q1), d.abs().clamp(max=1.0)
    theta, s = torch.acos(d), s[..., None]
    w0, w1 = torch.sin((1 - s) * theta), torch.sin(s * theta)
    return (w0 * q0 + w1 * q1) / torch.sin(theta).clamp_min(1e-12)


def _scipy_multiply(x):
    """SciPy's product of two rotations from numpy quaternions (SciPy, an optional peer, imported when built)."""
    from scipy.spatial.transform import Rotation

    p, q = x.get("q_other!"), x.get("q!")
    return lambda: (Rotation.from_quat(p, scalar_first=True) * Rotation.from_quat(q, scalar_first=True)).as_quat()


def _scipy_rigid_apply(x):
    """SciPy's ``RigidTransform.apply`` of numpy (q, t) to numpy points, the transform built in the timed call."""
    from scipy.spatial.transform import RigidTransform, Rotation

    q, t, v = x.get("q!"), x.get("t!"), x.get("points!")
    return lambda: RigidTransform.from_components(t, Rotation.from_quat(q, scalar_first=True)).apply(v)


def _call(fn, *names, out=False, **kw):
    """``fn(*inputs, **kw)`` on the named inputs (``Inputs.get``); ``out=True``: into outputs allocated once."""

    def build(x):
        args = [x.get(a) for a in names]
        if not out:
            return lambda: fn(*args, **kw)
        r = fn(*args, **kw)
        o = tuple(map(torch.zeros_like, r)) if isinstance(r, tuple) else torch.zeros_like(r)
        return lambda: fn(*args, **kw, out=o)

    return build


def _roma(name: str, *inputs: str, seq: str | None = None, **kw):
    """(label, build) of ``roma.name`` on the named inputs (q in roma's xyzw order if none), an Euler ``seq``
    first; roma, an optional peer, is imported when the case is built."""

    def build(x):
        import roma

        f = getattr(roma, name)
        return _call(partial(f, seq) if seq else f, *inputs or ("q@xyzw",), **kw)(x)

    return f"roma.{name}", build


def _scipy(method: str, name: str = "q", seq: str | None = None):
    """(label, build) of SciPy's ``Rotation.method`` on a numpy copy of the input ``name``, an Euler ``seq``
    first; SciPy, an optional peer, is imported when the case is built. An ``as_*`` method converts from
    ``Rotation.from_quat(q)``, any other builds a ``Rotation`` and returns ``.as_quat()``."""

    def build(x):
        from scipy.spatial.transform import Rotation

        a, f, first = x.get(name + "!"), getattr(Rotation, method), (seq,) if seq else ()
        if method.startswith("as_"):
            return lambda: f(Rotation.from_quat(a, scalar_first=True), *first)
        return lambda: f(*first, a).as_quat()

    return f"SciPy Rotation.{method}", build


def _warp(kernel: str, *names: str):
    """A plain Warp kernel of ``warp_kernels`` over the named inputs in Warp's own types (xyzw
    ``wp.quat``, ``wp.transform``, ``wp.vec3``; wrapped once), one point per thread; each call
    allocates its ``(N, 3)`` output with torch and launches once, on torch's stream on CUDA."""

    def build(x):
        scalar = wp.float64 if x.dtype == torch.float64 else wp.float32
        wp.init()
        device = wp.device_from_torch(x.points.device)  # an indexed device ("cuda:0"), as Warp needs
        stream = wp.stream_from_torch(torch.cuda.current_stream(x.device)) if x.device.type == "cuda" else None
        ins = [wp.from_torch(x.get(a), dtype=wk.WARP_TYPES[a][scalar], requires_grad=False) for a in names]

        def call():
            out = torch.empty_like(x.points)
            oa = wp.from_torch(out, dtype=wk.VEC3[scalar], requires_grad=False)
            wp.launch(getattr(wk, kernel), dim=x.n, inputs=[*ins, oa], device=device, stream=stream, record_tape=False)
            return out

        return call

    return build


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
    """One launch on one thread of the library's ``rotate_rodrigues`` compiled as ``variant`` (``CODEGEN``)."""

    def build(x):
        ensure_init()
        out = torch.empty_like(x.points).fill_(0)
        s = wp.float64 if x.dtype == torch.float64 else wp.float32
        flat = [wp.from_torch(t.reshape(-1), dtype=s, requires_grad=False) for t in (x.q, x.points, out)]
        if variant == "vec-typed":
            typed = [wp.from_torch(t, dtype=d[s]) for t, d in zip((x.q, x.points, out), (wk.VEC4, wk.VEC3, wk.VEC3))]
            kernel, dim, args = wk.rodrigues_vec_typed, x.n, typed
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
    """One measured thing: ``name`` ``group/what`` (``--only`` matches it), ``group`` its table and plot panel
    in the report. ``tier="slow"``: only up to ``Config.slow_max_n`` and at the reference size; ``latency``: also
    in the small-batch suite; ``sweep=False``: only there; ``dtypes``: the block dtypes it runs in (None: all);
    ``reference``: what its output equals for the accuracy table (``per_point``, ``shared``, ``axis_angle``;
    None: not rotated points)."""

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


#: the frame, pose and interpolation ops by group: {name: (inputs, traffic, keywords, {peer: (label, build)})},
#: inputs by ``Inputs.get`` name; each op gets a case, an out= case and its peers' cases, all also in the
#: small-batch suite: the frame and interpolation ops in float32 at 1e6 and the reference size (their peers at
#: 1e6 only), the rigid transforms (and their peers but SciPy's, seconds per call at 4e6) at every size and dtype
# fmt: off
OPS = {
    "frames": {
        "multiply": (("q_other", "q"), "compose_quaternion", {}, {
            "roma": _roma("quat_product", "q_other@xyzw", "q@xyzw"),
            "pytorch3d-style": ("pytorch3d-style quaternion_raw_multiply (re-impl.)", _call(_hamilton, "q_other", "q")),
            "scipy": ("SciPy Rotation.__mul__", _scipy_multiply)}),
        "conjugate": (("q",), "q>q", {}, {"roma": _roma("quat_conjugation"), "torch-cat": (
            "torch.cat((w, -xyz))", _call(lambda q: torch.cat((q[..., :1], -q[..., 1:]), -1), "q"))}),
        "inverse": (("q",), "q>q", {}, {"roma": _roma("quat_inverse"), "isaaclab-style": (
            "Isaac-Lab-style quat_inv (re-impl.)",
            _call(lambda q: torch.cat((q[..., :1], -q[..., 1:]), -1) / (q * q).sum(-1, keepdim=True).clamp_min(1e-9),
                  "q"))}),
        "normalize": (("q",), "q>q", {}, {"roma": _roma("quat_normalize"), "F.normalize": (
            "torch.nn.functional.normalize", _call(lambda q: torch.nn.functional.normalize(q, dim=-1), "q"))}),
        "to_matrix": (("q",), "q>R", {}, {"roma": _roma("unitquat_to_rotmat"), "pytorch3d-style": (
            "pytorch3d-style quaternion_to_matrix (re-impl.)", _call(pytorch3d_quaternion_to_matrix, "q")),
            "scipy": _scipy("as_matrix")}),
        "from_matrix": (("matrices",), "R>q", {}, {
            "roma": _roma("rotmat_to_unitquat", "matrices"), "scipy": _scipy("from_matrix", "matrices")}),
        "to_axis_angle": (("q",), "q>aa", {}, {"roma": _roma("unitquat_to_rotvec"), "scipy": _scipy("as_rotvec")}),
        "from_axis_angle": (("axis", "angle"), "aa>q", {}, {
            "roma": _roma("rotvec_to_unitquat", "rotvec"), "scipy": _scipy("from_rotvec", "rotvec")}),
        "from_euler_zxz": (("phi", "theta", "psi"), "e>q", {}, {
            "roma": _roma("euler_to_unitquat", "zxz", seq="zxz"), "scipy": _scipy("from_euler", "zxz", seq="zxz")}),
        "to_euler_zxz": (("q",), "q>e", {}, {
            "roma": _roma("unitquat_to_euler", seq="zxz"), "scipy": _scipy("as_euler", seq="zxz")}),
        "apply_matrix": (("matrices", "points"), "matrix", {}, {}),
    },
    "poses": {
        "transform": (("q", "t", "points"), "pose", {}, {
            "4x4-pytorch3d-style": ("plain-torch 4x4 product, points padded (pytorch3d style)",
                                    _call(pytorch3d_transform_points, "poses", "points")),
            "isaaclab-style": ("Isaac-Lab-style quat_apply + t (re-impl.)",
                               _call(lambda q, t, v: isaaclab_quat_apply(q, v) + t, "q", "t", "points")),
            "warp-transform_point": ("Warp kernel, wp.transform_point per point",
                                     _warp("warp_transform_point", "warp_poses", "points")),
            "scipy": ("SciPy RigidTransform.apply", _scipy_rigid_apply)}),
        "apply_homogeneous": (("poses", "points"), "homogeneous", {}, {}),
        "dual_quaternion_transform": (("dual", "points"), "dual", {}, {}),
    },
    "interp": {
        "slerp": (("q", "q_other", "fraction"), "interp", {}, {
            "torch": ("plain-torch slerp (textbook formula)", _call(torch_slerp, "q", "q_other", "fraction"))}),
        "nlerp": (("q", "q_other", "fraction"), "interp", {}, {}),
        "from_euler": (("xyz",), "e>q", {"seq": "xyz"}, {
            "roma": _roma("euler_to_unitquat", "xyz", seq="xyz"), "scipy": _scipy("from_euler", "xyz", seq="xyz")}),
        "to_euler": (("q",), "q>e", {"seq": "xyz"}, {
            "roma": _roma("unitquat_to_euler", seq="xyz"), "scipy": _scipy("as_euler", seq="xyz")}),
        "from_rotvec": (("rotvec",), "e>q", {}, {
            "roma": _roma("rotvec_to_unitquat", "rotvec"), "scipy": _scipy("from_rotvec", "rotvec")}),
        "to_rotvec": (("q",), "q>e", {}, {"roma": _roma("unitquat_to_rotvec"), "scipy": _scipy("as_rotvec")}),
        "mean": (("sets",), "mean", {}, {"torch-eigh": (  # Markley's mean: the top eigenvector of sum q q^T
            "plain-torch eigh of sum q q^T",
            _call(lambda s: torch.linalg.eigh((s[..., :, None] * s[..., None, :]).sum(-3))[1][..., -1], "sets"))}),
        "align": (("source_sets", "target_sets"), "align", {}, {
            "roma": _roma("rigid_vectors_registration", "source_sets", "target_sets")}),
    },
}
CPU, CUDA, PP = ("cpu",), ("cuda",), "per_point"


def _op_cases():
    for group, ops in OPS.items():
        tier, dtypes = ("all", None) if group == "poses" else ("ops", ("float32",))
        for name, (ins, traffic, kw, peers) in ops.items():
            for out in (False, True):
                yield Case(f"{group}/{name}" + "+out" * out, f"qb.{name}" + " into out=" * out, group,
                           _call(getattr(qb, name), *ins, out=out, **kw), traffic, tier, latency=True, dtypes=dtypes)
            for peer, (label, build) in peers.items():  # SciPy's on the CPU only, in the poses up to slow_max_n
                numpy_peer = peer == "scipy"
                yield Case(f"{group}-peer/{name}-{peer}", label, f"{group}-peer", build, traffic,
                           "upto" if numpy_peer and tier == "all" else tier.replace("ops", "ops-peer"),
                           CPU if numpy_peer else ("cpu", "cuda"), latency=True, dtypes=dtypes)


_REIMPL = "a plain-torch re-implementation of {}, not {} itself"
_POSE = {"tier": "all", "dtypes": None}
CODEGEN = {
    "library": "quatbatch's kernel: flat arrays, bare thread index (1 thread)",
    "start-offset": "the same with start + wp.tid() (1 thread)",
    "blocked-8": "8 points per thread, unrolled with wp.static (1 thread)",
    "vec-typed": "vec4/vec3 arrays, one point per thread (1 thread)",
}
CASES = [
    *(Case(f"rotate/{m}" + "+unit" * u, f"qb.rotate {m}" + ", assume_unit" * u, "form", _rotate(m, u), "forward",
           latency=not u, reference=PP) for m in METHODS for u in (False, True)),
    Case("apply_matrix", "qb.apply_matrix, R precomputed", "form", _call(qb.apply_matrix, "matrices", "points"),
         "matrix", reference=PP, note="R is built by qb.to_matrix outside the timed region; it moves 9 scalars per "
         "point where a quaternion moves 4"),
    Case("rotate_axis_angle", "qb.rotate_axis_angle", "form", _call(qb.rotate_axis_angle, "axis", "angle", "points"),
         "forward", reference="axis_angle",
         note="axis (3) and angle (1) read in place of the quaternion (4): the forward bytes"),
    Case("peer/roma", "roma.quat_action", "peer", _roma("quat_action", "q@xyzw", "points", is_normalized=True)[1],
         "forward", "slow", latency=True, reference=PP),
    Case("peer/pytorch3d-style", "pytorch3d-style quaternion_apply (re-impl.)", "peer",
         _call(pytorch3d_quaternion_apply, "q", "points"), "forward", "slow", latency=True, reference=PP,
         note=_REIMPL.format("pytorch3d's quaternion_apply", "pytorch3d")),
    Case("peer/isaaclab-style", "Isaac-Lab-style quat_apply (re-impl.)", "peer",
         _call(isaaclab_quat_apply, "q", "points"), "forward", "slow", latency=True, reference=PP,
         note=_REIMPL.format("Isaac Lab's quat_apply", "Isaac Lab")),
    Case("peer/scipy", "SciPy Rotation.apply", "peer", _call(lambda r, v: r.apply(v), "scipy_rotation", "points!"),
         "forward", "slow", CPU, latency=True, reference=PP,
         note="numpy arrays in and out; SciPy computes in float64 whatever the input dtype"),
    Case("peer/einsum", "torch.einsum with R precomputed", "peer",
         lambda x: lambda m=x.matrices, v=x.points: torch.einsum("nij,nj->ni", m, v), "matrix", "slow", latency=True,
         reference=PP, note="R built outside the timed region, like apply_matrix"),
    Case("peer/warp-quat_rotate", "Warp kernel, wp.quat_rotate per point", "peer",
         _warp("warp_quat_rotate", "q@xyzw", "points"), "forward", latency=True, reference=PP,
         note="a plain Warp kernel: xyzw wp.quat arrays, one serial CPU launch, output allocated by torch per call"),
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
           _grad(lambda q, v, m=m: qb.rotate(q, v, method=m)), "forward_backward", latency=m == DEFAULT)
      for m in METHODS),
    Case("grad-peer/isaaclab-style", "Isaac-Lab-style quat_apply, forward + backward", "grad-peer",
         _grad(isaaclab_quat_apply), "forward_backward", "slow", latency=True),
    Case(f"threads/{DEFAULT}@1", f"qb.rotate {DEFAULT}, 1 thread", "threads", _one_thread, "forward", devices=CPU),
    *(Case(f"codegen/{k}", label, "codegen", _codegen(k), "forward", devices=CPU, note=(
        "one launch on one thread, output allocated beforehand: only the generated loop differs" * (k == "library")))
      for k, label in CODEGEN.items()),
    Case("compose/quaternion", "qb.multiply (quaternion product)", "compose", _call(qb.multiply, "q_other", "q"),
         "compose_quaternion", "slow"),
    Case("compose/matrix", "torch.matmul (3x3 matrix product)", "compose",
         _call(torch.matmul, "matrices_other", "matrices"), "compose_matrix", "slow"),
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
         _captured(_call(isaaclab_quat_apply, "q", "points")), "forward", devices=CUDA, latency=True, sweep=False),
    *_op_cases(),
    *(Case(f"poses/transform-{m}+out", f"qb.transform {m} into out=", "poses",
           _call(qb.transform, "q", "t", "points", out=True, method=m), "pose", **_POSE)
      for m in METHODS if m != DEFAULT),
    Case("poses/transform-shared+out", "qb.transform, one shared pose, into out=", "poses",
         _call(qb.transform, "q_shared", "t_shared", "points", out=True), "shared", **_POSE),
    Case("poses-peer/transform-shared-4x4", "plain-torch 4x4 product, one shared pose (pytorch3d style)", "poses-peer",
         _call(pytorch3d_transform_points, "pose_shared", "points"), "shared", **_POSE),
    Case("frames/from_matrix-valid+out", "qb.from_matrix(assume_valid=True) into out=", "frames",
         _call(qb.from_matrix, "matrices", out=True, assume_valid=True), "R>q", "ops", dtypes=("float32",)),
    Case("poses/apply_homogeneous-built", "qb.apply_homogeneous(qb.pose_to_matrix(q, t), points)", "poses",
         lambda x: lambda q=x.q, t=x.t, v=x.points: qb.apply_homogeneous(qb.pose_to_matrix(q, t), v),
         "homogeneous_built", **_POSE),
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
