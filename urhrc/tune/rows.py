"""What the search sees of the real robot: its recordings as :class:`~urhrc.tune.evaluate.Rows`.

Issue 24 item 3 (b) and (c):

* **(b) in the loss**: the contact-free entries of a recordings file (the ``urhrc regress
  --recordings`` format, :mod:`urhrc.detect.gate`): every flag on them is a false alarm, and
  into those at rest ``pushes`` pushes each are planted (:func:`urhrc.tune.realdata._pushes`:
  :func:`urhrc.sim.recordings.plant_push` with its after-release physics, the procedure by
  which ``data/gains/ur10e_rest.json`` was chosen);
* **(c) for the check only**: the labelled entries (``events``), never in the loss.

and of the simulation (item 3 (a)): :func:`sim_rows` makes the rows of a closed-loop rollout
(:func:`urhrc.tune.objective.closed_loop`), its events the plant's true contacts.

Rows are grouped by length (up to a power of two times 1,024) so short rest recordings do not
pay for the long moving ones.
"""
from __future__ import annotations

import warnings
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from ..detect import core
from ..sim.scenarios import HOLD
from .evaluate import Rows, rows_from_recordings
from .. import io
from ..io.events import read_events
from ..model.robot import static_band
from ..model.store import resolve_model
from .realdata import _pushes


class RealRows(NamedTuple):
    """Row groups of one model and rate.

    Attributes:
      groups: list of :class:`~urhrc.tune.evaluate.Rows`. names: per group, the recordings' names.
      robot: the model (:class:`urhrc.Robot`) of the entries. rate: [Hz].
      n_pushes: planted pushes. n_events: events (planted or labelled).
      split: what went in (a JSON-able dict: names, planted pushes, seed, the file).
      events: per group, per row, its events (the dicts :func:`urhrc.sim.recordings.plant_push`
        returns for planted pushes, with the peak torque ``tau``), in the order of the groups'
        ``ev_*`` fields.
      sources: per group, per row, the recording's name (a copy ``"NAME #d"`` has ``NAME``).
    """

    groups: list
    names: list
    robot: Any
    rate: float
    n_pushes: int
    n_events: int
    split: dict
    events: list = None
    sources: list = None


def _at_rest(a) -> bool:
    return float(np.abs(np.asarray(a["qd"])).max()) < 0.005


def real_rows(doc: dict, *, labelled: bool = False, pushes: int = 3, seed: int = 0, draws: int = 1,
              block: int = 1024) -> RealRows:
    """The contact-free entries of ``doc`` with planted pushes (``labelled=False``: the loss's rows) or
    its labelled entries with their events (``labelled=True``: the check's rows).

    ``draws``: each contact-free recording at rest enters the loss that many times, each copy with
    its own ``pushes`` planted pushes (so the loss holds ``draws x pushes`` per rest recording and
    its median delay is not the noise of one draw). Draw 1 is drawn from ``seed`` as before (bit
    for bit); draw ``d`` > 1 from the seed sequence ``(seed, d - 1)``, after every recording's
    first draw. Copies are named ``"NAME #d"``.

    Raises:
      ValueError: no such entry, entries of several models or rates (one line, with the fix).
    """
    if int(draws) != draws or draws < 1:
        raise ValueError(f"draws must be a whole number >= 1, got {draws!r}; fix: e.g. --plant-draws 6")
    entries = [e for e in doc["recordings"] if bool(e.get("events")) == labelled]
    kind = "labelled" if labelled else "contact-free"
    if not entries:
        raise ValueError(f"{doc['path']}: no {kind} entry; fix: list {kind} recordings")
    if len({e["robot"] for e in entries}) > 1:
        raise ValueError(f"{doc['path']}: the {kind} entries name several models; fix: one robot's recordings")
    robot = resolve_model(entries[0]["robot"])
    rng = np.random.default_rng(seed)
    items, rest, rate, n_push, n_ev = [], [], None, 0, 0
    for e in entries:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = io.load(e["recording"])
        r = core.recording_rate(ds.t, None, name=f"'{e['recording']}'")
        if rate is None:
            rate = r
        elif abs(r / rate - 1.0) > 0.05:
            raise ValueError(f"{doc['path']}: '{e['name']}' is at {r:.4g} Hz, the others at {rate:.4g} Hz; "
                             "fix: one rate per file")
        a = {k: np.asarray(v) for k, v in core.dataset_arrays(ds).items()}
        if labelled:
            evs = read_events(e["events"])
        elif pushes and _at_rest(a):
            rest.append((e["name"], a))
            a, evs = _pushes(a, robot, pushes, rng)
            n_push += len(evs)
        else:
            evs = []
        n_ev += len(evs)
        items.append((e["name"], a, evs, e["name"]))
    for d in range(1, int(draws)):
        rng_d = np.random.default_rng([seed, d])
        for name, a0 in rest:
            a, evs = _pushes(a0, robot, pushes, rng_d)
            n_push += len(evs)
            n_ev += len(evs)
            items.append((f"{name} #{d + 1}", a, evs, name))
    by_len: dict = {}
    for it in items:
        T = block
        while T < len(it[1]["t"]):
            T *= 2
        by_len.setdefault(T, []).append(it)
    groups, names, group_events, sources = [], [], [], []
    for T in sorted(by_len):
        g = by_len[T]
        groups.append(rows_from_recordings([x[1] for x in g], [x[2] for x in g]))
        names.append([x[0] for x in g])
        group_events.append([x[2] for x in g])
        sources.append([x[3] for x in g])
    split = {"file": doc["path"], "kind": kind, "recordings": [x[0] for x in items],
             "planted_pushes": n_push, "pushes_per_rest_recording": pushes if not labelled else None,
             "seed": seed if not labelled else None, "draws": int(draws) if not labelled else None}
    return RealRows(groups=groups, names=names, robot=robot, rate=float(rate), n_pushes=n_push, n_events=n_ev,
                    split=split, events=group_events, sources=sources)


def push_strength(rr: RealRows) -> list:
    """Per group an (R, E) array: each planted push's peak joint torque over the static friction band
    ``K S / 2`` of the rows' model, the largest over the joints (``max_j |tau_j| / band_j``); NaN
    where a slot holds no event or an event without ``tau`` (a labelled one).

    Below 1 the push loads no joint beyond what static friction can hold at rest, so the servo's
    current need not carry it (the arm does not move and friction takes the load): it may be
    invisible to any residual that reads the current. ``plant_push`` plants the whole torque into
    the current, so such a push is easier to see in the loss than on the robot.
    """
    band = np.asarray(static_band(rr.robot), float)
    out = []
    for g, evs in zip(rr.groups, rr.events):
        s = np.full(np.shape(g.ev_valid), np.nan)
        for r, ev in enumerate(evs):
            for k, e in enumerate(ev):
                if e.get("tau") is not None:
                    s[r, k] = float(np.max(np.abs(np.asarray(e["tau"], float)) / np.maximum(band, 1e-9)))
        out.append(s)
    return out


def sim_rows(traces, scen) -> Rows:
    """The rows of a closed-loop rollout (:class:`urhrc.sim.Traces` of ``scen``), as the exact
    evaluator scores them: the measurements the step received; one event per run of the plant's
    true contact ticks (its link the run's most frequent label; a push, for reorientation, on
    holding rows); the polishing labels; ``hold`` from the scenario's motion."""
    lab = traces.labels
    t = np.asarray(traces.t, float)
    dt = float(t[1] - t[0])
    c = np.asarray(lab.contact, bool)
    links = np.asarray(lab.link)
    B, T = c.shape
    evs = []
    for b in range(B):
        d = np.diff(np.concatenate([[0], c[b].astype(np.int8), [0]]))
        s, e = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]
        evs.append([(t[k0], t[k1 - 1] + dt, int(np.bincount(links[b, k0:k1]).argmax())) for k0, k1 in zip(s, e)])
    E = max(1, max(len(x) for x in evs))
    pad = lambda xs, f: [x + [f] * (E - len(x)) for x in xs]  # noqa: E731
    ev_start = np.array(pad([[e[0] for e in x] for x in evs], 0.0))
    ev_end = np.array(pad([[e[1] for e in x] for x in evs], 0.0))
    ev_link = np.array(pad([[e[2] for e in x] for x in evs], 0), np.int32)
    ev_valid = np.array(pad([[True] * len(x) for x in evs], False))
    hold = np.asarray(scen.motion) == HOLD
    m = traces.meas
    dtype = jnp.asarray(m.q).dtype
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731      (the measurements stay where the rollout left them)
    return Rows(t=jnp.broadcast_to(f(t), (B, T)), q=f(m.q), qd=f(m.qd), current=f(m.current), wrench=f(m.wrench),
                mask=jnp.ones((B, T), bool), ev_start=f(ev_start), ev_end=f(ev_end), ev_link=jnp.asarray(ev_link),
                ev_valid=jnp.asarray(ev_valid), ev_push=jnp.asarray(ev_valid & hold[:, None]),
                polishing=jnp.asarray(np.asarray(lab.polishing, bool)), hold=jnp.asarray(hold))
