r"""A population of balancers living in one room (the embodied-evolution setting of the
Cyber Rodent line, thesis §1.3 and §7): every robot runs the stack balance < mate <
forage, so it forages when hungry and mates when fed; genomes pass by QR codes.

Every robot starts with the hand-written mate (approach) genes of
:mod:`behaviours.layers`, each gene perturbed by ``genome.spread`` (relative, seeded).
Roles alternate (even robots send, odd ones receive) and swap after each completed
mating, after ``genome.cooldown_s``. A receiver that decodes a valid genome records it
and, by ``genome.rule``, adopts it (``adopt``), averages it with its own (``mix``) or
only records it (``record``); a sender's payload always carries its current genes.

A charge is counted when charging starts after at least 2 s off the plate.

Outputs: ``metrics.csv`` (every simulated second: ``t_s, alive, mean_battery, charging,
charges, attempts, completions, diversity``), ``events.csv`` (``t_s, event, robot,
partner, battery``; events: charge, attempt, mating, death), ``summary.json`` (alive
fraction at the end, charges per robot-minute, handshakes attempted and completed,
battery at mating, lifespans, genome diversity at the start and the end) and
``population.png``. Genome diversity is the mean over genes of the population's standard
deviation divided by the gene's initial mean magnitude.

Resume: at every simulated minute the world's pymunk space is rebuilt (its contact
caches cleared) and the whole state (world, observer, stack, counters) is kept in the
run's partial folder; ``phonebots run ... --resume`` continues a killed run from it, to
byte-identical outputs.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from agents.battery import BatteryParams
from agents.snapshot import pack, unpack
from arena.sensors.observer import Observer
from arena.layer_tasks import FROZEN_BALANCE
from arena.layer_tasks import HAND_GENES as _HAND
from arena.world import ArenaConfig, World
from behaviours.genome import Genome, encode
from behaviours.layers import Balance, Forage, Mate, Stack
from scenarios.checkpoints import read_checkpoint, write_checkpoint
from scenarios.errors import ScenarioError

#: the population's state at its last completed simulated minute, in the run's partial folder
CHECKPOINT = "population_checkpoint.json"

#: The hand-written genes the population starts from (docs/behaviours.md).
HAND_GENES = np.array(_HAND)


def _diversity(genes: np.ndarray, alive: np.ndarray) -> float:
    if alive.sum() < 2:
        return 0.0
    scale = np.maximum(np.abs(HAND_GENES), 1.0)
    return float(np.mean(genes[alive].std(axis=0) / scale))


def run(sc, out: Path, progress=None) -> dict:
    wc, gc = sc.world, sc.genome
    n = wc.n_robots
    rng = np.random.default_rng(wc.seed)
    cfg = ArenaConfig(
        n_robots=n,
        n_chargers=wc.n_chargers,
        size_m=tuple(wc.size_m),
        start="upright",
        battery=BatteryParams(capacity_wh=wc.battery_wh),
        battery_level=wc.battery_level,
    )
    world = World(cfg, rng)
    obs = Observer(world, vision=wc.vision, read_qr=True)
    genes = HAND_GENES * (1.0 + gc.spread * rng.standard_normal((n, HAND_GENES.size)))
    genes[:, 12:] = HAND_GENES[12:]  # the CPG genes stay: they stand the robot up
    roles = np.where(np.arange(n) % 2 == 0, Mate.SENDER, Mate.RECEIVER)
    ids = [f"robot_{i}" for i in range(n)]
    payloads = [encode(Genome(ids[i], "mate", tuple(genes[i]))) for i in range(n)]
    mate = Mate(genes.copy(), roles=roles, payload=payloads)
    forage = Forage(tuple(HAND_GENES), low_leds=wc.hungry_leds)
    stack = Stack([Balance(FROZEN_BALANCE), mate, forage])
    stack.reset(n)
    steps = int(round(wc.minutes * 60 / cfg.dt_s))
    per_s = int(round(1.0 / cfg.dt_s))
    events, metrics = [], []
    charges = attempts = completions = 0
    was_charging = np.zeros(n, dtype=bool)
    last_charging = np.full(n, -np.inf)
    was_showing = np.zeros(n, dtype=bool)
    done_at = np.full(n, np.nan)
    died_at = np.full(n, np.nan)
    battery_at_mating = []
    diversity0 = _diversity(genes, world.alive)
    minute = int(round(60.0 / cfg.dt_s))
    first = 0
    saved = read_checkpoint(out / CHECKPOINT, max_depth=12)
    if saved is not None:
        try:
            world.restore(saved["world"])
            obs.restore(saved["observer"])
            stack.restore(saved["stack"])
            loop = {k: unpack(v) for k, v in saved["loop"].items()}
            first = int(saved["step"])
            if not 0 < first < steps:
                raise ValueError(f"step must lie in (0, {steps}), got {first}")
            genes, charges, attempts, completions = loop["genes"], loop["charges"], loop["attempts"], loop["completions"]
            was_charging, last_charging, was_showing = loop["was_charging"], loop["last_charging"], loop["was_showing"]
            done_at, died_at, battery_at_mating = loop["done_at"], loop["died_at"], loop["battery_at_mating"]
            events, metrics = [tuple(e) for e in loop["events"]], [tuple(m) for m in loop["metrics"]]
        except (KeyError, TypeError, ValueError, OverflowError, AttributeError) as exc:
            raise ScenarioError(f"--resume: {out / CHECKPOINT}: not a population checkpoint ({exc!r})") from None
        if progress:
            progress(first // per_s)
    for step in range(first, steps):
        t = step * cfg.dt_s
        o = obs.observe()
        cmd = stack.act(o, [None if q is None else q[1] for q in obs.qr])
        for i, text in enumerate(cmd.payloads or ()):
            if text is not None:
                world.payloads[i] = text
        died = world.step(cmd.motors, cmd.screen)
        obs.after_step()
        level = world.batteries.level
        for i in np.flatnonzero(died):
            died_at[i] = t
            events.append((t, "death", i, -1, 0.0))
        # a charge: charging starts after at least 2 s off the plate (a robot that rocks
        # on the plate's edge is not counted again)
        new_charge = world.charging & ~was_charging & (t - last_charging > 2.0)
        for i in np.flatnonzero(new_charge):
            charges += 1
            events.append((t, "charge", i, -1, float(level[i])))
        last_charging = np.where(world.charging, t, last_charging)
        was_charging = world.charging.copy()
        showing = (world.screens == 3) & world.alive
        for i in np.flatnonzero(showing & ~was_showing):
            attempts += 1
            events.append((t, "attempt", i, -1, float(level[i])))
        was_showing = showing
        # a receiver that got a genome: record it, apply the rule
        for i in np.flatnonzero(mate.completed & np.isnan(done_at) & (mate.roles_n == Mate.RECEIVER)):
            g = mate.received[i]
            partner = ids.index(g.id) if g is not None and g.id in ids else -1
            completions += 1
            battery_at_mating.append(float(level[i]))
            events.append((t, "mating", i, partner, float(level[i])))
            if g is not None and len(g.theta) == HAND_GENES.size:
                new = np.asarray(g.theta, dtype=float)
                if gc.rule == "adopt":
                    genes[i] = new
                elif gc.rule == "mix":
                    genes[i] = 0.5 * (genes[i] + new)
                mate.set_params([i], genes[i])
                mate.payload[i] = encode(Genome(ids[i], "mate", tuple(genes[i])))
        finished = (mate.completed | mate.failed) & np.isnan(done_at)
        done_at[finished] = t
        # after the cooldown, swap roles and try again
        ready = ~np.isnan(done_at) & (t - done_at >= gc.cooldown_s) & world.alive
        if ready.any():
            rows = np.flatnonzero(ready)
            mate.rearm(rows, 1 - mate.roles_n[rows])
            done_at[rows] = np.nan
        if (step + 1) % per_s == 0:
            metrics.append(
                (
                    round(t + cfg.dt_s, 3),
                    int(world.alive.sum()),
                    float(level[world.alive].mean()) if world.alive.any() else 0.0,
                    int(world.charging.sum()),
                    charges,
                    attempts,
                    completions,
                    _diversity(genes, world.alive),
                )
            )
            if progress:
                progress(1)
        if (step + 1) % minute == 0 and step + 1 < steps:
            # every simulated minute, resumed or not: pymunk's contact caches are cleared
            # (a snapshot does not hold them), then the state is kept
            world.sync()
            loop = dict(genes=genes, charges=charges, attempts=attempts, completions=completions,
                        was_charging=was_charging, last_charging=last_charging, was_showing=was_showing,
                        done_at=done_at, died_at=died_at, battery_at_mating=battery_at_mating,
                        events=events, metrics=metrics)  # fmt: skip
            write_checkpoint(out / CHECKPOINT, {"step": step + 1, "world": world.snapshot(), "observer": obs.snapshot(),
                                    "stack": stack.snapshot(), "loop": {k: pack(v) for k, v in loop.items()}})  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    with (out / "metrics.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("t_s", "alive", "mean_battery", "charging", "charges", "attempts", "completions", "diversity"))
        w.writerows(metrics)
    with (out / "events.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("t_s", "event", "robot", "partner", "battery"))
        w.writerows((f"{e[0]:.3f}", e[1], e[2], e[3], f"{e[4]:.4f}") for e in events)
    minutes = steps * cfg.dt_s / 60
    lifespans = np.where(np.isnan(died_at), steps * cfg.dt_s, died_at)
    summary = {
        "scenario": sc.scenario.name,
        "simulated_minutes": minutes,
        "robots": n,
        "alive_fraction_end": float(world.alive.mean()),
        "charges": charges,
        "charges_per_robot_minute": charges / (n * minutes),
        "handshakes_attempted": attempts,
        "handshakes_completed": completions,
        "battery_at_mating": {
            "mean": float(np.mean(battery_at_mating)) if battery_at_mating else None,
            "n": len(battery_at_mating),
        },
        "lifespan_s": {
            "min": float(lifespans.min()),
            "median": float(np.median(lifespans)),
            "died": int(np.isfinite(died_at).sum()),
        },
        "genome_diversity": {"start": diversity0, "end": _diversity(genes, world.alive)},
        "genome_rule": gc.rule,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    from scenarios import plots

    plots.population_figure(out, metrics)
    (out / CHECKPOINT).unlink(missing_ok=True)
    return summary
