"""Small helpers shared by the benchmark scripts (run as ``python benchmarks/bench_x.py``, so this
folder is on ``sys.path``)."""
from __future__ import annotations


def ratio(v) -> str:
    """A ratio as text: two significant digits under 10 (0.52x, 4.4x), whole above (12x, 2,100x);
    ``-`` for NaN. Never "0x"."""
    return "-" if v != v else (f"{v:,.0f}x" if v >= 10 else f"{v:.2g}x")


def missing(module: str) -> str:
    """Why ``module`` does not import (one line), or "" if it does."""
    import importlib
    try:
        importlib.import_module(module)
        return ""
    except Exception as e:  # noqa: BLE001 - not installed, or installed but broken (a version mismatch)
        return f"{type(e).__name__}: {e}".splitlines()[0]
