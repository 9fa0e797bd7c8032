"""The README's pictures are made from today's code: ``docs/images/manifest.json``, written by
``scripts/readme_images.sh`` with the pictures, matches what the code would make now (the default
gain, MuJoCo's and Rerun's versions, the sources that lay the pictures out). A change to any of
them without running the script fails here, naming what changed."""

from __future__ import annotations

import json
import os

from riplmi.review import images_manifest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


GAIN_RTOL = 1e-5


def _same_gain(a, b) -> bool:
    return (isinstance(a, list) and len(a) == len(b)
            and all(abs(x - y) <= GAIN_RTOL * max(abs(x), abs(y)) for x, y in zip(a, b)))


def test_the_readme_pictures_are_not_stale():
    path = os.path.join(ROOT, "docs", "images", "manifest.json")
    assert os.path.exists(path), "docs/images/manifest.json is missing: run scripts/readme_images.sh"
    with open(path, encoding="utf-8") as f:
        made = json.load(f)
    now = images_manifest.current()
    # the default gain is the SDP solver's answer to its accuracy, not the same bits on every
    # machine (OpenBLAS picks its kernels by CPU, and the interior-point path follows): two
    # machines gave it 1e-7 apart, relative. A gain that moved by less than GAIN_RTOL of itself
    # draws the same pictures; a change of the design moves it by far more
    stale = [k for k in now if k not in ("sources", "gain") and made.get(k) != now[k]]
    if not _same_gain(made.get("gain"), now["gain"]):
        stale.append("gain")
    stale += [f"sources/{k}" for k, v in now["sources"].items() if made.get("sources", {}).get(k) != v]
    assert not stale, f"the README's pictures are stale ({', '.join(stale)} changed): run scripts/readme_images.sh"
    for png in ("balance.png", "a2_states.png"):
        assert os.path.getsize(os.path.join(ROOT, "docs", "images", png)) > 10_000
