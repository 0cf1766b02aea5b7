r"""Chapter-2 stand-up trials (thesis §2.3.3): grid, batched execution, metrics, figures.

A ``ch2`` scenario is a grid of trials ``controllers x t_max_nm x k_n_per_m x f_hz``.
Each trial starts at ``[0, 0, theta_start, 0]`` and runs ``duration_s`` at control period
``dt_s`` (RK4 with ``substeps``). Controllers:

* ``lqr``: ``u = sat(-K x)`` everywhere; failure when ``|theta|`` leaves ``fail_deg``
  (the thesis uses 90 deg and k = 0 for this experiment);
* ``energy_pumping``, ``square-``, ``square+``, ``sine-``, ``sine+``: the switching rule
  ``u_S`` inside ``inner_deg``, ``u_D`` outside ``outer_deg``, 0 between, saturated at
  ``T_max``; signs are the thesis's (``-`` = its negative sign).

``K`` is the continuous LQR of the linearization at upright with ``Q = lqr_q I4`` and
``R = lqr_r``; the bumper is inactive there, so ``K`` is the same for every spring.

Metrics per trial: ``success`` (no failure and settled), ``settling_time_s``
(:func:`agents.simulate.settling_time`, the duration when unsuccessful) and
``max_travel_m = max_t |r phi(t)|`` up to the end or the failure.

Trials are grouped by controller and split into chunks that run as batches, one chunk
per task, on an executor's workers (:mod:`learning.executors`: this process, a process
pool, or Ray); every robot's arithmetic is element-wise, so the results do not depend
on the chunking, the number of workers or where they run.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents import PARAM_NAMES, derive_balancer, lqr
from agents.simulate import rollout, settling_time
from learning.executors import InProcess
from scenarios import controllers
from scenarios.controllers import WAVES
from scenarios.errors import ScenarioError
from scenarios.schema import Ch2Scenario

__all__ = ["Trial", "expand", "run_trials", "run", "CSV_COLUMNS"]

CSV_COLUMNS = ("controller", "t_max_nm", "k_n_per_m", "f_hz", "success", "settling_time_s", "max_travel_m")


@dataclass(frozen=True)
class Trial:
    controller: str
    t_max_nm: float
    k_n_per_m: float
    f_hz: float


def expand(sc: Ch2Scenario) -> list[Trial]:
    """All trials of the grid, controller-major, in a fixed order."""
    sw = sc.sweep
    return [
        Trial(c, t, k, f)
        for c in sw.controllers
        for t in sw.t_max_nm
        for k in sw.k_n_per_m
        for f in (sw.f_hz if c in WAVES else (math.nan,))
    ]


def gain(sc: Ch2Scenario) -> np.ndarray:
    """The LQR gain of the scenario's robot at upright."""
    A, B = derive_balancer(sc.params()).linearize()
    K, _, _ = lqr(A, B, sc.protocol.lqr_q * np.eye(4), np.array([[sc.protocol.lqr_r]]))
    return K[0]


def run_trials(sc_dict: dict, K: list[float], trials: list[Trial], keep_trajectory: bool = False) -> dict:
    """Run one chunk of trials that share a controller; returns metric arrays.

    Takes plain data (the scenario as a dict) so it can run in a worker process.
    """
    sc = Ch2Scenario.model_validate(sc_dict)
    pr = sc.protocol
    names = {t.controller for t in trials}
    if len(names) != 1:
        raise ValueError("a chunk must hold one controller")
    t_max = np.array([t.t_max_nm for t in trials])
    f = np.array([t.f_hz for t in trials])
    model = derive_balancer(sc.params())
    P = model.param_rows([sc.params(t.k_n_per_m) for t in trials])
    ctrl = controllers.build(trials[0].controller, np.asarray(K), t_max, f, pr)
    x0 = np.zeros((len(trials), 4))
    x0[:, 2] = math.radians(pr.theta_start_deg)
    n_steps = int(round(pr.duration_s / pr.dt_s))
    r = rollout(model, ctrl, x0, pr.dt_s, n_steps, pr.substeps, P, theta_bounds_rad=math.radians(pr.fail_deg))
    ts, ok = settling_time(r.t_s, r.x[:, :, 2], r.failed_at, math.radians(pr.band_deg), pr.hold_s)
    travel = np.abs(r.x[:, :, 0]).max(axis=1) * P[:, PARAM_NAMES.index("wheel_radius_m")]
    out = {"success": ok.tolist(), "settling_time_s": ts.tolist(), "max_travel_m": travel.tolist()}
    if keep_trajectory:
        out["trajectory"] = {"t_s": r.t_s.tolist(), "x": r.x[0].tolist(), "u": r.u[0].tolist()}
    return out


#: the most trial-steps one chunk holds (a rollout keeps every step's state: about 40 B
#: per trial-step, so 400 MB per worker at most)
_CHUNK_STEPS = 10_000_000


def _chunks(trials: list[Trial], workers: int, n_steps: int = 1000) -> list[list[int]]:
    groups: dict[str, list[int]] = {}
    for i, t in enumerate(trials):
        groups.setdefault(t.controller, []).append(i)
    size = max(8, math.ceil(len(trials) / max(1, 4 * workers)))
    size = min(size, max(8, _CHUNK_STEPS // max(1, n_steps)))
    return [idx[j : j + size] for idx in groups.values() for j in range(0, len(idx), size)]


#: the sweep's checkpoint in the run's partial folder: a header line with the chunks,
#: then one line per completed chunk (a line cut short by a kill is ignored: that chunk
#: runs again)
CHECKPOINT = "sweep_chunks.jsonl"


_METRICS = ("success", "settling_time_s", "max_travel_m")


def _covers(chunks, n: int) -> bool:
    """Whether ``chunks`` (from a checkpoint) is a partition of the trials 0 .. n-1."""
    if not isinstance(chunks, list) or not all(isinstance(c, list) and c for c in chunks):
        return False
    flat = [i for c in chunks for i in c]
    return all(isinstance(i, int) and not isinstance(i, bool) for i in flat) and sorted(flat) == list(range(n))


def _read_chunks(folder: Path | None):
    """The chunks and completed results a killed sweep left, or (None, {})."""
    path = None if folder is None else folder / CHECKPOINT
    if path is None or not path.is_file():
        return None, {}
    from untrusted import UntrustedError, loads

    lines = path.read_bytes().split(b"\n")
    try:
        chunks = loads(lines[0], f"{path} line 1", max_depth=4)["chunks"]
        done = {}
        for k, line in enumerate(lines[1:], start=2):
            try:
                rec = loads(line, f"{path} line {k}", max_bytes=1 << 26, max_depth=6)
                chunk, result = rec["chunk"], rec["result"]
            except (UntrustedError, KeyError, TypeError):  # a line a kill cut short: run that chunk again
                continue
            if (
                isinstance(chunk, int) and not isinstance(chunk, bool) and 0 <= chunk < len(chunks)
                and isinstance(result, dict)
                and all(isinstance(result.get(key), list) and len(result[key]) == len(chunks[chunk]) for key in _METRICS)
            ):  # fmt: skip
                done[chunk] = result
    except (UntrustedError, KeyError, TypeError, ValueError) as exc:
        raise ScenarioError(f"--resume: {path}: not a sweep checkpoint ({exc})") from None
    return chunks, done


def execute(
    sc: Ch2Scenario, executor=None, progress=None, checkpoint: Path | None = None
) -> tuple[list[Trial], dict, dict | None]:
    """Run every trial on ``executor`` (default: this process); returns (trials, metrics
    as column lists, trajectory or None).

    With ``checkpoint`` (a folder), every completed chunk is appended to
    :data:`CHECKPOINT` there, and the chunks already in it are not run again."""
    executor = executor or InProcess()
    trials = expand(sc)
    K = gain(sc).tolist()
    single = len(trials) == 1
    chunks, done = _read_chunks(checkpoint)
    if chunks is not None and not _covers(chunks, len(trials)):
        raise ScenarioError(f"--resume: {checkpoint / CHECKPOINT}: its chunks are not this sweep's trials")
    log = None
    if chunks is None:
        chunks = _chunks(trials, executor.workers, int(round(sc.protocol.duration_s / sc.protocol.dt_s)))
        if checkpoint is not None:
            log = (checkpoint / CHECKPOINT).open("w", encoding="utf-8")
            log.write(json.dumps({"chunks": chunks}) + "\n")
            log.flush()
    elif checkpoint is not None:
        log = (checkpoint / CHECKPOINT).open("a", encoding="utf-8")
        log.write("\n")  # ends a line a kill cut short (an empty line is skipped on reading)
    sc_dict = sc.model_dump(mode="json")
    results: list[dict | None] = [done.get(ci) for ci in range(len(chunks))]
    todo = [ci for ci in range(len(chunks)) if results[ci] is None]
    if progress and len(todo) < len(chunks):
        progress(sum(len(chunks[ci]) for ci in range(len(chunks)) if results[ci] is not None))

    def finish(ci, res):
        results[ci] = res
        if log is not None:
            log.write(json.dumps({"chunk": ci, "result": res}, allow_nan=False) + "\n")
            log.flush()
        if progress:
            progress(len(chunks[ci]))

    try:
        if len(todo) <= 1:
            executor = InProcess()  # one chunk: no worker to start
        items = [(sc_dict, K, [trials[i] for i in chunks[ci]], single) for ci in todo]
        for ci, res in zip(todo, executor.imap(run_trials, items)):
            finish(ci, res)
    finally:
        if log is not None:
            log.close()
    metrics = {key: [None] * len(trials) for key in _METRICS}
    trajectory = None
    for idx, res in zip(chunks, results):
        for key in metrics:
            for j, i in enumerate(idx):
                metrics[key][i] = res[key][j]
        trajectory = res.get("trajectory", trajectory)
    return trials, metrics, trajectory


def summarize(sc: Ch2Scenario, trials: list[Trial], metrics: dict) -> dict:
    """Minimal successful T_max and best frequency per controller, the example's time."""
    per: dict[str, dict] = {}
    for c in sc.sweep.controllers:
        idx = [i for i, t in enumerate(trials) if t.controller == c]
        ok = [i for i in idx if metrics["success"][i]]
        entry: dict = {
            "trials": len(idx),
            "successes": len(ok),
            "success_rate": len(ok) / len(idx),
            "min_t_max_nm": min((trials[i].t_max_nm for i in ok), default=None),
        }
        if ok:
            entry["mean_settling_time_s"] = float(np.mean([metrics["settling_time_s"][i] for i in ok]))
        if c in WAVES and len(sc.sweep.f_hz) > 1:
            rates = {}
            for f in sc.sweep.f_hz:
                fi = [i for i in idx if trials[i].f_hz == f]
                rates[f] = sum(metrics["success"][i] for i in fi) / len(fi)
            entry["success_rate_by_f_hz"] = {str(f): r for f, r in rates.items()}
            entry["best_f_hz"] = max(rates, key=lambda f: (rates[f], -f))
            if len(sc.sweep.t_max_nm) > 1:  # which frequency wins at each torque limit
                best = {}
                for tm in sc.sweep.t_max_nm:
                    by_f = {}
                    for f in sc.sweep.f_hz:
                        fi = [i for i in idx if trials[i].f_hz == f and trials[i].t_max_nm == tm]
                        by_f[f] = sum(metrics["success"][i] for i in fi) / len(fi)
                    top = max(by_f.values())
                    best[str(tm)] = [f for f in sc.sweep.f_hz if by_f[f] == top] if top > 0 else []
                entry["best_f_hz_by_t_max"] = best
        per[c] = entry
    summary: dict = {"scenario": sc.scenario.name, "n_trials": len(trials), "controllers": per}
    if sc.thesis:
        summary["thesis"] = dict(sc.thesis)
    if len(trials) == 1:
        summary["example"] = {
            "controller": trials[0].controller,
            "t_max_nm": trials[0].t_max_nm,
            "k_n_per_m": trials[0].k_n_per_m,
            "f_hz": None if math.isnan(trials[0].f_hz) else trials[0].f_hz,
            "success": metrics["success"][0],
            "settling_time_s": metrics["settling_time_s"][0],
            "max_travel_m": metrics["max_travel_m"][0],
        }
    return summary


def write_outputs(out: Path, sc: Ch2Scenario, trials, metrics, summary, trajectory) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    path = out / "sweep.csv"
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for i, t in enumerate(trials):
            w.writerow(
                [
                    t.controller,
                    f"{t.t_max_nm:.10g}",
                    f"{t.k_n_per_m:.10g}",
                    "" if math.isnan(t.f_hz) else f"{t.f_hz:.10g}",
                    int(metrics["success"][i]),
                    f"{metrics['settling_time_s'][i]:.6g}",
                    f"{metrics['max_travel_m'][i]:.6g}",
                ]
            )
    written.append(path)
    path = out / "summary.json"
    path.write_text(json.dumps(summary, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    written.append(path)
    if trajectory is not None:
        path = out / "trajectory.csv"
        x = np.asarray(trajectory["x"])
        u = np.asarray(trajectory["u"] + [float("nan")])
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t_s", "phi_deg", "phi_dot_deg_s", "theta_deg", "theta_dot_deg_s", "u_nm"])
            for k, t in enumerate(trajectory["t_s"]):
                w.writerow([f"{t:.6g}", *(f"{v:.8g}" for v in np.degrees(x[k])), f"{u[k]:.8g}"])
        written.append(path)
    from scenarios import plots  # matplotlib only when writing figures

    written += plots.ch2_figures(out, sc, trials, metrics, trajectory)
    return written


def run(sc: Ch2Scenario, out: Path, executor=None, progress=None) -> dict:
    """Run the sweep into ``out`` (the run's partial folder: completed chunks are kept in
    it, and a resumed run does not repeat them) on ``executor`` (default: this process)."""
    out.mkdir(parents=True, exist_ok=True)
    trials, metrics, trajectory = execute(sc, executor, progress, checkpoint=out)
    summary = summarize(sc, trials, metrics)
    write_outputs(out, sc, trials, metrics, summary, trajectory)
    (out / CHECKPOINT).unlink(missing_ok=True)
    return summary
