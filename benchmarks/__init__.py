"""quatbatch's benchmark, ``python -m benchmarks``: ``run.py`` measures the cases of ``cases.py`` into a JSON
document (``report.py``), from which alone ``render.py`` writes the report and plots. It uses quatbatch's
public API and its ``@wp.func`` formulas; nothing in the library imports it."""
