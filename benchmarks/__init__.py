"""quatbatch's benchmark, ``python -m benchmarks`` from the repository root: ``run.py`` measures the cases
of ``cases.py`` into a JSON document (``report.py``), from which alone ``render.py`` writes the report (its
prose in ``report_template.md``) and plots. It imports quatbatch's public API and its ``@wp.func``
formulas; nothing in the library imports it.
"""
