"""Whole runs: scenario files, the deterministic fleet simulator, run directories, metrics and figures."""
