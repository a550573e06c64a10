"""The diagnosis report: a short ranked answer in plain words and JSON (its figures and Markdown:
:func:`urhrc.report.diagnose.write_diagnosis`)."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from .candidates import Fit
from ..model.effects import REGISTRY
from .candidates import Candidate


def _name(kind):
    d = REGISTRY[kind].description
    return d.split(":")[0]


@dataclasses.dataclass
class Finding:
    """One effect the model most likely lacks."""

    kind: str
    joint: int                    # 0-based; -1: all joints
    params: dict
    explained: float              # held-out fraction of the error on its joints it explains
    score: float
    F: float
    confidence: str
    margin: float
    runner_up: str | None
    runner_up_explained: float | None
    description: str
    signature: str
    hint: str
    n_params: int
    held_out: list = dataclasses.field(default_factory=list)   # per held-out unit (dicts, joints from 1)
    transfer: bool = False        # scored on recordings it was not fitted on

    @property
    def candidate(self):
        return Candidate(self.kind, self.joint)

    @property
    def where(self):
        return "all joints" if self.joint < 0 else f"joint {self.joint + 1}"

    def sentence(self):
        conf = {"high": "", "medium": "; fairly sure",
                "low": f"; not sure: {self.runner_up} fits almost as well"}[self.confidence]
        on = "recordings it was not fitted on" if self.transfer else "held-out samples"
        return (f"{self.where}: {self.signature}; most likely missing: {_name(self.kind)} "
                f"(explains {100 * self.explained:.0f} % of the remaining error on {on}{conf})")

    def held_line(self):
        """Per held-out recording: the improvement of the error on the finding's joints."""
        if not self.transfer or not self.held_out:
            return ""
        return "held out: " + ", ".join(f"{h['recording']} {-100 * h['improvement']:+.0f} %" for h in self.held_out)

    def to_dict(self):
        d = _clean(dataclasses.asdict(self))
        d["joint"] = None if self.joint < 0 else self.joint + 1      # joints from 1, as printed
        d["where"] = self.where
        d["sentence"] = self.sentence()
        d["add"] = f"{self.kind}" + ("" if self.joint < 0 else f":joint={self.joint + 1}")
        return d


def _clean(x):
    """Plain JSON types (no numpy scalars), floats rounded to 6 significant digits."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)) or (isinstance(x, np.ndarray) and x.ndim == 0):
        v = float(x)
        return v if not np.isfinite(v) else float(f"{v:.6g}")
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    return x


def finding_from(fit: Fit, fits, conf) -> Finding:
    from . import held_dict
    t = fit.candidate.type
    ru = next((f for f in fits if f is not fit and not f.rejected), None)
    j = fit.candidate.joint
    return Finding(kind=fit.candidate.kind, joint=j, params={k: float(v) for k, v in fit.params.items()},
                   explained=float(fit.explained), score=fit.score, F=fit.F, confidence=conf[0],
                   margin=conf[1], runner_up=None if ru is None else f"{_name(ru.candidate.kind)} on {ru.candidate.where()}",
                   runner_up_explained=None if ru is None else float(ru.explained),
                   description=t.description, signature=t.signature or t.description,
                   hint=(t.hint or "").format(j=j + 1 if j >= 0 else "1-6"), n_params=fit.n_params,
                   held_out=[held_dict(h, fit.candidate.joints or list(range(len(h.rms_before))))
                             for h in (fit.held or [])],
                   transfer=bool(fit.held) and not any(" block " in h.name for h in fit.held))


@dataclasses.dataclass
class Report:
    """What :func:`urhrc.diagnose` found (see :meth:`text`, :meth:`to_dict`, :meth:`save`)."""

    verdict: str                  # "missing", "nothing beyond noise", "unexplained", "bad input"
    findings: list
    warnings: list
    comparison: dict
    ranking: list                 # first step's top candidates (dicts)
    noise: list
    model_effects: list
    data_info: dict
    ctx: object = None
    steps: list = None
    transfer: bool = False        # several recordings: candidates scored on recordings not fitted on
    rejected: list = dataclasses.field(default_factory=list)   # messages: candidates that fail transfer
    refit: list = dataclasses.field(default_factory=list)      # held-out gain of re-fitting the model's own
                                                                # parameters: per joint, then all joints

    @property
    def best(self):
        return self.findings[0] if self.findings else None

    @property
    def nothing_missing(self):
        return self.verdict == "nothing beyond noise"

    def text(self) -> str:
        lines = []
        for w in self.warnings:
            lines.append(f"warning: {w}")
        if self.verdict == "nothing beyond noise":
            lines.append("nothing missing beyond noise: the error (RMS "
                         + ", ".join(f"{x:.3f}" for x in self.comparison["rms"])
                         + " A) is at the noise floor ("
                         + ", ".join(f"{x:.3f}" for x in self.noise) + " A)")
        elif self.verdict == "bad input":
            lines.append("cannot diagnose this recording (see the warnings above)")
        elif not self.findings:
            worst = int(np.argmax(self.comparison["rms_over_noise"]))
            lines.append(f"the error is above the noise (joint {worst + 1}: "
                         f"{self.comparison['rms_over_noise'][worst]:.1f} x the noise floor) but no "
                         "candidate effect explains it on held-out data beyond what re-fitting the model's own "
                         "parameters (link inertials, rotor inertia, eq. (23) friction) would: nothing to add; "
                         "if the error matters, re-identify the model")
        for k, f in enumerate(self.findings):
            lines.append(f"{k + 1}. {f.sentence()}")
            if f.held_line():
                lines.append(f"   {f.held_line()}")
            lines.append(f"   add it: --add {f.to_dict()['add']}")
        for msg in self.rejected:
            lines.append(f"rejected: {msg}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return _clean({"verdict": self.verdict, "transfer_checked": self.transfer,
                       "findings": [f.to_dict() for f in self.findings], "rejected": list(self.rejected),
                       "warnings": list(self.warnings), "comparison": self.comparison,
                       "ranking": self.ranking, "noise": self.noise, "refit_gain": self.refit,
                       "model_effects": self.model_effects, "data": self.data_info})

    def to_json(self, path=None) -> str:
        s = json.dumps(self.to_dict(), indent=1, default=float)
        if path is not None:
            Path(path).write_text(s + "\n", encoding="utf-8")
        return s
