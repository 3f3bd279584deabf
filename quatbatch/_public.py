"""The public functions' machinery: each is written once, for both fronts (torch, numpy).

A public function is a *template* (``@public``) whose first argument is a *front*: the object
that validates arrays of its library, turns Python numbers into arrays, and runs a declared op
(``_op``) on them. A front module binds them (``bind``) into plain functions with the same
signature minus ``front``, and a docstring whose examples speak its library (``{new}`` and
``{array}`` in the templates). The templates live with their ops, one module per concept.

Convention (here and in every Args line): a quaternion is ``(..., 4)``, scalar first,
``(w, x, y, z) = w + i x + j y + k z`` (Hamilton's ``i^2 = j^2 = k^2 = ijk = -1``); points are
``(..., 3)``; rotation is active on column vectors, ``rotate(q, v) == to_matrix(q) @ v``; any
nonzero ``q`` stands for the rotation of ``q/||q||``.
"""

from __future__ import annotations

import functools
import inspect
import numbers
import operator
from collections.abc import Callable
from typing import Any


class Front:
    """What the templates need of an array library; the torch and numpy fronts subclass it.

    Attributes:
        array_type: the library's array class.
        an_array: how errors name it ("a torch.Tensor").
    """

    array_type: type = object
    an_array = "an array"

    def run(self, op, args, out=None):
        """Run a declared op on ``args`` (validated), into ``out`` if given."""
        raise NotImplementedError

    def scalar(self, value: float, like):
        """A 0-d array holding ``value``, of ``like``'s floating dtype (float64 if it has none),
        where ``like`` lives."""
        raise NotImplementedError

    def is_array(self, value) -> bool:
        return isinstance(value, self.array_type)

    def array(self, name: str, value):
        """``value`` if it is an array of this library, else a TypeError naming the argument."""
        if not isinstance(value, self.array_type):
            raise TypeError(f"Expected `{name}` to be {self.an_array}, got {type(value).__name__}.")
        return value

    def concat(self, parts: list, axis: int):
        """``parts`` joined along ``axis`` (torch.cat, numpy.concatenate)."""
        raise NotImplementedError

    def sum_axis(self, x, axis: int):
        """``x`` summed over ``axis`` (negative) by pairwise halving: the same additions, in the
        same order, whichever front runs it, so both fronts' sums agree bit for bit (torch's and
        numpy's own reductions pair their terms differently); log2(N) passes of elementwise
        additions, accurate like any pairwise sum. An empty axis sums to zeros."""
        n = x.shape[axis]
        if n == 0:
            return x.sum(axis)
        lead = (slice(None),) * (x.ndim + axis)
        while n > 1:
            half = n // 2
            pairs = x[lead + (slice(0, half),)] + x[lead + (slice(half, 2 * half),)]
            x = pairs if n % 2 == 0 else self.concat([pairs, x[lead + (slice(2 * half, n),)]], axis)
            n = x.shape[axis]
        return x[lead + (0,)]

    def number(self, name: str, value, like):
        """An array stays (``run`` validates it); a real number (Python's or numpy's) becomes a
        0-d array like ``like``; anything else is a TypeError naming the argument."""
        if isinstance(value, self.array_type):
            return value
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise TypeError(f"Expected `{name}` to be {self.an_array} or a real number, got {type(value).__name__}.")
        return self.scalar(float(value), like)


TEMPLATES: list[Callable] = []


def public(f: Callable) -> Callable:
    """Mark ``f`` (whose first parameter is the front) as a public function."""
    TEMPLATES.append(f)
    return f


def bind(front: Any, module: str, words: dict[str, str]) -> dict[str, Callable]:
    """The public functions for ``front``: plain functions named and documented like the
    templates, living in ``module``; ``words`` fills the docstrings' placeholders."""
    out = {}
    for template in TEMPLATES:

        def make(template=template):
            @functools.wraps(template)
            def function(*args, **kwargs):
                return template(front, *args, **kwargs)

            return function

        f = make()
        sig = inspect.signature(template)
        f.__signature__ = sig.replace(parameters=list(sig.parameters.values())[1:])
        doc = template.__doc__ or ""
        for key, word in words.items():
            doc = doc.replace("{" + key + "}", word)
        f.__doc__ = doc
        f.__module__ = module
        del f.__wrapped__  # help() shows the signature above, not the template's
        out[template.__name__] = f
    return out


def flag(name: str, value) -> bool:
    """A bool argument, or a TypeError naming it."""
    if not isinstance(value, bool):
        raise TypeError(f"Expected `{name}` to be a bool, got {type(value).__name__}.")
    return value


def batch_shape(shape) -> tuple[int, ...]:
    """``shape`` (an int or a sequence of ints, numpy integers included) as a tuple of
    non-negative ints, or a typed error quoting it."""
    items = tuple(shape) if isinstance(shape, (tuple, list)) else (shape,)  # torch.Size is a tuple
    out = []
    for s in items:
        if isinstance(s, bool):
            raise TypeError(f"Expected `shape` to be an int or a tuple of ints, got {shape!r}.")
        try:
            s = operator.index(s)
        except TypeError:
            raise TypeError(f"Expected `shape` to be an int or a tuple of ints, got {shape!r}.") from None
        if s < 0:
            raise ValueError(f"Expected `shape` to be non-negative ints, got {shape!r}.")
        out.append(s)
    return tuple(out)
