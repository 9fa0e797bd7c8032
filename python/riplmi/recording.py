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
import sys
from typing import Any, Sequence

import numpy as np

from riplmi._native import RiplmiError
from riplmi.trajectory import Trajectory

__all__ = ["record", "blueprint", "check_writable"]

APPLICATION_ID = "riplmi"


def check_writable(path: str) -> None:
    """Raise a one-line error if ``path`` cannot be written (before any work starts)."""
    d = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise RiplmiError(f"{path}: is a directory, not a file")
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


def _stream(meta: str):
    """A recording stream whose id derives from ``meta`` and that logs no wall-clock times, so
    the same run writes the same data."""
    import rerun as rr

    rid = hashlib.sha256(meta.encode()).hexdigest()[:32]
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=rid, send_properties=False)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    return rec


def _ns(time: np.ndarray) -> np.ndarray:
    # sim_time as integer nanoseconds, rounded (a float-seconds column would be truncated)
    return np.round(np.asarray(time, dtype=float) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def _send_scalars(rec, path: str, time: np.ndarray, values: np.ndarray) -> None:
    """A whole series (or a chunk of one) on ``sim_time`` with one ``send_columns``."""
    import rerun as rr

    if len(time):
        rec.send_columns(path, indexes=[rr.TimeColumn("sim_time", duration=_ns(time))],
                         columns=rr.Scalars.columns(scalars=np.ascontiguousarray(values, dtype=float)))


def _series(rec, path: str, time: np.ndarray, values: np.ndarray, name: str) -> None:
    import rerun as rr

    rec.log(path, rr.SeriesLines(names=name), static=True)
    _send_scalars(rec, path, time, values)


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
    rec = _stream(title + meta)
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


STATE_NAMES = ("alpha", "alpha_dot", "theta", "theta_dot")


def rip_blueprint():
    """3D view of the pendulum beside time-series panels."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/rip", name="pendulum"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/state", name="true state"),
                rrb.TimeSeriesView(origin="/measured", name="measured (encoders, delay)"),
                rrb.TimeSeriesView(origin="/control", name="control u"),
                rrb.TimeSeriesView(contents=["/delay/**", "/backlash/**"], name="delayed coupling, play"),
                rrb.TimeSeriesView(origin="/lyapunov", name="Lyapunov-Krasovskii V"),
            ),
            column_shares=[2, 3],
        ),
        collapse_panels=True,
    )


class RipStream:
    """A Rerun recording of a closed-loop pendulum run, streamed in chunks while it runs.

    Sinks: a file (written as ``FILE.partial`` and moved into place when closed, also after an
    interruption, so what was recorded stays readable), a spawned viewer, or a viewer's URL.
    """

    def __init__(self, scenario: Any, *, save: str | None, spawn: bool, url: str | None, gain: dict):
        import rerun as rr

        from riplmi import plant

        meta = json.dumps({"scenario": scenario.__dict__, "controller": gain}, sort_keys=True, default=str)
        self.rec = rec = _stream(meta)
        self.save = save
        self.tmp = save + ".partial" if save else None
        sinks = []
        if save:
            sinks.append(rr.FileSink(self.tmp))
        if url:
            sinks.append(rr.GrpcSink(url))
        bp = rip_blueprint()
        if sinks:
            rec.set_sinks(*sinks, default_blueprint=bp)
        if spawn:
            # the viewer ships with rerun-sdk beside this interpreter, which need not be on PATH
            bindir = os.path.dirname(sys.executable)
            if bindir not in os.environ.get("PATH", "").split(os.pathsep):
                os.environ["PATH"] = bindir + os.pathsep + os.environ.get("PATH", "")
            try:
                rec.spawn(default_blueprint=bp, connect=False)
            except RuntimeError as e:
                first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                raise RiplmiError(f"--spawn: cannot start the Rerun viewer: {first}") from None
            # a viewer without a display exits at once: say so before anything runs or connects
            from riplmi.closed_loop import check_connect

            try:
                check_connect("127.0.0.1:9876", timeout=2.0)
            except RiplmiError:
                raise RiplmiError("--spawn: the Rerun viewer did not start (no display?); use --save FILE.rrd "
                                  "or --connect ADDR") from None
            rec.set_sinks(*sinks, rr.GrpcSink(), default_blueprint=bp)
        rec.log("run/scenario", rr.TextDocument(meta, media_type="application/json"), static=True)
        rec.log("run/controller/F", rr.TextDocument(json.dumps(gain.get("F"))), static=True)
        P = plant.PARAMS
        rec.log("rip/arm", rr.Boxes3D(centers=[[P["r_a"] / 2, 0, 0]], half_sizes=[[P["r_a"] / 2, 0.015, 0.015]],
                                      colors=[[170, 170, 190]]), static=True)
        rec.log("rip/pendulum", rr.Boxes3D(centers=[[0, 0, P["l_p"] / 2]], half_sizes=[[0.012, 0.012, P["l_p"] / 2]],
                                           colors=[[220, 80, 50]]), static=True)
        for group in ("state", "measured"):
            for nm in STATE_NAMES:
                rec.log(f"{group}/{nm}", rr.SeriesLines(names=nm), static=True)
        for path, nm in (("control/u", "u"), ("delay/coupling", "coupling torque"), ("backlash/play_angle", "play angle"),
                         ("lyapunov/V", "V")):
            rec.log(path, rr.SeriesLines(names=nm), static=True)
        self.closed = False

    def _col(self, path: str, time: np.ndarray, values: np.ndarray) -> None:
        _send_scalars(self.rec, path, time, values)

    def send(self, T, X, Y, U, C, PL) -> None:
        """Append a chunk of samples."""
        for i, nm in enumerate(STATE_NAMES):
            self._col(f"state/{nm}", T, X[:, i])
            self._col(f"measured/{nm}", T, Y[:, i])
        self._col("control/u", T, U[:, 0])
        self._col("delay/coupling", T, C)
        self._col("backlash/play_angle", T, PL)

    def finish(self, result: Any) -> None:
        """The 3D poses, ``V(t)`` and the metrics, then close."""
        import rerun as rr

        P = result.poses
        if len(P.get("time", [])):
            for body in ("arm", "pendulum"):
                q = P[f"{body}_quat"]  # MuJoCo (w, x, y, z) -> Rerun (x, y, z, w)
                self.rec.send_columns(
                    f"rip/{body}", indexes=[rr.TimeColumn("sim_time", duration=_ns(P["time"]))],
                    columns=rr.Transform3D.columns(translation=P[f"{body}_pos"], quaternion=q[:, [1, 2, 3, 0]]))
        if result.lyapunov is not None:
            self._col("lyapunov/V", result.time, result.lyapunov)
        self.rec.log("run/result", rr.TextDocument(json.dumps(result.to_dict(), default=str), media_type="application/json"),
                     static=True)
        self.close()

    def close(self) -> None:
        """Flush and move the file into place."""
        if self.closed:
            return
        self.closed = True
        try:
            self.rec.flush(timeout_sec=10.0)
        except RuntimeError as e:  # a viewer that went away: the file (if any) is still written
            print(f"riplmi: recording: {str(e).splitlines()[0]}", file=sys.stderr)
        self.rec.disconnect()
        if self.tmp and os.path.exists(self.tmp):
            os.replace(self.tmp, self.save)
