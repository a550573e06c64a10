"""A reduced hidden-effect set (urhrc.diagnose.hidden_set, the plant of urhrc.sim): the planted
effect is named first, with one recording (tied with the re-fit allowed, never "high") and with
a second one in other poses (it must win there), and a clean recording gets no finding. The full
set's confusion matrix is docs/diagnosis.md (benchmarks/hidden_set.py)."""
import pytest

from urhrc.diagnose import diagnose
from urhrc.diagnose.hidden_set import CASES, case_recordings, exact_model, sizing

pytestmark = pytest.mark.slow          # the plant runs 20 s + 3 x 30 s of recordings (~1-2 min on 2 cores)

#: cases the old rule ("a finding must beat the re-fit") withheld on one recording: a spring on
#: joint 2 (in the re-fit's span on one trajectory) and a current offset on joint 2; and a clean one
REDUCED = (7, 8, 22)


@pytest.fixture(scope="module")
def cases():
    size = sizing()
    return {i: case_recordings(i, "AB", size) for i in REDUCED}


def _label(f):
    return (f.kind, f.joint)


def test_planted_effect_named_first(cases):
    """The exact nominal (the plant's truth without the hidden effect): the re-fit of its own
    parameters still imitates the spring on one recording (tied), and the second recording decides."""
    model = exact_model()
    for i in REDUCED:
        truth, recs = cases[i]
        want = {(e.kind, e.joint) for e in truth}
        one = diagnose(model, recs["A"])
        two = diagnose(model, [recs["A"], recs["B"]], names=["A", "B"])
        if not truth:                                        # clean: no finding, one or two recordings
            assert not one.findings and not two.findings, (one.text(), two.text())
            continue
        assert one.findings and _label(one.findings[0]) in want, (CASES[i], one.text())
        assert one.findings[0].confidence != "high"          # one recording never gives "high"
        if one.findings[0].tied:
            assert "cannot tell them apart" in one.text() and "re-fitted" in one.text()
        assert two.findings and _label(two.findings[0]) in want, (CASES[i], two.text())
        assert not two.findings[0].tied and "it wins" in two.text() and "(re-fit: " in two.text()
        found = {f.candidate.label() for f in two.findings}
        assert not found & set(two.rejected_candidates)      # a rejected candidate is never a finding
