"""Research probes, one question each; run as modules from the repository root (``python -m experiments.NAME``)."""

from pathlib import Path

RESULTS_DIR = Path(__file__).resolve().parent / "results"
