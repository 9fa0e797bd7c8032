"""The documentation: the site builds strictly (a warning of MkDocs, of the API reference's
docstrings or of a link fails it), the README stays a page a newcomer reads, and the example gain
file it shows is one the loader takes."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLE_GAIN = ROOT / "examples" / "gain-dd.toml"


def test_the_site_builds_strictly(tmp_path):
    exe = os.path.join(os.path.dirname(sys.executable), "mkdocs")
    if not os.path.exists(exe):
        pytest.fail("mkdocs is not installed (the `docs` extra of pyproject.toml installs it; "
                    "scripts/setup.sh installs it with the `test` extra)")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    p = subprocess.run([exe, "build", "--strict", "--site-dir", str(tmp_path / "site")], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-6000:]
    for page in ("index.html", "getting-started/index.html", "api/index.html", "api/loop/index.html",
                 "paper/index.html", "changelog/index.html"):
        assert (tmp_path / "site" / page).is_file(), page
    # the API reference is generated from the docstrings, not empty
    api = (tmp_path / "site" / "api" / "loop" / "index.html").read_text(encoding="utf-8")
    assert 'id="riplmi.loop.closed_loop.run"' in api


def test_the_readme_is_at_most_200_lines():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines; the reference belongs in docs/"


def test_the_readme_shows_the_example_gain():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "examples/gain-dd.toml" in readme
    assert (ROOT / "docs" / "images" / "balance.png").is_file()


def test_the_example_gain_file_is_accepted():
    from riplmi import _native

    F = _native.parse_gain(EXAMPLE_GAIN.read_text(encoding="utf-8"), str(EXAMPLE_GAIN), json=False)
    assert np.asarray(F).shape == (1, 4)


def test_the_example_gain_runs_and_balances():
    import riplmi

    r = riplmi.run("balance", gain_file=str(EXAMPLE_GAIN), duration=2.0)
    assert np.allclose(np.ravel(r.gain["F"]), [100.6, 19.44, 7.544, 12.30])
    assert r.passed, r.reason


def test_the_example_gain_file_is_accepted_by_validate(tmp_path):
    from riplmi.suite import validate

    matrix = tmp_path / "tiny.toml"
    matrix.write_text('[defaults]\nduration = 0.2\n\n[scenario.balance]\nbase = "balance"\n', encoding="utf-8")
    m = validate.load_matrix(str(matrix), gain=str(EXAMPLE_GAIN))
    assert m.scenarios["balance"].controller == str(EXAMPLE_GAIN)
