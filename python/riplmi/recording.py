"""Rerun recordings (``.rrd``) of trajectories, whole series at once with ``send_columns``.

Entity paths ``state/x1…``, ``output/y1…``, ``control/u1…``, ``lyapunov/V`` on the timeline
``sim_time``, with a default blueprint of time-series views; the run's settings are static text
under ``run/``. Recordings are made without wall-clock log times and with a recording id derived
from the run's settings, so the same run writes the same data.
"""

from __future__ import annotations

import hashlib
import json
import os
from typing import Sequence

import numpy as np

from riplmi._native import RiplmiError
from riplmi.trajectory import Trajectory

__all__ = ["record", "blueprint", "check_writable"]

APPLICATION_ID = "riplmi"


def check_writable(path: str) -> None:
    """Raise a one-line error if ``path`` cannot be written (before any work starts)."""
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        raise RiplmiError(f"{path}: directory {d} does not exist")
    if not os.access(d, os.W_OK) or (os.path.exists(path) and not os.access(path, os.W_OK)):
        raise RiplmiError(f"{path}: not writable")


def blueprint(nstates: int, ninputs: int, noutputs: int, lyapunov: bool):
    """Time-series views of states, outputs, control and ``V``."""
    import rerun.blueprint as rrb

    views = [
        rrb.TimeSeriesView(origin="/state", name="states"),
        rrb.TimeSeriesView(origin="/output", name="outputs"),
        rrb.TimeSeriesView(origin="/control", name="control"),
    ]
    if lyapunov:
        views.append(rrb.TimeSeriesView(origin="/lyapunov", name="Lyapunov-Krasovskii V"))
    return rrb.Blueprint(rrb.Grid(*views), collapse_panels=True)


def _series(rec, path: str, time: np.ndarray, values: np.ndarray, name: str) -> None:
    import rerun as rr

    rec.log(path, rr.SeriesLines(names=name), static=True)
    # sim_time as integer nanoseconds, rounded (a float-seconds column would be truncated)
    ns = np.round(np.asarray(time, dtype=float) * 1e9).astype(np.int64).astype("timedelta64[ns]")
    rec.send_columns(path, indexes=[rr.TimeColumn("sim_time", duration=ns)],
                     columns=rr.Scalars.columns(scalars=np.ascontiguousarray(values, dtype=float)))


def record(
    traj: Trajectory,
    path: str,
    *,
    state_names: Sequence[str] | None = None,
    title: str = "riplmi",
) -> None:
    """Write ``traj`` to the ``.rrd`` file ``path`` (via a temporary file, replaced at the end)."""
    import rerun as rr

    check_writable(path)
    meta = json.dumps(traj.metrics, sort_keys=True, default=str)
    rid = hashlib.sha256((title + meta).encode()).hexdigest()[:32]
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=rid, send_properties=False)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    tmp = path + ".partial"
    rec.save(tmp, default_blueprint=blueprint(traj.nstates, traj.ninputs, traj.outputs.shape[1], traj.lyapunov is not None))
    names = list(state_names or [f"x{i + 1}" for i in range(traj.nstates)])
    for i in range(traj.nstates):
        _series(rec, f"state/x{i + 1}", traj.time, traj.states[:, i], names[i])
    for i in range(traj.outputs.shape[1]):
        _series(rec, f"output/y{i + 1}", traj.time, traj.outputs[:, i], f"y{i + 1}")
    for i in range(traj.ninputs):
        _series(rec, f"control/u{i + 1}", traj.time, traj.inputs[:, i], f"u{i + 1}")
    if traj.lyapunov is not None:
        _series(rec, "lyapunov/V", traj.time, traj.lyapunov, "V")
    rec.log("run/settings", rr.TextDocument(meta, media_type="text/plain"), static=True)
    rec.log("run/title", rr.TextDocument(title), static=True)
    rec.flush()
    rec.disconnect()
    os.replace(tmp, path)
