"""Figures in the thesis's style for scenario results (matplotlib, Agg backend, PNG).

Chapter 3 (:func:`ch3_figures`): learning curves of the batch-mean return, mean and
standard error over independent runs per method, and the discarded samples per
iteration (Fig. 28, 30, 32 b).

Chapter 2 (:func:`ch2_figures`) picks the figure from what the grid varies:

* only ``t_max_nm`` (Fig. 8): settling time and maximal wheel travel against T_max;
* ``t_max_nm`` x ``k_n_per_m`` (Fig. 9-10) or ``f_hz`` x ``k_n_per_m`` (Fig. 11): one
  grey heatmap of settling time per controller, black = 10 s = failure, white = fast;
* a single trial (Fig. 12): theta and phi in degrees and the torque against time.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _heatmap(ax, xs, ys, grid, duration, xlabel, ylabel, title):
    im = ax.imshow(
        grid,
        origin="lower",
        aspect="auto",
        cmap="gray_r",
        vmin=0,
        vmax=duration,
        extent=(-0.5, len(xs) - 0.5, -0.5, len(ys) - 0.5),
    )
    ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs], rotation=90, fontsize=7)
    ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys], fontsize=7)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    return im


def ch2_figures(out: Path, sc, trials, metrics, trajectory) -> list[Path]:
    sw, pr = sc.sweep, sc.protocol
    written: list[Path] = []
    st = np.asarray(metrics["settling_time_s"], dtype=float)
    travel = np.asarray(metrics["max_travel_m"], dtype=float)
    if trajectory is not None:
        t = np.asarray(trajectory["t_s"])
        x = np.asarray(trajectory["x"])
        u = np.asarray(trajectory["u"])
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        a1.plot(t, np.degrees(x[:, 2]), label="theta (deg)")
        a1.plot(t, np.degrees(x[:, 0]), label="phi (deg)")
        a1.axhline(pr.band_deg, color="k", lw=0.5, ls=":")
        a1.axhline(-pr.band_deg, color="k", lw=0.5, ls=":")
        a1.legend(fontsize=8)
        a1.set_ylabel("angle (deg)")
        tr = trials[0]
        f_txt = "" if math.isnan(tr.f_hz) else f", f = {tr.f_hz:g} Hz"
        a1.set_title(
            f"{tr.controller}: T_max = {tr.t_max_nm:g} Nm, k = {tr.k_n_per_m:g} N/m{f_txt}; "
            f"settling {st[0]:.2f} s",
            fontsize=9,
        )
        a2.plot(t[:-1], u, lw=0.8)
        a2.set_ylabel("u = T_L + T_R (Nm)")
        a2.set_xlabel("t (s)")
        path = _save(fig, out / "trajectory.png")
        return [path]

    for c in sw.controllers:
        idx = [i for i, tr in enumerate(trials) if tr.controller == c]
        tm = sorted({trials[i].t_max_nm for i in idx})
        ks = sorted({trials[i].k_n_per_m for i in idx})
        fs = sorted({trials[i].f_hz for i in idx if not math.isnan(trials[i].f_hz)})
        if len(tm) > 1 and len(ks) == 1 and len(fs) <= 1:
            fig, (a1, a2) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
            a1.plot([trials[i].t_max_nm for i in idx], st[idx], "k.-")
            a1.set_ylabel("settling time (s)")
            a1.set_title(f"{c}, k = {ks[0]:g} N/m", fontsize=9)
            a2.plot([trials[i].t_max_nm for i in idx], travel[idx], "k.-")
            a2.set_ylabel("max |x| (m)")
            a2.set_xlabel("T_max (Nm)")
            path = _save(fig, out / f"{c}_t_max.png")
            written.append(path)
            continue
        for axis_name, values, attr, label in (("t_max", tm, "t_max_nm", "T_max (Nm)"), ("f", fs, "f_hz", "f (Hz)")):
            if len(values) < 2 or len(ks) < 2:
                continue
            for other_val in (fs or [math.nan]) if axis_name == "t_max" else tm:
                grid = np.full((len(ks), len(values)), np.nan)
                for i in idx:
                    tr = trials[i]
                    other = tr.f_hz if axis_name == "t_max" else tr.t_max_nm
                    same = (math.isnan(other) and math.isnan(other_val)) or other == other_val
                    if same:
                        grid[ks.index(tr.k_n_per_m), values.index(getattr(tr, attr))] = st[i]
                if np.all(np.isnan(grid)):
                    continue
                fig, ax = plt.subplots(figsize=(6, 3.6))
                fixed = (
                    ""
                    if (axis_name == "t_max" and math.isnan(other_val))
                    else (f", f = {other_val:g} Hz" if axis_name == "t_max" else f", T_max = {other_val:g} Nm")
                )
                im = _heatmap(ax, values, ks, grid, pr.duration_s, label, "k (N/m)", f"{c}: settling time (s){fixed}")
                fig.colorbar(im, ax=ax)
                tag = "" if (axis_name == "t_max" and math.isnan(other_val)) else f"_{other_val:g}"
                path = _save(fig, out / f"{c}_{axis_name}_k{tag}.png")
                written.append(path)
    return written


def ch3_figures(out: Path, sc, rows: list[dict]) -> list[Path]:
    """Learning curves (mean +- standard error over runs) and discarded samples."""
    written = []
    ex = sc.experiment
    its = np.arange(1, ex.iterations + 1)
    stats = {}
    for m in sc.method:
        R = np.full((ex.runs, ex.iterations), np.nan)
        D = np.zeros((ex.runs, ex.iterations))
        for r in rows:
            if r["method"] == m.label and r["iteration"] > 0:
                R[r["run"], r["iteration"] - 1] = r["return_mean"]
                D[r["run"], r["iteration"] - 1] = r["discarded"]
        stats[m.label] = (R, D)
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for label, (R, _) in stats.items():
        mean = R.mean(axis=0)
        se = R.std(axis=0, ddof=1) / np.sqrt(len(R)) if len(R) > 1 else np.zeros_like(mean)
        ax.plot(its, mean, label=label)
        ax.fill_between(its, mean - se, mean + se, alpha=0.25)
    ax.set_xlabel("iteration (update)")
    ax.set_ylabel("return (batch mean)")
    ax.set_title(f"{sc.scenario.name}: {ex.task}, {ex.runs} runs, mean +- s.e.", fontsize=9)
    ax.legend(fontsize=7)
    path = _save(fig, out / "curves.png")
    written.append(path)
    if ex.record_returns:
        for m in sc.method:
            per_it = [r["returns"] for r in rows if r["method"] == m.label and r["run"] == 0 and r["iteration"] > 0]
            fig, ax = plt.subplots(figsize=(6.5, 3.5))
            ax.boxplot(per_it, positions=its, widths=0.6, flierprops={"markersize": 2})
            ax.set_xlabel("iteration (update)")
            ax.set_ylabel("episode return")
            ax.set_title(f"{m.label}: return distribution of run 0", fontsize=9)
            safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in m.label)
            path = _save(fig, out / f"returns_{safe}.png")
            written.append(path)
    if any(D.any() for _, D in stats.values()):
        fig, ax = plt.subplots(figsize=(6.5, 3.5))
        for label, (_, D) in stats.items():
            ax.plot(its, D.mean(axis=0), label=label)
        ax.set_xlabel("iteration (update)")
        ax.set_ylabel("discarded samples (of N)")
        ax.legend(fontsize=7)
        path = _save(fig, out / "discarded.png")
        written.append(path)
    return written


def weights_figure(out: Path, R, table: dict) -> Path:
    """Fig. 26: normalized weights by rank for each weighting."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ranks = np.arange(1, len(R) + 1)
    width = 0.8 / len(table)
    for j, (name, w) in enumerate(table.items()):
        ax.bar(ranks + (j - (len(table) - 1) / 2) * width, w, width, label=name)
    ax.set_xlabel("rank of the return (1 = best)")
    ax.set_ylabel("normalized weight")
    ax.set_xticks(ranks)
    ax.legend(fontsize=8)
    path = _save(fig, out / "weights.png")
    return path


def population_figure(out: Path, metrics: list) -> Path:
    """Alive robots, mean battery, and cumulative charges and matings over time."""
    m = np.asarray(metrics, dtype=float).reshape(-1, 9)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2))
    t = m[:, 0] / 60
    axes[0].plot(t, m[:, 1], "k-")
    axes[0].set(xlabel="time (min)", ylabel="robots alive")
    axes[1].plot(t, m[:, 2], "k-")
    axes[1].set(xlabel="time (min)", ylabel="mean battery level", ylim=(0, 1.05))
    axes[2].plot(t, m[:, 4], "g-", label="charges")
    axes[2].plot(t, m[:, 5], "b--", label="handshakes attempted")
    axes[2].plot(t, m[:, 6], "r-", label="matings completed")
    axes[2].set(xlabel="time (min)", ylabel="cumulative count")
    axes[2].legend(fontsize=8)
    return _save(fig, out / "population.png")
