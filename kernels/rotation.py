"""The note's three ways to rotate a vector by a quaternion, and their gradients.

Every form treats a nonzero q as the rotation of q/||q|| (the "normalising" forms); the
``_unit`` forms are the note's shortcuts that hold only for ||q|| = 1 (q^-1 = q*, the
1 - 2y^2 - 2z^2 matrix). On a nonzero q all three normalising forms compute the same function; on
the zero quaternion they give NaN.

The frame rotation q^-1 v q of the note is never written separately: it equals the active
rotation by q* (because (q*)^-1 = q/||q||^2, q* v (q*)^-1 = q^-1 v q), so ``point_rotation``
applies these forms to ``conjugate(q)``.

Gradients (hand-written, used by the backward kernels; derivations in the docstrings):
with v' = f(q, v) and g = dL/dv', the point gradient is dL/dv = R^T g, which is the same form
applied with q* (``apply(conjugate(q), g)``); the quaternion gradients follow.
"""

from typing import Any

import warp as wp

from .elementary import sin_cos
from .quaternion import (
    conjugate,
    hamilton_product,
    inverse,
    nan_unless,
    norm_squared,
    pure,
    unit_or_x,
    vector_part,
)


@wp.func
def sandwich(q: Any, v: Any, q_right: Any):
    """The vector part of q (0 + v) q_right: the note's r q r^-1 with the right factor given."""
    return vector_part(hamilton_product(hamilton_product(q, pure(v)), q_right))


@wp.func
def rotate_sandwich(q: Any, v: Any):
    """The note's q' = r q r^-1 with the true inverse r^-1 = r*/|r|."""
    return sandwich(q, v, inverse(q))


@wp.func
def rotate_sandwich_unit(q: Any, v: Any):
    """r q r* : the sandwich with the unit shortcut r^-1 = r* (wrong unless ||q|| = 1)."""
    return sandwich(q, v, conjugate(q))


@wp.func
def rotate_rodrigues_unit(q: Any, v: Any):
    """The note's vector expansion of r q r* for q0 = 0, with q = (w, u):
    (w^2 - u.u) v + 2 w (u ^ v) + 2 (u.v) u. Equals r q r* for any q, so ||q||^2 R v."""
    w = q[0]
    u = vector_part(q)
    two = type(w)(2.0)
    return (w * w - wp.dot(u, u)) * v + (two * w) * wp.cross(u, v) + (two * wp.dot(u, v)) * u


@wp.func
def rotate_rodrigues(q: Any, v: Any):
    """The vector expansion divided by ||q||^2: the rotation of q/||q|| without trigonometry."""
    return rotate_rodrigues_unit(q, v) * (type(q[0])(1.0) / norm_squared(q))


@wp.func
def quat_to_matrix(q: Any):
    """The note's first matrix form divided by the squared norm: the rotation matrix of q/||q||."""
    w = q[0]
    x = q[1]
    y = q[2]
    z = q[3]
    two = type(w)(2.0)
    s = type(w)(1.0) / norm_squared(q)
    return wp.matrix(
        (w * w + x * x - y * y - z * z) * s, two * (x * y - w * z) * s, two * (x * z + w * y) * s,
        two * (x * y + w * z) * s, (w * w - x * x + y * y - z * z) * s, two * (y * z - w * x) * s,
        two * (x * z - w * y) * s, two * (y * z + w * x) * s, (w * w - x * x - y * y + z * z) * s,
        shape=(3, 3),
    )  # fmt: skip


@wp.func
def quat_to_matrix_unit(q: Any):
    """The note's second matrix form, 1 - 2y^2 - 2z^2 on the diagonal (wrong unless ||q|| = 1)."""
    w = q[0]
    x = q[1]
    y = q[2]
    z = q[3]
    one = type(w)(1.0)
    two = type(w)(2.0)
    return wp.matrix(
        one - two * (y * y + z * z), two * (x * y - w * z), two * (x * z + w * y),
        two * (x * y + w * z), one - two * (x * x + z * z), two * (y * z - w * x),
        two * (x * z - w * y), two * (y * z + w * x), one - two * (x * x + y * y),
        shape=(3, 3),
    )  # fmt: skip


@wp.func
def rotate_matrix(q: Any, v: Any):
    """R(q) v with the normalising matrix: the note's matrix form."""
    return quat_to_matrix(q) @ v


@wp.func
def rotate_matrix_unit(q: Any, v: Any):
    """R(q) v with the unit-only matrix."""
    return quat_to_matrix_unit(q) @ v


@wp.func
def matrix_vector(m: Any, v: Any):
    """m v: applying a matrix the caller already built (the matrix form with R precomputed)."""
    return m @ v


@wp.func
def rotate_axis_angle(axis: Any, angle: Any, v: Any):
    """The note's closing form, straight from an axis and an angle, with n = axis/|axis|:
    cos(t) v + sin(t) (n ^ v) + (1 - cos t)(n . v) n.
    A zero angle gives v whatever the axis (a zero axis included: it stands for the x axis there,
    so the derivative in the angle is the finite x ^ v); a zero axis with a nonzero angle gives
    NaN. Selects and polynomial sines (``elementary``): a CPU loop of it vectorises."""
    n, nonzero = unit_or_x(axis)
    s, c = sin_cos(angle)
    moved = c * v + s * wp.cross(n, v) + ((type(angle)(1.0) - c) * wp.dot(n, v)) * n
    return moved * nan_unless(nonzero or angle == type(angle)(0.0), angle)


# ---------------------------------------------------------------------------------------------
# Quaternion (and matrix) gradients of the forms above, for the hand-written backward kernels.
# Each takes (op, v, g, gv) with g = dL/dv' and gv = dL/dv = R^T g already computed, and returns
# dL/d(op). Kernels that rotate by conjugate(q) conjugate this result (conjugation is linear).
# ---------------------------------------------------------------------------------------------


@wp.func
def normalising_rotation_grad(q: Any, v: Any, g: Any, gv: Any):
    """dL/dq for v' = R(q/||q||) v, any of the three normalising forms.

    From d(q v q^-1) = [dq q^-1, v'] = 2 vec(dq q^-1) ^ v', the gradient is
    (0, 2 v' ^ g) q / ||q||^2, and since v' ^ g = R (v ^ gv) and (0, R c) q = q (0, c),
    dL/dq = q (0, 2 v ^ gv) / ||q||^2. It is orthogonal to q exactly as a formula (the loss
    does not depend on |q|), so raw 4-vectors train without renormalising."""
    two = type(q[0])(2.0)
    return hamilton_product(q, pure(two * wp.cross(v, gv))) * (type(q[0])(1.0) / norm_squared(q))


@wp.func
def sandwich_unit_grad(q: Any, v: Any, g: Any, gv: Any):
    """dL/dq for v' = q v q* (the unit sandwich and the unit vector form):
    d(q v q*) = dq v q* + q v dq*, whose adjoint is -2 g q v (Hamilton products of the pure
    quaternions g, v with q)."""
    minus_two = type(q[0])(-2.0)
    return minus_two * hamilton_product(hamilton_product(pure(g), q), pure(v))


@wp.func
def matrix_unit_grad(q: Any, v: Any, g: Any, gv: Any):
    """dL/dq for v' = R_unit(q) v, where R_unit = I + 2w[u]x + 2[u]x^2 exactly as polynomials:
    v' = v + 2w (u ^ v) + 2 u ^ (u ^ v). Differentiating g . v':
    dL/dw = 2 g . (u ^ v), dL/du = 2w (v ^ g) + 2 (g (u.v) + v (g.u) - 2 u (g.v))."""
    w = q[0]
    u = vector_part(q)
    two = type(w)(2.0)
    grad_w = two * wp.dot(g, wp.cross(u, v))
    grad_u = (two * w) * wp.cross(v, g) + two * (wp.dot(u, v) * g + wp.dot(g, u) * v - two * wp.dot(g, v) * u)
    return wp.vector(grad_w, grad_u[0], grad_u[1], grad_u[2])


@wp.func
def matrix_vector_grad(m: Any, v: Any, g: Any, gv: Any):
    """dL/dm for v' = m v: the outer product g v^T."""
    return wp.outer(g, v)


@wp.func
def quat_to_matrix_vjp(q: Any, gm: Any):
    """dL/dq for R = R(q/||q||): R's column j is the rotation of e_j, so summing the point
    gradient q (0, 2 e_j ^ (R^T g_j)) / ||q||^2 over the columns g_j of dL/dR gives
    q (0, 2 c) / ||q||^2 with c the axial vector of W - W^T, W = R^T dL/dR."""
    w = wp.transpose(quat_to_matrix(q)) @ gm
    c = wp.vector(w[2, 1] - w[1, 2], w[0, 2] - w[2, 0], w[1, 0] - w[0, 1])
    return hamilton_product(q, pure(type(q[0])(2.0) * c)) * (type(q[0])(1.0) / norm_squared(q))


@wp.func
def quat_to_matrix_unit_vjp(q: Any, gm: Any):
    """dL/dq for R_unit(q) = I + 2w[u]x + 2[u]x^2: ``matrix_unit_grad`` summed over the columns
    (v = e_j, g = column j of G = dL/dR), in closed form with c the axial vector of G - G^T:
    dL/dw = 2 u.c, dL/du = 2w c + 2 (G u + G^T u - 2 tr(G) u)."""
    w = q[0]
    u = vector_part(q)
    two = type(w)(2.0)
    c = wp.vector(gm[2, 1] - gm[1, 2], gm[0, 2] - gm[2, 0], gm[1, 0] - gm[0, 1])
    grad_u = (two * w) * c + two * (gm @ u + wp.transpose(gm) @ u - (two * wp.trace(gm)) * u)
    return wp.vector(two * wp.dot(u, c), grad_u[0], grad_u[1], grad_u[2])


@wp.func
def matrix_vector_vjp(m: Any, v: Any, g: Any):
    """v' = m v: dL/dm = g v^T, dL/dv = m^T g."""
    return wp.outer(g, v), wp.transpose(m) @ g


def point_rotation(apply, operator_grad, frame: bool):
    """The ``(forward, vjp)`` pair of a quaternion form ``apply(q, v)`` with its quaternion
    gradient ``operator_grad(q, v, g, gv)``: the active rotation q v q^-1, or (``frame``) the
    frame rotation q^-1 v q, which is the active rotation by q*.

    The point gradient is R^T g, the same form applied with the inverse rotation (for the unit
    shortcuts too: R_unit(q*) = R_unit(q)^T as polynomials); the frame form's quaternion gradient
    is the conjugate of the active form's at q* (conjugation is linear and symmetric)."""
    if frame:

        @wp.func
        def forward(q: Any, v: Any):
            return apply(conjugate(q), v)

        @wp.func
        def vjp(q: Any, v: Any, g: Any):
            gv = apply(q, g)
            return conjugate(operator_grad(conjugate(q), v, g, gv)), gv

        return forward, vjp

    @wp.func
    def forward(q: Any, v: Any):
        return apply(q, v)

    @wp.func
    def vjp(q: Any, v: Any, g: Any):
        gv = apply(conjugate(q), g)
        return operator_grad(q, v, g, gv), gv

    return forward, vjp


#: the note's three forms, normalising and unit-only: name -> (apply, quaternion gradient)
FORMS = {
    ("sandwich", False): (rotate_sandwich, normalising_rotation_grad),
    ("rodrigues", False): (rotate_rodrigues, normalising_rotation_grad),
    ("matrix", False): (rotate_matrix, normalising_rotation_grad),
    ("sandwich", True): (rotate_sandwich_unit, sandwich_unit_grad),
    ("rodrigues", True): (rotate_rodrigues_unit, sandwich_unit_grad),
    ("matrix", True): (rotate_matrix_unit, matrix_unit_grad),
}
