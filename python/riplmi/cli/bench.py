"""Benchmarks that print figures (never timed tests).

``synth``: the same ``di`` designs solved end to end by riplmi (Rust: modelling, Clarabel,
verification; the moderate-gain stage alone when it verifies, which gives the certificate both
stages gave) and by CVXPY + Clarabel (both stages, modelling and solve only), in one run.
"""

from __future__ import annotations

import statistics
import sys
import time
from typing import Any, TextIO

import numpy as np

from riplmi.design import lifted, systems
from riplmi.design.synthesis import max_loop_delay, synthesize

__all__ = ["di_cvxpy", "synth", "run"]


def di_cvxpy(sys_: Any, *, margin: float = 1e-3, relative_margin: float | None = None,
             moderate_gain: bool = True) -> dict[str, Any]:
    """The corrected delay-independent LMI of docs/paper.md §3 written in CVXPY, solved by Clarabel.

    The same two stages as riplmi: feasibility with ``Q ⪰ I``, then ``min κ`` with
    ``[κI, Y; Yᵀ, κI] ⪰ 0``; the same relative margin, ``1.1 · relative_margin · diag(Q, Q, ηI)``
    added to the first three blocks (default riplmi's stated margin). Returns ``status`` (CVXPY's,
    of the last stage) and ``kappa``, ``F`` when solved.
    """
    from riplmi.design.synthesis import DEFAULT_RELATIVE_MARGIN

    rel = 1.1 * (DEFAULT_RELATIVE_MARGIN if relative_margin is None else relative_margin)
    import cvxpy as cp

    A, A1, B, L, G = sys_.A, sys_.A1, sys_.B, sys_.L, sys_.G
    DA, EA, DB, EB = sys_.DA, sys_.EA, sys_.DB, sys_.EB
    n, m, q = A.shape[0], B.shape[1], G.shape[1]

    def problem(stage2: bool):
        Q = cp.Variable((n, n), symmetric=True)
        H = cp.Variable((n, n), symmetric=True)
        Y = cp.Variable((m, n))
        eta = cp.Variable()
        Phi = A @ Q + Q @ A.T + B @ Y + Y.T @ B.T + H + rel * Q
        row = [None, A1 @ Q, eta * G, Q @ L.T]
        diag = [-H + rel * Q, -(1 - rel) * eta * np.eye(q), -eta * np.eye(n)]
        if DA.size:
            mua = cp.Variable()
            Phi = Phi + mua * (DA @ DA.T)
            row.append(Q @ EA.T)
            diag.append(-mua * np.eye(EA.shape[0]))
        if DB.size:
            mub = cp.Variable()
            Phi = Phi + mub * (DB @ DB.T)
            row.append(Y.T @ EB.T)
            diag.append(-mub * np.eye(EB.shape[0]))
        row[0] = Phi
        k = len(row)
        sizes = [n] + [d.shape[0] for d in diag]
        blocks = [[None] * k for _ in range(k)]
        for j in range(k):
            blocks[0][j] = row[j]
            blocks[j][0] = row[j].T
        for i, d in enumerate(diag, start=1):
            blocks[i][i] = d
        for i in range(k):
            for j in range(k):
                if blocks[i][j] is None:
                    blocks[i][j] = np.zeros((sizes[i], sizes[j]))
        M = cp.bmat(blocks)
        N = M.shape[0]
        cons = [(M + M.T) / 2 << -margin * np.eye(N), Q >> np.eye(n)]
        obj = cp.Minimize(0)
        kappa = None
        if stage2:
            kappa = cp.Variable()
            K = cp.bmat([[kappa * np.eye(m), Y], [Y.T, kappa * np.eye(n)]])
            cons.append((K + K.T) / 2 >> 0)
            obj = cp.Minimize(kappa)
        return cp.Problem(obj, cons), Q, Y, kappa

    p, Q, Y, kappa = problem(False)
    p.solve(solver=cp.CLARABEL)
    out: dict[str, Any] = {"status": p.status}
    if p.status == "optimal" and moderate_gain:
        p, Q, Y, kappa = problem(True)
        p.solve(solver=cp.CLARABEL)
        out["status"] = p.status
        if p.status == "optimal":
            out["kappa"] = float(kappa.value)
            out["F"] = Y.value @ np.linalg.inv(Q.value)
    return out


def _median_time(f, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def synth(*, repeat: int = 20, out: TextIO = sys.stdout) -> int:
    """Time ``di`` on example-a and rip-linearized, riplmi against CVXPY + Clarabel."""
    try:
        import cvxpy  # noqa: F401
    except ImportError:
        out.write("bench synth needs cvxpy (pip install cvxpy)\n")
        return 2
    cases = [("example-a", systems.get("example-a")), ("rip-linearized", systems.get("rip-linearized"))]
    pairs = max(5, repeat // 2)
    out.write(f"di synthesis, the same design (riplmi: stage 2 alone when it verifies, and the verification; "
              f"CVXPY: both stages); {pairs} pairs, each riplmi (median of {max(1, repeat // pairs)}) right beside "
              f"CVXPY (one run), medians\n")
    out.write(f"{'system':<16}{'riplmi ms':>12}{'cvxpy ms':>12}{'ratio':>10}\n")
    for name, s in cases:
        synthesize(s, "di")
        di_cvxpy(s)
        # interleaved, so that both sides see the same load of a shared machine; the ratio is the
        # median of the pairs' ratios
        rs, cs, ratios = [], [], []
        for _ in range(pairs):
            t_r = _median_time(lambda: synthesize(s, "di"), max(1, repeat // pairs))
            t_c = _median_time(lambda: di_cvxpy(s), 1)
            rs.append(t_r)
            cs.append(t_c)
            ratios.append(t_c / t_r)
        out.write(f"{name:<16}{statistics.median(rs) * 1e3:>12.2f}{statistics.median(cs) * 1e3:>12.1f}"
                  f"{statistics.median(ratios):>9.1f}x\n")
    return 0


def dde_numpy(sys_: Any, F: np.ndarray, ff: np.ndarray, x0: Any, *, dt: float, t_end: float) -> np.ndarray:
    """The Rust integrator's method in plain NumPy (RK4, method of steps, Hermite half steps,
    constant history, the uncertainty of (8)); the baseline of ``bench simulate``."""
    n = sys_.nstates
    d = int(round(sys_.tau / dt))
    MA = sys_.DA @ sys_.EA if sys_.DA.size else np.zeros((n, n))
    MB = sys_.DB @ sys_.EB if sys_.DB.size else np.zeros_like(sys_.B)
    A, A1, B = sys_.A, sys_.A1, sys_.B
    f = sys_.f
    steps = int(round(t_end / dt))
    X = np.empty((steps + 1, n))
    dX = np.empty((steps + 1, n))
    x = np.array(x0, dtype=float)

    def rhs(t, x, xd):
        u = F @ x - ff
        return f(x.tolist()) + (A + np.sin(3 * t) * MA) @ x + A1 @ xd + (B + np.cos(2 * t) * MB) @ u

    x0a = x.copy()
    zero = np.zeros(n)
    for k in range(steps + 1):
        t = k * dt
        j = k - d
        xd0, dxd0 = (X[j], dX[j]) if j >= 0 else (x0a, zero)
        k1 = rhs(t, x, xd0)
        X[k], dX[k] = x, k1
        if k == steps:
            break
        xd1, dxd1 = (X[j + 1], dX[j + 1]) if j + 1 > 0 else (x0a, zero)
        xdm = 0.5 * (xd0 + xd1) + dt / 8 * (dxd0 - dxd1)
        k2 = rhs(t + dt / 2, x + dt / 2 * k1, xdm)
        k3 = rhs(t + dt / 2, x + dt / 2 * k2, xdm)
        k4 = rhs(t + dt, x + dt * k3, xd1)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return X


def simulate(*, repeat: int = 20, out: TextIO = sys.stdout) -> int:
    """Example A for 20 s at dt = 1e-3: the Rust integrator against the same method in NumPy."""
    from riplmi.design import controller
    from riplmi.loop.simulation import simulate as run

    s = systems.get("example-a")
    g = controller.resolve("paper", s)
    x0 = [10.0, 4.0, -6.0]
    tr = run(s, g, x0, dt=1e-3, t_end=20.0)
    t_rust = _median_time(lambda: run(s, g, x0, dt=1e-3, t_end=20.0), repeat)
    t0 = time.perf_counter()
    X = dde_numpy(s, g.F, g.feedforward, x0, dt=1e-3, t_end=20.0)
    t_np = time.perf_counter() - t0
    diff = float(np.abs(X - tr.states).max())
    out.write("Example A, 20 s at dt = 1e-3 (20 000 RK4 steps), printed gain\n")
    out.write(f"rust (riplmi.simulate, median of {repeat}): {t_rust * 1e3:8.2f} ms\n")
    out.write(f"numpy (same method, one run):            {t_np * 1e3:8.1f} ms\n")
    out.write(f"ratio: {t_np / t_rust:.0f}x; max |x_rust - x_numpy| = {diff:.2e}\n")
    return 0


def closed_loop(*, repeat: int = 3, out: TextIO = sys.stdout) -> int:
    """Steps per second of the MuJoCo pendulum: open loop (``mj_step(nstep=N)`` from Python, the
    limit), one native rollout of the closed loop (the rig's chain: encoders, Kalman filter, law,
    delay lines, coupling, stiction update), the same with the Python set-up and metrics of
    ``riplmi.run``, the run recording to a file, and a sweep of rollouts on 1 and on all cores."""
    import os
    import tempfile

    import mujoco

    from riplmi.loop import closed_loop as cl
    from riplmi.loop import engine
    from riplmi.review.recording import RipStream
    from riplmi.rig import plant

    sc = cl.scenarios.get("balance").with_(duration=5.0)
    model, data = plant.load_rip(**sc.variant)
    n = int(round(sc.duration / model.opt.timestep))

    def open_loop():
        plant.set_state(model, data, sc.x0)
        mujoco.mj_step(model, data, nstep=n)

    setups = []

    def native():
        ro = engine.rollout(setups.pop())
        ro.advance(n + 1)

    def full_run():
        cl.run(sc)

    tmp = tempfile.mkdtemp()

    def recorded():
        cl.run(sc, save=os.path.join(tmp, "b.rrd"), recorder=RipStream)

    full_run()  # synthesis, the Kalman design and the region search cached, imports warm
    rows = []
    for name, f in (("open loop mj_step(nstep)", open_loop), ("native rollout", native), ("riplmi.run", full_run),
                    ("riplmi.run + recording", recorded)):
        if f is native:
            setups.extend(engine.prepare(sc) for _ in range(max(repeat, 5) + 1))
        t = _median_time(f, repeat)
        rows.append((name, n / t))
    base = rows[0][1]
    out.write(f"MuJoCo pendulum, {sc.duration:g} s at dt = {model.opt.timestep} ({n} steps), median of {repeat}\n")
    for name, rate in rows:
        out.write(f"{name:<32}{rate:>12.0f} steps/s{rate / base:>8.2f} of open loop\n")
    out.write(f"recording overhead: {100 * (rows[2][1] / rows[3][1] - 1):.0f}%\n")
    cores = os.cpu_count() or 1
    k = 4 * cores
    thread_counts = sorted({1, cores})
    raw, per = _sweep_rates(sc, n, k, thread_counts, max(3, repeat // 4))
    out.write(f"sweep of {k} rollouts (median of {max(3, repeat // 4)}, each beside raw mj_step(nstep) on as many threads, "
              f"its own MjModel/MjData each):\n")
    for threads in thread_counts:
        out.write(f"  {threads} thread{'s' if threads > 1 else ' '} {per[threads]:>9.0f} steps/s, raw {raw[threads]:>9.0f}: "
                  f"{per[threads] / raw[threads]:.2f} of raw per core; {per[threads] / threads / base:.2f} of the "
                  f"one-thread open loop per core\n")
    if cores > 1:
        out.write(f"  speed-up on {cores} threads: sweep {per[cores] / per[1]:.2f}x, raw mj_step {raw[cores] / raw[1]:.2f}x "
                  f"(what the machine gave two threads)\n")
    return 0


def _sweep_rates(sc: Any, n: int, k: int, thread_counts: list[int], repeat: int) -> tuple[dict[int, float], dict[int, float]]:
    """Steps/s of ``k`` rollouts of ``n`` steps by :func:`riplmi.loop.engine.run_many` and of ``k``
    raw ``mj_step(nstep=n)`` runs from Python threads (MuJoCo releases the GIL), on each thread
    count, interleaved and repeated (medians): the same work on the same threads, so the ratio
    per core does not depend on how much of the machine other jobs leave."""
    import threading

    import mujoco

    from riplmi.loop import engine
    from riplmi.rig import plant

    copies = [plant.load_rip(**sc.variant) for _ in range(max(thread_counts))]

    def raw(threads: int) -> float:
        def work(i: int) -> None:
            m, d = copies[i]
            for _ in range(i, k, threads):
                plant.set_state(m, d, sc.x0)
                mujoco.mj_step(m, d, nstep=n)

        t0 = time.perf_counter()
        ts = [threading.Thread(target=work, args=(i,)) for i in range(threads)]
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        return k * n / (time.perf_counter() - t0)

    def sweep(threads: int) -> float:
        ss = [engine.prepare(sc) for _ in range(k)]
        t0 = time.perf_counter()
        engine.run_many(ss, threads=threads)
        return k * n / (time.perf_counter() - t0)

    R: dict[int, list[float]] = {t: [] for t in thread_counts}
    S: dict[int, list[float]] = {t: [] for t in thread_counts}
    for _ in range(repeat):
        for t in thread_counts:
            R[t].append(raw(t))
            S[t].append(sweep(t))
    return ({t: statistics.median(v) for t, v in R.items()}, {t: statistics.median(v) for t, v in S.items()})


def validate(*, repeat: int = 1, out: TextIO = sys.stdout) -> int:
    """``riplmi validate`` on the default matrix as a user runs it, each in a fresh process:
    cold (an empty certificate cache) with --jobs 1 and --jobs 2, and warm (the cache the cold
    --jobs 2 run filled) with --jobs 2; then a 256-sample sweep on 2 threads against the same
    sweep on one, in one run."""
    import os
    import subprocess
    import tempfile

    from riplmi.rig import scenarios as scs
    from riplmi.sweeps import sweep as sw
    from riplmi.suite import validate as v

    m = v.load_matrix(v.DEFAULT_MATRIX)
    times = {}
    cache = None
    for label, jobs, fresh in (("cold, --jobs 1", 1, True), ("cold, --jobs 2", 2, True), ("warm, --jobs 2", 2, False)):
        if fresh:
            cache = tempfile.mkdtemp(prefix="riplmi-bench-cache-")
        d = tempfile.mkdtemp()
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "riplmi", "validate", "--out", d + "/out", "--jobs", str(jobs)],
                           capture_output=True, text=True, env={**os.environ, "RIPLMI_CACHE_DIR": cache})
        times[label] = time.perf_counter() - t0
        if p.returncode not in (0, 1):
            out.write(f"  {label}: validate exited {p.returncode}: {p.stderr.strip()[-500:]}\n")
            return 1
    out.write(f"default matrix ({len(m.scenarios)} scenarios, margins, {m.sweep.get('samples')}-sample sweep; "
              f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.2f})\n")
    base = times["cold, --jobs 1"]
    for label, s in times.items():
        out.write(f"  {label}: {s:7.1f} s   ({base / s:.2f}x the cold --jobs 1 run)\n")
    sc = scs.get("balance").with_(duration=2.0)
    smp = sw.samples(sw.SweepSpec(samples=256, seed=0, ranges={"pendulum_mass_scale": [0.6, 1.4], "play": [0.001, 0.04]}))
    t0 = time.perf_counter()
    b = sw.run_batch(sc, smp, nthread=2)
    tb = time.perf_counter() - t0
    t0 = time.perf_counter()
    single = sw.run_batch(sc, smp, nthread=1)
    ts = time.perf_counter() - t0
    same = sum(x == y for x, y in zip(b, single))
    out.write(f"256-sample sweep, {sc.duration:g} s each\n  2 threads: {tb:7.2f} s\n"
              f"  1 thread:  {ts:7.2f} s   ({ts / tb:.2f}x); {same}/256 identical rows\n")
    return 0



#: ``bench run``'s baseline: the main job through the Python API, as the README shows it, with the
#: certificate ``riplmi run`` computes (``on_result``); prints the certificate's line
API_RUN = """\
import sys
import riplmi
from riplmi.suite import margins

r = riplmi.run("balance", save=sys.argv[1], on_result=margins.run_certificate)
print("scenario balance:", "PASSED" if r.passed else "FAILED")
print(r.certificate["text"])
"""


def _timed_process(cmd: list[str], env: dict[str, str]) -> tuple[float, float, str]:
    """Run ``cmd``: seconds to its first line on stdout (the verdict, for ``riplmi run``), seconds
    to its exit, and its stdout. A run that fails (exit other than 0 or 1) raises RuntimeError."""
    import subprocess

    import tempfile

    # (stderr to a file: communicate() after a readline would lose what the pipe's reader buffered)
    with tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True, env=env)
        first = p.stdout.readline()
        t_first = time.perf_counter() - t0
        rest = p.stdout.read()
        p.wait()
        t_exit = time.perf_counter() - t0
        p.stdout.close()
        if p.returncode not in (0, 1):
            err.seek(0)
            raise RuntimeError(f"{' '.join(cmd[-3:])} exited {p.returncode}: {err.read().strip()[-400:]}")
    return t_first, t_exit, first + rest


def run(*, repeat: int = 3, out: TextIO = sys.stdout) -> int:
    """``riplmi run --save DIR/balance.rrd`` (the default main job, recording included) as a user
    runs it, each in a fresh process: cold (an empty certificate cache: ``XDG_CACHE_HOME`` a new
    folder) and warm (the same cache, a second run); against the same scenario through the Python
    API in a fresh process (:data:`API_RUN`: imports, synthesis, simulation, recording and the
    certificate), cold and warm the same way. ``repeat`` rounds, interleaved; medians. Prints the
    seconds (to the verdict's line, and to the exit), the ratios against the API in the same cache
    state and against the warm API, and whether both printed the same verdict and certificate."""
    import os
    import shutil
    import tempfile

    exe = os.path.join(os.path.dirname(sys.executable), "riplmi")
    cli = [exe] if os.path.exists(exe) else [sys.executable, "-m", "riplmi"]
    base = {k: v for k, v in os.environ.items() if k not in ("RIPLMI_CACHE_DIR", "RIPLMI_NO_CACHE", "XDG_CACHE_HOME")}
    base["PYTHONWARNINGS"] = "ignore"
    tmp = tempfile.mkdtemp(prefix="riplmi-bench-run-")
    T: dict[str, list[tuple[float, float]]] = {k: [] for k in ("cli cold", "cli warm", "api cold", "api warm")}
    texts: dict[str, set[str]] = {"cli": set(), "api": set()}
    script = os.path.join(tmp, "api_run.py")
    with open(script, "w") as fh:
        fh.write(API_RUN)
    try:
        for i in range(repeat):
            for who in ("cli", "api") if i % 2 == 0 else ("api", "cli"):
                env = {**base, "XDG_CACHE_HOME": os.path.join(tmp, f"cache-{who}-{i}")}
                rrd = os.path.join(tmp, f"{who}-{i}", "balance.rrd")
                os.makedirs(os.path.dirname(rrd))
                cmd = [*cli, "run", "--save", rrd] if who == "cli" else [sys.executable, script, rrd]
                for state in ("cold", "warm"):
                    first, total, text = _timed_process(cmd, env)
                    T[f"{who} {state}"].append((first, total))
                    lines = text.splitlines()
                    cert = next((ln.strip() for ln in lines if ln.strip().startswith("certificate of the loop")), "")
                    texts[who].add(f"{lines[0].split(' (')[0] if lines else ''} | {cert}")
    except RuntimeError as e:
        out.write(f"bench run: {e}\n")
        return 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    med = {k: (statistics.median(a for a, _ in v), statistics.median(b for _, b in v)) for k, v in T.items()}
    out.write(f"riplmi run --save DIR/balance.rrd against the Python API (riplmi.run with the certificate), each in a "
              f"fresh process, median of {repeat} (interleaved; {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f})\n")
    out.write(f"{'':<10}{'verdict s':>11}{'exit s':>9}\n")
    for k, (first, total) in med.items():
        out.write(f"{k:<10}{first:>11.2f}{total:>9.2f}\n")
    cold, warm = med["cli cold"][1] / med["api cold"][1], med["cli warm"][1] / med["api warm"][1]
    out.write(f"cold/API: {cold:.2f}x (goal <= 2x){'' if cold <= 2 else '  MISSED'}; "
              f"warm/API: {warm:.2f}x (goal <= 1.2x){'' if warm <= 1.2 else '  MISSED'} (each against the API with its "
              f"cache in the same state)\n")
    out.write(f"against the warm API: cold {med['cli cold'][1] / med['api warm'][1]:.2f}x (the certificate's LMIs solved), "
              f"the cold verdict line {med['cli cold'][0] / med['api warm'][1]:.2f}x; the cache saves "
              f"{med['cli cold'][1] - med['cli warm'][1]:.2f} s\n")
    same = len(texts["cli"]) == 1 and texts["cli"] == texts["api"]
    out.write(f"same verdict and certificate, cold and warm, CLI and API: {'yes' if same else 'NO'}\n")
    if not same:
        for who, seen in texts.items():
            out.write("".join(f"  {who}: {t}\n" for t in sorted(seen)))
    return 0 if same else 1

#: long work for ``bench signals``: (setup, work), each seconds to minutes uninterrupted
SIGNAL_WORK = {
    "spectrum (eigenvalue step of side 1200)": (
        "import numpy as np\nA = np.random.default_rng(0).standard_normal((48, 48))",
        "_native.spectral_abscissa(A, 0.1 * A, 1.0, nodes=24)"),
    "Lipschitz sampling (10^7 samples)": (
        "s = _native.System.builtin('example-a')", "s.lipschitz_check(samples=10**7)"),
    "two rollouts of 300 s on two threads": (
        "from riplmi.loop import engine\nfrom riplmi.rig import scenarios\n"
        "rs = [engine.rollout(engine.prepare(scenarios.get('balance').with_(duration=300.0))) for _ in range(2)]",
        "_native.run_rollouts(rs, 2)"),
}


def signals(*, repeat: int = 3, out: TextIO = sys.stdout) -> int:
    """``riplmi bench signals``: how soon long native work answers Ctrl-C (the docs promise
    within a second): a child process starts the work, is sent SIGINT half a second in, and the
    time from the signal to its exit is measured (``repeat`` times each; median and worst). The
    tests check that the work stops; this prints how fast."""
    import os
    import signal
    import subprocess

    env = {**os.environ, "RIPLMI_MAX_SPECTRUM_SIDE": "1300", "RIPLMI_MAX_LIPSCHITZ_SAMPLES": "10000000",
           "PYTHONWARNINGS": "ignore"}
    out.write(f"time from SIGINT to exit (median and worst of {repeat}; load {os.getloadavg()[0]:.2f})\n")
    worst_all = 0.0
    for label, (setup, work) in SIGNAL_WORK.items():
        code = f"import riplmi._native as _native\n{setup}\nprint('ready', flush=True)\n{work}\nprint('finished')\n"
        waits = []
        for _ in range(repeat):
            p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                 text=True, env=env)
            if p.stdout.readline().strip() != "ready":
                p.kill()
                out.write(f"  {label}: the child did not start\n")
                return 1
            time.sleep(0.5)
            t0 = time.perf_counter()
            p.send_signal(signal.SIGINT)
            rest = p.communicate(timeout=600)[0]
            waits.append(time.perf_counter() - t0)
            if "finished" in rest:
                out.write(f"  {label}: finished instead of stopping\n")
                return 1
        worst_all = max(worst_all, max(waits))
        out.write(f"  {label:42s} {1e3 * statistics.median(waits):7.0f} ms  (worst {1e3 * max(waits):.0f} ms)\n")
    out.write(f"worst {1e3 * worst_all:.0f} ms ({'within' if worst_all <= 1.0 else 'BEYOND'} the second promised)\n")
    return 0


def sweep(*, samples: int = 512, out: TextIO = sys.stdout, duration: float = 0.5, chunk: int = 64) -> int:
    """``riplmi bench sweep``: the same Sobol sweep (``samples`` rollouts of ``duration`` s over
    pendulum mass and gear play) on the local engine and on a local Ray cluster of as many CPUs
    as this machine has; rollouts/s of each, the rows compared, Ray's overhead per task, and the
    throughput that N such nodes would reach by these figures."""
    import os
    import shutil
    import tempfile

    from riplmi.loop import closed_loop
    from riplmi.sweeps import dataset
    from riplmi.rig import scenarios
    from riplmi.sweeps import sweep_run

    try:
        import ray
    except ImportError:
        out.write("bench sweep needs ray (pip install 'riplmi[ray]')\n")
        return 1
    from riplmi.sweeps.distributed import noop_overhead

    cores = os.cpu_count() or 1
    table = {"method": "sobol", "samples": samples, "seed": 0, "duration": duration,
             "ranges": {"pendulum_mass_scale": [0.6, 1.6], "play": [0.001, 0.08]}}
    plan = sweep_run._plan(table, scenarios.get("balance"), "bench")
    tmp = tempfile.mkdtemp(prefix="riplmi-bench-sweep-")
    try:
        t0 = time.perf_counter()
        closed_loop.resolve_gain(plan.scenario, plan.scenario.tau)
        t_design = time.perf_counter() - t0
        loc = sweep_run.run(plan, os.path.join(tmp, "local"), engine="local", jobs=cores, chunk=chunk, report=False)
        t0 = time.perf_counter()
        ray.init(num_cpus=cores, include_dashboard=False, logging_level="WARNING", log_to_driver=False)
        t_init = time.perf_counter() - t0
        try:
            ry = sweep_run.run(plan, os.path.join(tmp, "ray"), engine="ray", chunk=chunk, report=False)
            noop = noop_overhead(200)
        finally:
            ray.shutdown()
        same = dataset.read(os.path.join(tmp, "local")).equals(dataset.read(os.path.join(tmp, "ray")))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    ntask = len(ry["tasks"])
    busy = sum(t["wall_s"] for t in ry["tasks"])
    per_core = samples / busy  # rollouts/s of one worker while it runs a chunk
    idle = max(0.0, (ry["wall_s"] * ry["workers"] - busy) / ntask)  # worker time per task outside the chunk
    write = sum(t["write_s"] for t in ry["tasks"]) / ntask
    out.write(f"sweep of {samples} rollouts of {duration:g} s (Sobol over pendulum mass and play), chunks of {chunk}, "
              f"{cores} cores\n")
    out.write(f"  design (once per process):      {t_design:8.2f} s\n")
    out.write(f"  local, {cores} threads:            {loc['wall_s']:8.2f} s  {loc['rate']:8.1f} rollouts/s\n")
    out.write(f"  ray, local cluster of {ry['workers']} CPUs: {ry['wall_s']:8.2f} s  {ry['rate']:8.1f} rollouts/s "
              f"({ry['rate'] / loc['rate']:.2f} of local; cluster start {t_init:.1f} s, not counted)\n")
    out.write(f"  rows equal (bit for bit): {same}\n")
    out.write(f"  ray overhead per task: {1e3 * idle:.1f} ms of worker time outside the chunk (its {chunk} rollouts "
              f"take {1e3 * busy / ntask:.0f} ms; the first task on a worker includes the design); empty tasks: "
              f"{1e3 * noop['throughput_s_per_task']:.2f} ms each in a batch, {1e3 * noop['latency_s_per_task']:.2f} ms "
              f"round trip one at a time; Parquet part write {1e3 * write:.1f} ms\n")
    driver = chunk / (noop["throughput_s_per_task"] + write)  # rollouts/s one driver can take in
    out.write(f"  scaling: a worker runs {per_core:.1f} rollouts/s; N nodes of {cores} cores: about "
              f"min(N x {cores * per_core:.0f}, {driver:.0f}) rollouts/s (the second: one driver's intake at "
              f"{chunk} rollouts a task)\n")
    for n in (1, 4, 16, 64):
        out.write(f"    N = {n:>3}: {min(n * cores * per_core, driver):10.0f} rollouts/s\n")
    return 0 if same else 1


def _sampled_designs(repeat: int, out: TextIO) -> list[tuple[str, bool]]:
    """The second table of ``bench certificates``: ``dd-loop`` designs at the largest certified
    latency for a sample-and-hold of period ``T``, in the fast-varying class (``h(t) ≤ H``, so a
    latency ``H − T``) and the sampled class, each against the exact latency limit of the gain it
    designed (:mod:`riplmi.design.lifted`)."""
    rip = systems.get("rip-linearized")
    plants = [("x' = x + u", np.array([[1.0]]), np.array([[1.0]]), (0.05, 0.1, 0.3), 2.0, 1e-3),
              ("rip-linearized without its A1 term", np.array(rip.A), np.array(rip.B), (0.002, 0.01), 0.2, 1e-4)]
    out.write("designs for a sampled loop (dd-loop at the largest certified latency; exact: the loop lifted over one period)\n\n")
    out.write("| plant | T | class | certified latency | exact latency of its gain | ratio | solve |\n|---|---|---|---|---|---|---|\n")
    goals: list[tuple[str, bool]] = []
    for name, A, B, periods, upper, res in plants:
        n = A.shape[0]
        p = systems.from_matrices(name=name, A=A, B=B, A1=np.zeros((n, n)), C=np.eye(n), L=np.zeros((n, n)), tau=0.0)
        fast = max_loop_delay(p, upper=upper, resolution=res)
        t_fast = _median_time(lambda: max_loop_delay(p, upper=upper, resolution=res), repeat)
        for T in periods:
            t_samp = _median_time(lambda: max_loop_delay(p, upper=upper, resolution=res, period=T), repeat)
            samp = max_loop_delay(p, upper=upper, resolution=res, period=T)
            lat = {}
            for cls, r, t in (("fast-varying", fast, t_fast), ("sampled", samp, t_samp)):
                if not r.feasible:
                    out.write(f"| {name} | {T:g} | {cls} | none | | | {1e3 * t:.0f} ms |\n")
                    continue
                eta = r.loop_delay - T
                lat[cls] = eta
                exact = lifted.latency_limit(A, B, r.F, T, upper=upper + T, resolution=res / 10)
                ex = "none" if exact is None else f"{exact:.4f}"
                ratio = "-" if not exact else f"{eta / exact:.3f}"
                out.write(f"| {name} | {T:g} | {cls} | {eta:.4f} | {ex} | {ratio} | {1e3 * t:.0f} ms |\n")
                goals.append((f"{name}, T = {T:g}, {cls} design: its lifted loop stable at the certified latency",
                              lifted.radius(A, B, r.F, T, eta) < 1.0))
                if exact is not None:
                    goals.append((f"{name}, T = {T:g}, {cls} design: certified latency below the exact one of its gain",
                                  eta < exact))
            if len(lat) == 2:
                goals.append((f"{name}, T = {T:g}: the sampled design certifies at least the fast-varying one's latency",
                              lat["sampled"] >= lat["fast-varying"] - res))
    return goals


def certificates(*, repeat: int = 1, out: TextIO = sys.stdout) -> int:
    """``riplmi bench certificates``: for every built-in delay system (the literature's
    benchmarks, ``riplmi margin --delay-system``), each of its delay classes and, for the
    constant class, the Bessel–Legendre orders 0 to 3 (for the fast-varying class orders 0 to 2,
    for the rate-bounded class orders 0 to 2 at three rates): the exact limit (independent
    of any LMI), the certified window, their ratio, the solve time (median of ``repeat`` cold
    solves, no cache) and the figures the literature reports; then the goals checked on the
    table."""
    import json
    import os
    import platform

    import riplmi._native as _native
    from riplmi.design.certificates import class_label
    from riplmi.design import delay_systems

    out.write(f"certificates of the delay classes, {platform.processor() or platform.machine()}, {os.cpu_count()} cores "
              f"(solve times: median of {repeat}, no cache)\n\n")
    out.write("| system | class | exact | certified | ratio | solve |\n|---|---|---|---|---|---|\n")
    goals: list[tuple[str, bool]] = []
    refs: list[str] = []
    for name in delay_systems.names():
        ds = delay_systems.get(name)
        rate0: dict[float, float] = {}
        fast1: float | None = None
        rate1: dict[float, float] = {}
        for cls in ds.classes:
            variants = ([(o, None) for o in range(4)] if cls == "constant" else
                        [(o, mu) for mu in (0.1, 0.5, 0.9) for o in (0, 1, 2)] if cls == "rate-bounded" else
                        [(0, None)] if cls == "fast-varying" and ds.several else
                        [(0, None), (1, None), (2, None)] if cls == "fast-varying" else [(0, None)])
            for order, rate in variants:
                def solve() -> dict:
                    kw = {} if rate is None else {"rate": rate}
                    if ds.several:
                        delayed = [d.native() for d in ds.delayed]
                        return json.loads(_native.multi_delay_margin(ds.A, delayed, delay_class=cls, order=order,
                                                                     upper=ds.upper))
                    return json.loads(_native.delay_margin(ds.A, ds.Ad, delay_class=cls, order=order, upper=ds.upper, **kw))
                t = _median_time(solve, repeat)
                r = solve()
                e, c = r["exact"], r["certified"]
                if cls in ("sampled", "aperiodic"):
                    exact = "none" if e is None else f"T < {e:.4f}"
                    ratio = None if c is None or not e else c[1] / e
                    cert = "none" if c is None else f"T <= {c[1]:.4f}"
                else:
                    exact = "none" if e is None else (f"h < {e[1]:.4f}" if e[0] == 0 else f"{e[0]:.4f} < h < {e[1]:.4f}")
                    ratio = None if c is None or e is None else c[1] / e[1]
                    cert = "none" if c is None else (f"h <= {c[1]:.4f}" if c[0] == 0 else f"{c[0]:.4f} <= h <= {c[1]:.4f}")
                if cls in ("fast-varying", "rate-bounded", "aperiodic") and exact != "none":
                    exact += " (a bound)"  # constant delays, or periods, are some of the class's
                ratio_s = "-" if ratio is None else f"{ratio:.4f}"
                out.write(f"| {name} | {class_label(cls, order, rate)} | {exact} | {cert} | {ratio_s} | {1e3 * t:.0f} ms |\n")
                if c is not None and e:
                    if cls == "constant" and order == 3 and e[0] == 0:
                        goals.append((f"{name}, constant, N=3: >= 0.99 of exact", ratio >= 0.99))
                    if cls == "constant" and order == 3 and e[0] > 0:
                        lo_ok = c[0] <= e[0] * 1.02
                        hi_ok = c[1] >= e[1] * 0.98
                        goals.append((f"{name}, constant, N=3: window within 2% at both ends", lo_ok and hi_ok))
                    if cls == "sampled":
                        goals.append((f"{name}, sampled (periodic): >= 0.97 of the exact period", ratio >= 0.97))
                    if cls == "fast-varying" and not ds.several and order == 1:
                        fast1 = c[1]
                    if cls == "fast-varying" and not ds.several and order == 2 and fast1 is not None:
                        goals.append((f"{name}, fast-varying: Bessel-Legendre order 2 >= order 1", c[1] >= fast1 - 1e-4 * e[1]))
                    if cls == "rate-bounded" and order == 0:
                        rate0[rate] = c[1]
                    if cls == "rate-bounded" and order == 1 and rate in rate0:
                        # each bisection stops within 1e-4 of the exact top (the default resolution)
                        goals.append((f"{name}, rate-bounded (dh/dt <= {rate:g}): order 1 >= order 0",
                                      c[1] >= rate0[rate] - 1e-4 * e[1]))
                        rate1[rate] = c[1]
                    if cls == "rate-bounded" and order == 2 and rate in rate1:
                        goals.append((f"{name}, rate-bounded (dh/dt <= {rate:g}): Bessel-Legendre order 2 >= order 1",
                                      c[1] >= rate1[rate] - 1e-4 * e[1]))
        if ds.published:
            pub = ", ".join(f"{k} {v:g}" for k, v in ds.published.items())
            out.write(f"| {name} | published [{len(refs) + 1}] | | {pub} | | |\n")
            refs.append(ds.reference)
    out.write("\n")
    for i, ref in enumerate(refs):
        out.write(f"[{i + 1}] {ref}\n")
    out.write("\n")
    goals += _sampled_designs(repeat, out)
    out.write("\n")
    for what, ok in goals:
        out.write(f"goal {'met' if ok else 'MISSED'}: {what}\n")
    return 0 if all(ok for _, ok in goals) else 1
