"""Entry points for the measurements RESULTS.md cites that no `knot` command makes. Each runs from
the repository root as `python -m experiments.NAME ...`, has `--help`, and a `--smoke` mode (a few
goals and curves, seconds) that tests/test_experiments.py runs."""
