"""The API reference is generated from the docstrings with pdoc and builds: the pages of the
public packages exist and name the public functions of ``urhrc.__all__`` and each package's
``__all__``. Build it yourself with

    python -m pdoc -o docs/api urhrc '!urhrc.commands' '!urhrc.cli'
"""
import subprocess
import sys

import pytest


@pytest.mark.slow          # imports every module of the library (60-90 s on a loaded 2-core machine)
def test_pdoc_builds_the_reference(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pdoc", "-o", str(tmp_path), "urhrc", "!urhrc.commands", "!urhrc.cli"],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    pages = {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.html")}
    for page in ("urhrc.html", "urhrc/identify.html", "urhrc/diagnose.html", "urhrc/detect.html",
                 "urhrc/runtime.html", "urhrc/model/dynamics.html", "urhrc/hrc/step.html"):
        assert page in pages, sorted(pages)[:40]
    text = lambda p: (tmp_path / p).read_text(encoding="utf-8")   # noqa: E731
    import urhrc
    top = text("urhrc.html")
    missing = [n for n in urhrc.__all__ if f">{n}<" not in top and f'id="{n}"' not in top]
    assert not missing, missing
    for page, names in (("urhrc/identify.html", ("identify_model", "IdentifyOptions", "IdentifyResult")),
                        ("urhrc/detect.html", ("detect_recordings", "DetectResult")),
                        ("urhrc/runtime.html", ("Loop", "TickResult", "export_step")),
                        ("urhrc/diagnose.html", ("diagnose", "add_effect", "Report"))):
        got = text(page)
        assert all(f'id="{n}"' in got for n in names), (page, [n for n in names if f'id="{n}"' not in got])
