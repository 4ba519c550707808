"""Experiments: sequence, sweep, bench and paper runs, their executor, result folders and reports."""
