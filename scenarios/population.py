r"""A population of balancers living in one room (the embodied-evolution setting of the
Cyber Rodent line, thesis §1.3 and §7): every robot runs the stack of ``[stack]``, by
default balance < mate < forage (:attr:`Population.default_stack`), so it forages when
hungry and mates when fed; genomes pass by QR codes. The run is a
:class:`arena.scenario.Scenario` stepped by :func:`arena.scenario.run_stack`; its
bookkeeping visits the events of a period (deaths, charges, attempts, matings), not
the robots.

The genome is the learned layer's genes (``stack.learned``, the mate layer, whose
handshake passes them). Every robot starts with that layer's parameters in the stack
(by default the hand-written genes, :data:`arena.scenario.HAND_GENES`), each gene but
the CPG's (omega, beta: they stand the robot up) perturbed by ``genome.spread``
(relative, seeded). With ``genome.bundle`` (a bundle file, relative to the scenario
file's folder: say the ``stack.json`` of ``phonebots run stack``) every layer of the
stack that the bundle holds starts from the bundle's parameters instead (the mate
layer, which it must hold, and the others it has; the options stay ``[stack]``'s).
Roles alternate (even robots send, odd ones receive) and swap after each completed
mating, after ``genome.cooldown_s``. A receiver that decodes a valid genome records it
and, by ``genome.rule``, adopts it (``adopt``), averages it with its own (``mix``) or
only records it (``record``); a sender's payload always carries its current genes.

A charge is counted when charging starts after at least 2 s off the plate. A contact
is a robot-period in which a living robot touches a wall, an obstacle or another robot,
dead or alive (:func:`arena.sensors.range.touching`: within 1 mm of its footprint).

Outputs: ``metrics.csv`` (every simulated second: ``t_s, alive, mean_battery, charging,
charges, attempts, completions, diversity, contacts``; the counts cumulative), ``events.csv`` (``t_s, event, robot,
partner, battery``; events: charge, attempt, mating, death), ``summary.json`` (alive
fraction at the end, charges per robot-minute, the time spent charging (robot-seconds:
robots pushed on and off a plate start many short charges, so the count alone
overstates foraging), handshakes attempted and completed,
contacts in robot-periods and as a fraction of the living robots' periods, battery at
mating, lifespans, genome diversity at the start and the end) and
``population.png``. Genome diversity is the mean over genes of the population's standard
deviation divided by the gene's initial mean magnitude.

Resume: at every simulated minute the world's pymunk space is rebuilt (its contact
caches cleared) and the whole state (world, observer, stack, counters) is kept in the
run's partial folder; ``phonebots run ... --resume`` continues a killed run from it, to
byte-identical outputs.

Elsewhere: :func:`run_on` runs the population as one task of an executor (``phonebots
run ... --executor ray``: on a node of a Ray cluster, in a temporary folder there); its
output files come back as bytes, the same bytes as a run here. Its minute checkpoints
stay on that node: a task that Ray runs again after its node died starts from the
beginning.
"""

from __future__ import annotations

import csv
import json
import tempfile
from pathlib import Path

import numpy as np

from agents.battery import BatteryParams
from agents.imu import ImuParams
from agents.snapshot import pack, unpack
from arena.scenario import Scenario, StackError, run_stack
from arena.sensors.range import touching
from arena.world import ArenaConfig
from behaviours.layers import spec
from behaviours.genome import Genome, encode
from behaviours.stack import LAYER_CLASSES
from scenarios.checkpoints import read_checkpoint, write_checkpoint
from scenarios.errors import ScenarioError

__all__ = ["CHECKPOINT", "Population", "run", "run_on"]

#: the population's state at its last completed simulated minute, in the run's partial folder
CHECKPOINT = "population_checkpoint.json"

#: the genes that stay as the stack gives them (the CPG's: they stand the robot up)
_KEPT_GENES = ("omega", "beta")


class Population(Scenario):
    """A population scenario (module docstring): the world of ``[world]`` (one room,
    robots upright where the layout puts them), the stack of ``[stack]``, roles
    alternating (even robots send), every robot's QR payload its genome."""

    name = "population"
    read_qr = True
    imu = ImuParams()  # tilt and rate as the phone's IMU gives them (agents.imu)
    default_stack = {
        "layers": [
            {"name": "balance", "params": "hand"},
            {"name": "mate", "params": "hand"},
            {"name": "forage", "params": "hand", "options": {"low_leds": 2}},
        ],
        "learned": "mate",
    }

    @classmethod
    def check_stack(cls, stack) -> None:
        super().check_stack(stack)
        if stack.learned != "mate":
            raise StackError("learned", f"must be 'mate', got {stack.learned!r}: a population's genome is the mate layer's genes, which its QR handshake passes")

    def __init__(self, sc) -> None:
        super().__init__(sc.stack_spec)
        self.world_table = sc.world
        self.sensor_seed = int(sc.world.seed)
        self.vision = sc.world.vision
        self.ids = [f"robot_{i}" for i in range(sc.world.n_robots)]

    def config(self, n_rooms: int = 1) -> ArenaConfig:
        wc = self.world_table
        return ArenaConfig(
            n_robots=wc.n_robots,
            n_chargers=wc.n_chargers,
            size_m=tuple(wc.size_m),
            n_rooms=n_rooms,
            start="upright",
            battery=BatteryParams(capacity_wh=wc.battery_wh),
            battery_level=wc.battery_level,
        )

    def make_layer(self, use, params, n):
        if use.name != "mate":
            return super().make_layer(use, params, n)
        mate = LAYER_CLASSES["mate"]
        roles = np.where(np.arange(n) % 2 == 0, mate.SENDER, mate.RECEIVER)
        payloads = [encode(Genome(self.ids[i], use.name, tuple(params[i]))) for i in range(n)]
        return mate(params, roles=roles, payload=payloads, **use.options)


def _diversity(genes: np.ndarray, alive: np.ndarray, base: np.ndarray) -> float:
    if alive.sum() < 2:
        return 0.0
    scale = np.maximum(np.abs(base), 1.0)
    return float(np.mean(genes[alive].std(axis=0) / scale))


class _Life:
    """The run's bookkeeping after each period (:func:`run_stack`'s ``on_step``): the
    events of the period, the genome rule, the metrics every simulated second and the
    checkpoint every simulated minute. :data:`STATE` is what a checkpoint keeps."""

    STATE = ("genes", "charges", "attempts", "completions", "contacts", "alive_periods", "charging_periods", "was_charging",
             "last_charging", "was_showing", "done_at", "died_at", "battery_at_mating", "events", "metrics")  # fmt: skip

    def __init__(self, pop, sc, world, observer, stack, genes, base, out, progress) -> None:
        n = world.n
        self.pop, self.gc, self.world, self.observer, self.stack = pop, sc.genome, world, observer, stack
        self.mate = pop.layer(stack, pop.stack_spec.learned)
        self.base, self.out, self.progress = base, out, progress
        self.dt_s = world.config.dt_s
        self.steps = int(round(sc.world.minutes * 60 / self.dt_s))
        self.per_s = int(round(1.0 / self.dt_s))
        self.minute = int(round(60.0 / self.dt_s))
        self.genes = genes
        self.events, self.metrics = [], []
        self.charges = self.attempts = self.completions = self.contacts = self.alive_periods = self.charging_periods = 0
        self.was_charging = np.zeros(n, dtype=bool)
        self.last_charging = np.full(n, -np.inf)
        self.was_showing = np.zeros(n, dtype=bool)
        self.done_at = np.full(n, np.nan)
        self.died_at = np.full(n, np.nan)
        self.battery_at_mating = []

    def after_step(self, step, obs, cmd, died) -> None:
        world, mate, ids, gc, events = self.world, self.mate, self.pop.ids, self.gc, self.events
        t = step * self.dt_s
        level, charging, alive = world.batteries.level, world.charging, world.alive
        for i in np.flatnonzero(died):
            self.died_at[i] = t
            events.append((t, "death", i, -1, 0.0))
        # a charge: charging starts after at least 2 s off the plate (a robot that rocks
        # on the plate's edge is not counted again)
        new_charge = charging & ~self.was_charging & (t - self.last_charging > 2.0)
        for i in np.flatnonzero(new_charge):
            self.charges += 1
            events.append((t, "charge", i, -1, float(level[i])))
        self.last_charging = np.where(charging, t, self.last_charging)
        self.contacts += int(np.count_nonzero(touching(world) & alive))
        self.alive_periods += int(np.count_nonzero(alive))
        self.charging_periods += int(np.count_nonzero(charging))
        self.was_charging = charging.copy()
        showing = (world.screens == 3) & alive
        for i in np.flatnonzero(showing & ~self.was_showing):
            self.attempts += 1
            events.append((t, "attempt", i, -1, float(level[i])))
        self.was_showing = showing
        # a receiver that got a genome: record it, apply the rule
        done_at, genes = self.done_at, self.genes
        for i in np.flatnonzero(mate.completed & np.isnan(done_at) & (mate.roles == mate.RECEIVER)):
            g = mate.received[i]
            partner = ids.index(g.id) if g is not None and g.id in ids else -1
            self.completions += 1
            self.battery_at_mating.append(float(level[i]))
            events.append((t, "mating", i, partner, float(level[i])))
            if g is not None and len(g.theta) == self.base.size:
                new = np.asarray(g.theta, dtype=float)
                if gc.rule == "adopt":
                    genes[i] = new
                elif gc.rule == "mix":
                    genes[i] = 0.5 * (genes[i] + new)
                mate.set_params([i], genes[i])
                mate.payload[i] = encode(Genome(ids[i], mate.name, tuple(genes[i])))
        finished = (mate.completed | mate.failed) & np.isnan(done_at)
        done_at[finished] = t
        # after the cooldown, swap roles and try again
        ready = ~np.isnan(done_at) & (t - done_at >= gc.cooldown_s) & alive
        if ready.any():
            rows = np.flatnonzero(ready)
            mate.rearm(rows, 1 - mate.roles[rows])
            done_at[rows] = np.nan
        if (step + 1) % self.per_s == 0:
            self.metrics.append(
                (
                    round(t + self.dt_s, 3),
                    int(world.alive.sum()),
                    float(level[world.alive].mean()) if world.alive.any() else 0.0,
                    int(world.charging.sum()),
                    self.charges,
                    self.attempts,
                    self.completions,
                    _diversity(self.genes, world.alive, self.base),
                    self.contacts,
                )
            )
            if self.progress:
                self.progress(1)
        if (step + 1) % self.minute == 0 and step + 1 < self.steps:
            # every simulated minute, resumed or not: pymunk's contact caches are cleared
            # (a snapshot does not hold them), then the state is kept
            world.sync()
            loop = {k: pack(getattr(self, k)) for k in self.STATE}
            write_checkpoint(self.out / CHECKPOINT, {"step": step + 1, "world": world.snapshot(),
                             "observer": self.observer.snapshot(), "stack": self.stack.snapshot(), "loop": loop})  # fmt: skip

    def resume(self) -> int:
        """Continue from the checkpoint in the run's folder, if any: the period to start at."""
        out = self.out
        saved = read_checkpoint(out / CHECKPOINT, max_depth=12)
        if saved is None:
            return 0
        try:
            self.world.restore(saved["world"])
            self.observer.restore(saved["observer"])
            self.stack.restore(saved["stack"])
            loop = {k: unpack(v) for k, v in saved["loop"].items()}
            first = int(saved["step"])
            if not 0 < first < self.steps:
                raise ValueError(f"step must lie in (0, {self.steps}), got {first}")
            for k in self.STATE:
                setattr(self, k, loop[k])
            self.events = [tuple(e) for e in self.events]
            self.metrics = [tuple(m) for m in self.metrics]
        except (KeyError, TypeError, ValueError, OverflowError, AttributeError) as exc:
            raise ScenarioError(
                f"--resume: {out / CHECKPOINT}: not a checkpoint this version of the population can resume, or not a "
                f"population checkpoint ({exc!r}); run again without --resume"
            ) from None
        if self.progress:
            self.progress(first // self.per_s)
        return first


def run(sc, out: Path, progress=None) -> dict:
    pop = Population(sc)
    n = sc.world.n_robots
    rng = np.random.default_rng(sc.world.seed)
    world = pop.world([rng])
    base = np.asarray(pop.stack_spec.learned_use.params, dtype=float)
    genes = base * (1.0 + sc.genome.spread * rng.standard_normal((n, base.size)))
    kept = [j for j, name in enumerate(spec(pop.stack_spec.learned).names) if name in _KEPT_GENES]
    genes[:, kept] = base[kept]
    observer = pop.observer(world, [rng])
    stack = pop.stack(n, genes.copy())
    stack.reset(n)
    diversity0 = _diversity(genes, world.alive, base)
    life = _Life(pop, sc, world, observer, stack, genes, base, out, progress)
    first = life.resume()
    run_stack(world, observer, stack, life.steps, first, on_step=life.after_step)
    return _outputs(sc, out, life, diversity0)


def _run_in_temporary_folder(sc) -> tuple[dict, dict[str, bytes]]:
    """A worker's side of :func:`run_on`: the run in a folder of its own, then its files."""
    with tempfile.TemporaryDirectory(prefix="phonebots-population-") as folder:
        summary = run(sc, Path(folder))
        files = {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(Path(folder).rglob("*")) if p.is_file()}
    return summary, files


def run_on(executor, sc, out: Path, progress=None) -> dict:
    """:func:`run` as one task of ``executor``; its files are written into ``out``."""
    [(summary, files)] = executor.map(_run_in_temporary_folder, [(sc,)])
    out.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        target = out / name
        if Path(name).is_absolute() or ".." in Path(name).parts:  # pragma: no cover - our own worker's names
            raise ScenarioError(f"a population task returned a file outside its folder: {name!r}")
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    if progress:
        progress(int(round(sc.world.minutes * 60)))
    return summary


def _outputs(sc, out: Path, life: _Life, diversity0: float) -> dict:
    world, steps, dt_s, n = life.world, life.steps, life.dt_s, life.world.n
    out.mkdir(parents=True, exist_ok=True)
    with (out / "metrics.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("t_s", "alive", "mean_battery", "charging", "charges", "attempts", "completions", "diversity", "contacts"))
        w.writerows(life.metrics)
    with (out / "events.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("t_s", "event", "robot", "partner", "battery"))
        w.writerows((f"{e[0]:.3f}", e[1], e[2], e[3], f"{e[4]:.4f}") for e in life.events)
    minutes = steps * dt_s / 60
    lifespans = np.where(np.isnan(life.died_at), steps * dt_s, life.died_at)
    summary = {
        "scenario": sc.scenario.name,
        "simulated_minutes": minutes,
        "robots": n,
        "alive_fraction_end": float(world.alive.mean()),
        "charges": life.charges,
        "charges_per_robot_minute": life.charges / (n * minutes),
        "charging_robot_s": life.charging_periods * dt_s,
        "handshakes_attempted": life.attempts,
        "handshakes_completed": life.completions,
        "contacts_robot_periods": life.contacts,
        "contact_fraction": life.contacts / life.alive_periods if life.alive_periods else 0.0,
        "battery_at_mating": {
            "mean": float(np.mean(life.battery_at_mating)) if life.battery_at_mating else None,
            "n": len(life.battery_at_mating),
        },
        "lifespan_s": {
            "min": float(lifespans.min()),
            "median": float(np.median(lifespans)),
            "died": int(np.isfinite(life.died_at).sum()),
        },
        "genome_diversity": {"start": diversity0, "end": _diversity(life.genes, world.alive, life.base)},
        "genome_rule": sc.genome.rule,
    }
    if sc.genome.bundle is not None:  # the layers that started from the bundle
        taken = [u.name for u in sc.stack.spec.layers if sc.genome.bundle_params(u.name) is not None]
        summary["genome_bundle"] = {"file": sc.genome.bundle, "layers": taken}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    from scenarios import plots

    plots.population_figure(out, life.metrics)
    (out / CHECKPOINT).unlink(missing_ok=True)
    return summary
