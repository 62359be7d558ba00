"""Research probes, one question each; run as modules from the repository root (``python -m experiments.NAME``)."""

from pathlib import Path

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def require_positive(parser, **values) -> None:
    """``parser.error`` for the first of ``values`` (flag name with '_' for '-': value) that is not > 0."""
    for name, value in values.items():
        if not value > 0:
            parser.error(f"--{name.replace('_', '-')} must be > 0, got {value}")
