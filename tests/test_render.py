"""The recordings as a reviewer sees them: the default ``run`` recording and a ``simulate``
recording rendered by the real Rerun viewer, headless (software Vulkan on a machine without a
GPU), and read from the pixels: a picture, the pendulum whole inside the 3D view, and every panel
present with its series. Skipped, with the viewer's reason, only where no renderer can start."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from riplmi.review import recording
from riplmi._native import RiplmiError
from riplmi.review.recording import COLORS

sys.path.insert(0, __file__.rsplit("/", 1)[0])
import render_check as rc  # noqa: E402


def _render(rrd, png):
    try:
        recording.screenshot(str(rrd), str(png))
    except RiplmiError as e:
        pytest.skip(f"no headless renderer here ({e}); scripts/setup.sh installs mesa-vulkan-drivers and libvulkan1")
    return rc.load(str(png))


def _not_blank(img):
    assert img.std() > 15, "the screenshot is (nearly) one colour"
    assert len(np.unique(img.reshape(-1, 3)[::7], axis=0)) > 500, "too few colours for a viewer with data"


def _view_box(img, color, frac=0.25):
    """The box of rows and columns where the view's background colour fills at least ``frac``."""
    m = rc.mask_of(img, color, 2)
    cols = np.nonzero(m.mean(axis=0) > frac)[0]
    rows = np.nonzero(m.mean(axis=1) > frac)[0]
    assert len(cols) and len(rows), "no 3D view (its background colour is nowhere)"
    return cols.min(), cols.max(), rows.min(), rows.max()


def test_default_run_recording_renders_for_a_reviewer(riplmi_cli, tmp_path):
    rrd, png = tmp_path / "balance.rrd", tmp_path / "balance.png"
    p = riplmi_cli("run", "--duration", "3", "--save", str(rrd))
    assert p.returncode == 0, p.stderr
    img = _render(rrd, png)
    H, W = img.shape[:2]
    _not_blank(img)
    # the 3D view on the left, above the text: the pendulum inside it, not cut by its edges
    x0, x1, y0, y1 = _view_box(img, (18, 20, 26))
    assert x1 < 0.45 * W and y1 < 0.65 * H, "the 3D view is not where the layout puts it"
    pend = rc.pendulum_mask(img)
    assert pend[y0:y1, x0:x1].sum() > 2000, "the pendulum is not in the 3D view"
    px0, px1, py0, py1 = rc.bbox(pend)
    m = 10
    assert x0 + m < px0 and px1 < x1 - m and y0 + m < py0 and py1 < y1 - m, "the pendulum touches the view's edge"
    # upright: much taller than wide
    assert (py1 - py0) > 3 * (px1 - px0)
    # the rig's other parts: base and motor below the pendulum, the arm's colour
    for part in ("arm", "base"):
        assert rc.count(img[y0:y1, x0:x1], recording.RIG[part], 30) > 200, f"no {part} in the 3D view"
    # the text panel below the 3D view: bright text on a dark panel
    text = rc.cell(img, 0.0, 0.4, 0.62, 0.96)
    assert (text.min(axis=2) > 120).sum() > 1000, "no run text below the 3D view"
    # the grid of time series: 2 columns x 4 rows, each panel with its own series
    rows = np.linspace(0.03, 0.965, 5)
    panels = [("true angles", ["alpha", "theta"]), ("measured angles", ["alpha", "theta"]),
              ("true rates", ["alpha_dot", "theta_dot"]), ("estimated rates", ["alpha_dot", "theta_dot"]),
              ("command", ["u"]), ("V", ["V"]), ("gear play", ["play"]), ("coupling", ["coupling"])]
    for k, (name, series) in enumerate(panels):
        r, c = divmod(k, 2)
        sub = rc.cell(img, 0.4 + 0.3 * c, 0.7 + 0.3 * c, rows[r], rows[r + 1])
        for s in series:
            assert rc.count(sub, COLORS[s]) > 100, f"panel '{name}' has no {s} line"
        # one colour per variable: the other panels' variables are not drawn here
        others = {v for _, ss in panels for v in ss} - set(series) - {"V"}
        for o in others:
            assert rc.count(sub, COLORS[o], 25) < 60, f"panel '{name}' shows {o} too"


def test_simulate_recording_renders_in_its_own_layout(riplmi_cli, tmp_path):
    # a run recording first, then a simulate one: each opens in its own layout (fresh viewer state
    # per render, and distinct application ids so a saved run layout never applies)
    rrd, png = tmp_path / "sim.rrd", tmp_path / "sim.png"
    p = riplmi_cli("simulate", "--system", "rip-paper", "--controller", "paper", "--x0", "0.1,0,0,0",
                   "--t-end", "10", "--save", str(rrd))
    assert p.returncode in (0, 1), p.stderr
    img = _render(rrd, png)
    _not_blank(img)
    assert rc.pendulum_mask(img).sum() < 50, "a 3D pendulum in a delay-differential recording"
    # text on the left; states, outputs, control and the note on V in a 2 x 2 grid
    text = rc.cell(img, 0.0, 0.25, 0.03, 0.96)
    assert (text.min(axis=2) > 150).sum() > 2000, "no run text"
    rows = (0.03, 0.5, 0.965)
    states = rc.cell(img, 0.25, 0.625, rows[0], rows[1])
    for s in ("alpha", "alpha_dot", "theta", "theta_dot"):
        assert rc.count(states, COLORS[s]) > 100, f"the states panel has no {s}"
    outputs = rc.cell(img, 0.625, 1.0, rows[0], rows[1])
    assert rc.count(outputs, recording.color_of("output", 0)) > 100, "no outputs panel"
    control = rc.cell(img, 0.25, 0.625, rows[1], rows[2])
    assert rc.count(control, recording.color_of("input", 0)) > 100, "no control panel"
    note = rc.cell(img, 0.625, 1.0, rows[1], rows[2])
    assert (note.min(axis=2) > 150).sum() > 1000, "nothing says why V is absent"


def test_rrd_compare_of_identical_runs(riplmi_cli, rerun_exe, tmp_path):
    a, b = tmp_path / "a.rrd", tmp_path / "b.rrd"
    for f in (a, b):
        p = riplmi_cli("run", "--duration", "0.5", "--save", str(f))
        assert p.returncode in (0, 1), p.stderr
    c = subprocess.run([rerun_exe, "rrd", "compare", str(a), str(b)], capture_output=True, text=True)
    assert c.returncode == 0, c.stderr[-2000:]
