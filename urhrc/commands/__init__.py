"""The ``urhrc`` commands, one module each: parse the arguments, call the library, print.

Nothing in the library imports this package; :mod:`urhrc.cli` dispatches to it. Heavy packages
(jax, mujoco, scipy) are imported inside the command functions, after the arguments are parsed,
so that a usage error answers at once.
"""
