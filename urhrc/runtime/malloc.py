"""A faster memory allocator for the real-time loop: see :mod:`urhrc._malloc` (kept outside the
runtime package so that ``urhrc run`` can re-execute itself with it before JAX is imported).

    LD_PRELOAD=$(python -m urhrc.runtime.malloc) python my_loop.py
"""
import sys

from .._malloc import ENV, active, describe, find, main, reexec_with_fast_malloc, run_with_system_malloc

__all__ = ["ENV", "active", "describe", "find", "main", "reexec_with_fast_malloc", "run_with_system_malloc"]

if __name__ == "__main__":
    sys.exit(main())
