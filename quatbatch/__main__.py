"""``python -m quatbatch``: the same as the ``quatbatch`` command."""

from .cli import console

console()
