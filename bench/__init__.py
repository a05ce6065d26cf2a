"""The project's benchmarks (docs/benchmarks.md), a package so that its modules import each
other as ``bench.<module>``.  Run them from the repository root as modules::

    .venv/bin/python -m bench.run_all [--quick]        # every bench/bench_*.py (make bench)
    .venv/bin/python -m bench.bench_core --quick       # one of them

Nothing is imported here: ``bench._imitation_airl_side`` imports ``bench._airl_common`` inside
.venv-imitation (imitation 1.0.1's pins), where the project's own dependencies are not installed.
"""
