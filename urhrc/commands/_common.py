"""What every command module shares: one-line argparse errors and positive-number argument types."""
from __future__ import annotations

import argparse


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
