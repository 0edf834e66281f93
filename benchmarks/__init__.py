"""Speed and reproduction benchmarks; run from the repository root as
``python -m benchmarks.NAME`` (results in ``benchmarks/results/``)."""
