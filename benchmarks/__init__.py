"""quatbatch's benchmark package: ``python -m benchmarks`` from the repository root.

It measures the note's three rotation forms (and ``rotate_axis_angle``, and the matrix form with
the matrix built beforehand) beside the peers a user would pick instead and beside the memory
floor, then writes a report a reader can trust at a glance. One module per job:

* ``config``: the run's settings (sizes, dtypes, repeats) and their defaults per device;
* ``inputs``: the prepared input arrays of one size (allocated once, timed many times);
* ``peers``: the other libraries' ways of doing the same work, and plain-torch re-implementations;
* ``warp_kernels``: the Warp kernels the benchmark needs itself (Warp's built-in ``quat_rotate``
  per point; the drift chains);
* ``cases``: the registry of measured cases, each a callable built on prepared inputs;
* ``floor``: the bytes each case must move, and the copy that moves them (the memory floor);
* ``timing``: clocks (``perf_counter`` on the CPU, CUDA events on a GPU) and the sampling loop;
* ``flops``: arithmetic counts per rotated vector, by evaluating the library's own ``@wp.func``
  formulas on counting symbols;
* ``accuracy``: errors against an extended-precision reference, and the drift experiment;
* ``machine``: what the run ran on, and which commit;
* ``targets``: the issue's speed targets evaluated on the measurements (pass/fail);
* ``run``: the orchestration; ``report``: the JSON schema and the files written; ``markdown``:
  the report's text, rendered from the JSON alone; ``plots``: the PNGs.

Layering: this package imports ``quatbatch`` (public API) and the ``@wp.func`` formulas of
``quatbatch.kernels``; nothing in the library imports it.
"""
