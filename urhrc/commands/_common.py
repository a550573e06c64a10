"""What every command module shares: one-line argparse errors and positive-number argument types."""
from __future__ import annotations

import argparse
import contextlib
import sys
import warnings


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors: ``urhrc x: error: <what> (see urhrc x --help)``, exit 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def positive(kind=float, zero: bool = False):
    """An argparse ``type``: a number > 0 (``zero=True``: >= 0), else a one-line error naming it."""
    def parse(text):
        v = kind(text)
        if not (v >= 0 if zero else v > 0):
            raise argparse.ArgumentTypeError(f"must be {'>= 0' if zero else '> 0'}, got {text}")
        return v
    parse.__name__ = kind.__name__
    return parse


@contextlib.contextmanager
def reader_warnings(prog: str):
    """Show what the readers warn about (a cut-off last line dropped, a time gap, unexpected
    columns) as one line each on stderr, ``<prog>: warning: <file>: <what>``, and nothing else:
    a user who must never lose data is told which row was left out; ``--quiet`` does not hide it.
    Used by every command that reads a recording (detect, diagnose, identify, run's replay)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield
        finally:
            seen = set()
            for w in caught:
                msg = " ".join(str(w.message).split())
                if msg not in seen:
                    seen.add(msg)
                    print(f"{prog}: warning: {msg}", file=sys.stderr, flush=True)
