"""Benchmarks (`make bench`: every bench_*.py, figures into results.json) and diagnostics (diagnostics/).

Run each as a module from the repository root: `.venv/bin/python -m bench.bench_agent --drones 9`
(docs/decisions/0007)."""
