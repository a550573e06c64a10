"""``candidates.effect_current`` (one jitted program per uncoupled kind) against the model's own
recording currents (``effects.recording_currents`` through ``compare.context``): the same current."""
import numpy as np

from urhrc.diagnose.candidates import effect_current
from urhrc.diagnose.compare import context
from urhrc.diagnose.hidden import case_model, hidden_effect_case
from urhrc.model.effects import REGISTRY, make

SHAPE = {"cogging": {"period": 0.5}, "stribeck": {"vs": 0.05}, "coulomb": {"v_eps": 0.01}, "sigmoid": {"alpha": 30.0}}


def test_uncoupled_kinds_match_recording_currents():
    data, _ = hidden_effect_case(1, 0, T=3.0)
    model = case_model()
    ctx = context(model, data)
    kinds = [k for k, t in REGISTRY.items() if not t.coupled and not t.stateful]
    assert len(kinds) >= 12
    for k in kinds:
        e = make(k, 2, **{**{n: 0.3 for n in REGISTRY[k].param_names}, **SHAPE.get(k, {})})
        want = context(model.with_effects(e), data).i_model - ctx.i_model
        got = effect_current(e, ctx)
        assert np.max(np.abs(got - want)) < 1e-9, k
        assert np.max(np.abs(want[:, 2])) > 1e-3 or k == "deadzone", k     # the effect is there (joint 3)
