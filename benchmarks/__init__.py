"""quatbatch's benchmark: ``python -m benchmarks`` from the repository root (see ``__main__.py``).

The JSON is the product (``report.py``): ``run.py`` measures the cases of ``cases.py`` (each one row:
its callable, its memory traffic and so its copy floor) with the clocks of ``timing.py``, adds the
FLOP counts of ``flops.py``, the accuracy and drift of ``accuracy.py``, the machine (``machine.py``)
and the targets of ``targets.py`` (one row each); ``render.py`` writes the report and plots from the
JSON alone. ``endtoend.py`` runs the command line against PCL. This package imports quatbatch's
public API and its ``@wp.func`` formulas; nothing in the library imports it.
"""
