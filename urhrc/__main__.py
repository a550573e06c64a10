"""``python -m urhrc <command>``: the same as the ``urhrc`` command."""
import sys

from .cli import main

sys.exit(main())
