"""Diagnostics: tools that explain a figure rather than measure one (not run by `make bench`, nothing
written to results.json). `.venv/bin/python -m bench.diagnostics.stack_delay --duration 70`."""
