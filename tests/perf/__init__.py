"""Benchmarks (``make perf``): every ``bench_*.py`` module here has a ``run()``
that returns a list of figures ``{"figure", "value", "unit", "target"}``.
They are not run by ``make test``: speed is measured here, never asserted."""
