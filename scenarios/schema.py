"""Scenario files: TOML, validated by pydantic models; every error names file and key.

A scenario file has a ``[scenario]`` table whose ``kind`` selects the schema of the
rest. Unknown keys are errors, as are values of the wrong type or outside their range;
:func:`load_scenario` turns every such problem into one :class:`ScenarioError` of the
form ``FILE: KEY: what is wrong (allowed: ...)``. Nothing in a file is executed.

Kinds
-----
``ch2`` -- the thesis's chapter-2 stand-up trials (:mod:`scenarios.ch2`)::

    [scenario]
    kind = "ch2"
    name = "ch2_example"
    description = "..."

    [robot]                 # BalancerParams fields in SI units; omitted = Table 3
    damper_ns_per_rad = 0.05

    [protocol]              # thesis §2.3.3; these are the defaults
    duration_s = 10.0
    dt_s = 0.01
    substeps = 100          # RK4 steps per control period
    theta_start_deg = 60.0
    inner_deg = 12.0        # stabilizer inside
    outer_deg = 40.0        # destabilizer outside
    fail_deg = 80.0         # trial fails when |theta| leaves this
    band_deg = 1.2          # settling band (2 % of the LQR domain [-60, 60] deg)
    hold_s = 3.0
    lqr_q = 0.01            # Q = lqr_q * I4
    lqr_r = 500.0

    [thesis]                # optional: the thesis's reported figures, copied into
    source = "Fig. 12"      # summary.json beside ours (never used to compute anything)
    settling_time_s = 4.46

    [sweep]                 # the trial grid: every combination is one trial
    controllers = ["sine-"]            # lqr, energy_pumping, square-, square+, sine-, sine+
    t_max_nm = 0.1                     # a number, a list, or {start, stop, step}
    k_n_per_m = [1000.0]
    f_hz = 9.0

Wave signs ``-``/``+`` are the thesis's (its torque axis is opposite to this package's,
see :mod:`behaviours.standup`).

``ch3`` -- learning experiments (:mod:`scenarios.ch3`): an ``[experiment]`` table (task,
runs, iterations, popsize, ...) and ``[[method]]`` tables. A method's keys are
``label``, ``strategy``, its spread (``sigma0``; FD: ``perturbation``) and its
strategy's options: each strategy's method table is made from its options model
(:mod:`learning.options`), so every hyperparameter can be set, with the model's
default when left out, and an unknown key is an error listing the allowed ones.

A ``ch3`` scenario of a layer task (``arena.layer_tasks``) and a ``population`` name
their behaviour stack in a ``[stack]`` table: the layers bottom to top by contract
name, each with its parameters (a list, a named set, or a bundle file) and options, and
the learned layer (docs/scenarios.md)::

    [stack]
    learned = "forage"
    layers = [
      { name = "balance", params = "hand" },
      { name = "forage", params = "eta0", options = { angle_unit = "rad" } },
    ]

It is checked at load by :meth:`arena.scenario.StackSpec.from_table` (layer names from
:data:`behaviours.layers.LAYERS`, parameter counts and options from their specs,
bundles read with :func:`behaviours.bundle.read_bundle`, relative to the scenario
file's folder) and by the task or population that runs it. A file without one gets the
task's (the population's) default stack, written into the resolved scenario.

A ``population``'s ``[genome]`` may name a ``bundle`` file (relative to the scenario
file's folder): every layer of its stack the bundle holds starts from the bundle's
parameters, the mate layer (which it must hold) perturbed by ``genome.spread``.

``stack`` -- a stack learned in stages, bottom up (:mod:`scenarios.stack`): ``[[stage]]``
tables (``task``, a layer task; ``scenario``, its base ``ch3`` scenario, by default the
bundled one named as the task; ``name``; and ``runs``, ``iterations``, ``popsize``,
``seed``, ``n_starts``, ``horizon``, ``method``, ``stack`` replacing the base's), a
``[bundle]`` table (``layers``: the bundle of the whole stack, bottom to top) and a
``[hil]`` table (``seeds``, ``seconds``: its HIL verdict). Each stage is checked at load
as the ``ch3`` scenario it runs, the layers earlier stages learn frozen in its stack
(at their initial means until they are learned).

The choice lists are the registries': ``strategy`` from :data:`learning.STRATEGIES`,
``weighting``/``weightings`` from :data:`learning.WEIGHTINGS`, ``controllers`` from
:data:`scenarios.controllers.CONTROLLERS`, ``task`` from ``arena.TASKS``, a stack's
layers from :data:`behaviours.layers.LAYERS`.
"""

from __future__ import annotations

import copy
import math
import re
import sys
import tomllib
from importlib import resources
from dataclasses import fields as dc_fields
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, Union

import numpy as np

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    Strict,
    PrivateAttr,
    Tag,
    ValidationError,
    ValidationInfo,
    create_model,
    field_validator,
    model_validator,
)

from agents.params import BalancerParams
from learning import STRATEGIES, WEIGHTINGS
from learning.options import OptionError, PerCoordinatePositive, problems
from scenarios.controllers import CONTROLLERS, WAVES
from scenarios.errors import ScenarioError
from untrusted import UntrustedError, check_tree, short

__all__ = ["Ch2Scenario", "Ch3Scenario", "StackScenario", "METHODS", "bundled", "load_scenario", "parse_scenario", "one_of"]

_MAX_GRID = 100_000


def one_of(names) -> str:
    """``'a', 'b' or 'c'``: a choice list as pydantic words it for a Literal."""
    quoted = [repr(n) for n in names]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " or " + quoted[-1]


def _grid(value: Any) -> tuple[float, ...]:
    """A number, a list of numbers, or a ``{start, stop, step}`` table -> tuple of floats."""
    if isinstance(value, bool):
        raise ValueError("must be a number, a list of numbers or {start, stop, step}")
    if isinstance(value, (int, float)):
        values = [float(value)]
    elif isinstance(value, list):
        if not value:
            raise ValueError("must not be empty")
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise ValueError("every entry must be a number")
        values = [float(v) for v in value]
    elif isinstance(value, dict):
        extra = set(value) - {"start", "stop", "step"}
        missing = {"start", "stop", "step"} - set(value)
        if extra or missing:
            raise ValueError(
                "a range table takes exactly the keys start, stop, step"
                + (f" (unknown: {', '.join(sorted(extra))})" if extra else "")
                + (f" (missing: {', '.join(sorted(missing))})" if missing else "")
            )
        start, stop, step = (value[k] for k in ("start", "stop", "step"))
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (start, stop, step)):
            raise ValueError("start, stop and step must be numbers")
        if not (math.isfinite(start) and math.isfinite(stop) and math.isfinite(step)) or step <= 0 or stop < start:
            raise ValueError(f"needs finite start <= stop and step > 0, got start={start}, stop={stop}, step={step}")
        span = (stop - start) / step  # may be inf for a tiny step
        if not span < _MAX_GRID:
            raise ValueError(f"has more than {_MAX_GRID} values (start={start}, stop={stop}, step={step})")
        count = int(math.floor(span + 1e-9)) + 1
        values = [round(start + i * step, 10) for i in range(count)]
    else:
        raise ValueError("must be a number, a list of numbers or {start, stop, step}")
    if not all(math.isfinite(v) for v in values):
        raise ValueError("values must be finite")
    return tuple(values)


Grid = Annotated[tuple[float, ...], BeforeValidator(_grid)]

_STRICT = ConfigDict(extra="forbid", frozen=True, strict=False, allow_inf_nan=False)

#: numbers in scenario files: a bool is never a number, and floats are finite
Int = Annotated[int, Strict()]
Float = Annotated[float, Strict()]


class Meta(BaseModel):
    model_config = _STRICT
    kind: Literal["ch2", "ch3", "weights", "population", "stack"]
    name: str = Field(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
    description: str = ""


class Ch2Protocol(BaseModel):
    model_config = _STRICT
    duration_s: Float = Field(10.0, gt=0, le=3600)
    dt_s: Float = Field(0.01, gt=0, le=1)
    substeps: Int = Field(100, ge=1, le=10_000)
    theta_start_deg: Float = Field(60.0, gt=-180, lt=180)
    inner_deg: Float = Field(12.0, gt=0, lt=90)
    outer_deg: Float = Field(40.0, gt=0, lt=90)
    fail_deg: Float = Field(80.0, gt=0, le=180)
    band_deg: Float = Field(1.2, gt=0, lt=90)
    hold_s: Float = Field(3.0, ge=0)
    lqr_q: Float = Field(0.01, gt=0)
    lqr_r: Float = Field(500.0, gt=0)

    @model_validator(mode="after")
    def _consistent(self):
        if self.inner_deg > self.outer_deg:
            raise ValueError(f"inner_deg ({self.inner_deg}) must not exceed outer_deg ({self.outer_deg})")
        if self.hold_s >= self.duration_s:
            raise ValueError(f"hold_s ({self.hold_s}) must be shorter than duration_s ({self.duration_s})")
        if self.duration_s / self.dt_s > 1_000_000:
            raise ValueError("duration_s / dt_s exceeds 1e6 control steps")
        return self


class Ch2Sweep(BaseModel):
    model_config = _STRICT
    controllers: tuple[Literal[tuple(CONTROLLERS)], ...] = Field(min_length=1)
    t_max_nm: Grid
    k_n_per_m: Grid = (1000.0,)
    f_hz: Grid = (7.0,)

    #: the grid's ranges: torques up to 10 N m (15 x where the thesis's torque limit stops
    #: mattering, 0.65 N m), frequencies up to the 50 Hz Nyquist rate of a 10 ms period,
    #: springs up to 1e6 N/m (the thesis sweeps 500-4000)
    RANGES: ClassVar[dict] = {"t_max_nm": (0.0, 10.0), "f_hz": (0.0, 50.0), "k_n_per_m": (0.0, 1e6)}

    @field_validator("t_max_nm", "f_hz", "k_n_per_m")
    @classmethod
    def _in_range(cls, v, info):
        lo, hi = cls.RANGES[info.field_name]
        bad = [x for x in v if not lo <= x <= hi]
        if bad:
            raise ValueError(f"values must lie in [{lo:g}, {hi:g}], got {bad[0]:g}")
        return v

    @field_validator("k_n_per_m")
    @classmethod
    def _springs(cls, v):
        for k in v:
            BalancerParams(spring_n_per_m=k)  # raises ValueError naming the field
        return v

    @property
    def n_trials(self) -> int:
        """Trials in the grid; only the waves have a frequency axis."""
        per_f = sum(len(self.f_hz) if c in WAVES else 1 for c in self.controllers)
        return per_f * len(self.t_max_nm) * len(self.k_n_per_m)


class Ch2Scenario(BaseModel):
    model_config = _STRICT
    scenario: Meta
    robot: dict[str, float] = Field(default_factory=dict)
    protocol: Ch2Protocol = Field(default_factory=Ch2Protocol)
    sweep: Ch2Sweep
    thesis: dict[str, Union[float, str]] = Field(default_factory=dict, max_length=50)

    @field_validator("thesis")
    @classmethod
    def _reference(cls, v):
        for key, value in v.items():
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"{key} must be finite")
            if isinstance(value, str) and len(value) > 500:
                raise ValueError(f"{key} is longer than 500 characters")
        return v

    @field_validator("robot", mode="before")
    @classmethod
    def _robot(cls, v):
        if not isinstance(v, dict):
            raise ValueError("must be a table of BalancerParams fields")
        allowed = [f.name for f in dc_fields(BalancerParams)]
        for key, value in v.items():
            if key not in allowed:
                raise ValueError(f"unknown robot parameter {key!r} (allowed: {', '.join(allowed)})")
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{key} must be a number")
        BalancerParams(**v)
        return {k: float(x) for k, x in v.items()}

    @model_validator(mode="after")
    def _budget(self):
        if self.sweep.n_trials > _MAX_GRID:
            raise ValueError(f"the sweep has {self.sweep.n_trials} trials, more than {_MAX_GRID}")
        return self

    def params(self, spring_n_per_m: float | None = None) -> BalancerParams:
        base = dict(self.robot)
        if spring_n_per_m is not None:
            base["spring_n_per_m"] = spring_n_per_m
        return BalancerParams(**base)


#: the most episodes one learning iteration may run (all runs, samples and starts)
MAX_EPISODES_PER_ITERATION = 100_000

#: the largest episode a task option may ask for (control periods; 1e6 periods of 5 ms
#: are 83 simulated minutes, and one episode's trace is then 8 MB per robot)
MAX_HORIZON = 1_000_000


class StackTable(BaseModel):
    """``[stack]``: ``layers`` bottom to top (tables ``{name, params or bundle,
    options}``) and the ``learned`` layer; :meth:`arena.scenario.StackSpec.from_table`
    checks it (its :class:`arena.scenario.StackError` names the field) and :attr:`spec`
    is the result."""

    model_config = _STRICT
    layers: tuple[dict[str, Any], ...] = Field(min_length=1, max_length=16)
    learned: Annotated[str, Strict()] | None = None
    _spec = PrivateAttr(None)

    @model_validator(mode="after")
    def _check(self, info: ValidationInfo):
        from arena.scenario import StackSpec

        self._spec = StackSpec.from_table(self.model_dump(), (info.context or {}).get("folder"))
        return self

    @property
    def spec(self):
        """The checked stack (:class:`arena.scenario.StackSpec`)."""
        return self._spec


def _stack_of(scenario_cls, stack: StackTable) -> None:
    """The stack checked against the scenario class that runs it; its StackError names
    the field under ``stack``."""
    from arena.scenario import StackError

    try:
        scenario_cls.check_stack(stack.spec)
    except StackError as exc:
        raise StackError(f"stack.{exc.field}", exc.reason) from None


def _default_stack(data, default):
    """``data`` with the ``stack`` table ``default`` where it has none."""
    if isinstance(data, dict) and "stack" not in data and default is not None:
        return {**data, "stack": copy.deepcopy(default)}
    return data


def _check_task_options(value: Any):
    """Task options: ``horizon`` an integer in [1, MAX_HORIZON]; other options text."""
    if not isinstance(value, dict):
        raise ValueError(f"must be a table, got {short(value)}")
    for key, v in value.items():
        if key == "horizon":
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_HORIZON:
                raise ValueError(f"horizon must be an integer in [1, {MAX_HORIZON}], got {short(v)}")
        elif isinstance(v, bool) or not isinstance(v, (str, int)):
            raise ValueError(f"{key} must be text or an integer, got {short(v)}")
    return value


class Ch3Experiment(BaseModel):
    model_config = _STRICT
    task: Annotated[str, Strict()]  # a name of arena.TASKS (checked below, where arena is imported)
    runs: Int = Field(20, ge=1, le=1000)
    iterations: Int = Field(20, ge=1, le=10_000)
    popsize: Int = Field(20, ge=2, le=10_000)
    seed: Int = Field(0, ge=0)
    n_starts: Int = Field(1, ge=1, le=100)
    init: Literal["mean", "uniform"] = "mean"
    record_returns: Annotated[bool, Strict()] = False  # also write every episode's return (returns.csv, Fig. 41)
    task_options: Annotated[dict[str, Union[int, str]], BeforeValidator(_check_task_options)] = Field(
        default_factory=dict, max_length=20
    )

    @field_validator("task")
    @classmethod
    def _task(cls, v):
        from arena import TASKS

        if v not in TASKS:
            raise ValueError(f"must be one of: {one_of(TASKS)}")
        return v

    @model_validator(mode="after")
    def _task_options(self):
        import inspect

        from arena import TASKS

        episodes = self.runs * self.popsize * self.n_starts
        if episodes > MAX_EPISODES_PER_ITERATION:
            raise ValueError(
                f"runs x popsize x n_starts is {episodes} episodes per iteration, more than {MAX_EPISODES_PER_ITERATION}"
            )
        accepted = [p for p in inspect.signature(TASKS[self.task].__init__).parameters if p not in ("self", "stack")]
        unknown = sorted(set(self.task_options) - set(accepted))
        if unknown:
            raise ValueError(f"task_options: {', '.join(unknown)} not accepted by task {self.task!r} (allowed: {', '.join(accepted) or 'none'})")
        return self


#: the strategy options that are the experiment's, the same for every method
EXPERIMENT_OPTIONS = {"popsize": "experiment.popsize", "max_iterations": "experiment.iterations"}


class Ch3Method(BaseModel):
    """One learner: ``strategy`` names the class (:data:`learning.STRATEGIES`), the
    spread key (``sigma0``, the initial standard deviations; FD's ``perturbation``)
    defaults to the task's, and every other key is one of the strategy's options (its
    ``Options`` model, :mod:`learning.options`), with the model's default when left out.
    One subclass per strategy is made from its model (:data:`METHODS`)."""

    model_config = _STRICT
    label: str = Field(min_length=1, max_length=100)

    #: the strategy class, and the key of its spread
    strategy_class: ClassVar[type]
    spread_key: ClassVar[str]

    def options(self) -> dict:
        """The strategy's options this table sets (every one but the spread)."""
        own = type(self).model_fields
        return {k: getattr(self, k) for k in self.strategy_class.Options.model_fields if k in own and k != self.spread_key}

    def spread(self, task) -> np.ndarray:
        """The constructor's second argument: the table's, or the task's initial_sigma
        as the strategy's spread (FD: the perturbation of that standard deviation)."""
        given = getattr(self, self.spread_key)
        if given is not None:
            return np.asarray(given, dtype=float)
        return self.strategy_class.spread_of_std(np.asarray(task.initial_sigma, dtype=float))


def _method_model(name: str, cls) -> type[Ch3Method]:
    spread = "sigma0" if cls.spread == "sigma" else cls.spread
    fields: dict[str, Any] = {
        "strategy": (Literal[name], ...),
        spread: (PerCoordinatePositive | None, None),
    }
    for key, info in cls.Options.model_fields.items():
        if key not in EXPERIMENT_OPTIONS and key != cls.spread:
            fields[key] = (info.annotation, copy.copy(info))
    model = create_model(f"Ch3Method_{name}", __base__=Ch3Method, __doc__=f"A {name} method table.", **fields)
    model.strategy_class, model.spread_key = cls, spread
    return model


#: strategy name -> the model of its method table
METHODS: dict[str, type[Ch3Method]] = {name: _method_model(name, cls) for name, cls in STRATEGIES.items()}


def _strategy_of(v):
    return v.get("strategy") if isinstance(v, dict) else getattr(v, "strategy", None)


Method = Annotated[Union[tuple(Annotated[m, Tag(n)] for n, m in METHODS.items())], Discriminator(_strategy_of)]


class Ch3Scenario(BaseModel):
    model_config = _STRICT
    scenario: Meta
    experiment: Ch3Experiment
    method: tuple[Method, ...] = Field(min_length=1, max_length=50)
    stack: StackTable | None = None  # a layer task's stack; default: the task's
    thesis: dict[str, Union[float, str]] = Field(default_factory=dict, max_length=50)

    @model_validator(mode="before")
    @classmethod
    def _task_stack(cls, data):
        from arena import TASKS

        ex = data.get("experiment") if isinstance(data, dict) else None
        task = ex.get("task") if isinstance(ex, dict) else None
        return _default_stack(data, getattr(TASKS.get(task) if isinstance(task, str) else None, "default_stack", None))

    def make_task(self):
        """The experiment's task, with its options and the scenario's stack."""
        from arena import TASKS

        ex = self.experiment
        stack = {} if self.stack is None else {"stack": self.stack.spec}
        return TASKS[ex.task](**ex.task_options, **stack)

    @model_validator(mode="after")
    def _methods(self):
        labels = [m.label for m in self.method]
        if len(set(labels)) != len(labels):
            raise ValueError("method labels must be unique")
        from arena import TASKS
        from arena.scenario import Scenario

        ex = self.experiment
        if self.stack is not None:
            runs_stack = [n for n, t in TASKS.items() if isinstance(t, type) and issubclass(t, Scenario)]
            if ex.task not in runs_stack:
                raise ValueError(f"stack: the task {ex.task!r} runs no behaviour stack (tasks with one: {', '.join(runs_stack)})")
            _stack_of(TASKS[ex.task], self.stack)
        try:
            task = self.make_task()
        except (TypeError, ValueError) as exc:
            raise ValueError(f"experiment.task_options: {exc}") from None
        for i, m in enumerate(self.method):
            for key in (m.spread_key, *m.strategy_class.Options.per_coordinate()):
                v = getattr(m, key, None)
                if isinstance(v, tuple) and len(v) != task.dim:
                    raise ValueError(
                        f"method.{i}.{key}: has {len(v)} values; the task {ex.task!r} has {task.dim} parameters "
                        "(give one number or one per parameter)"
                    )
            # the options together, as the strategy will get them (k <= popsize, ...)
            options = {**m.options(), "popsize": ex.popsize, "max_iterations": ex.iterations}
            if m.spread_key in m.strategy_class.Options.model_fields:
                options[m.spread_key] = m.spread(task)
            try:
                m.strategy_class.Options.model_validate(options)
            except ValidationError as err:
                path, reason = problems(err)[0]
                if path in EXPERIMENT_OPTIONS:
                    raise ValueError(f"{EXPERIMENT_OPTIONS[path]}: {reason} (for method.{i}, {m.strategy})") from None
                raise ValueError(f"method.{i}.{path}: {reason}") from None
        return self


class WeightsSpec(BaseModel):
    model_config = _STRICT
    n: Int = Field(20, ge=2, le=10_000)
    k: Int = Field(10, ge=1)
    return_mean: Float = Field(10.0, ge=-1e12, le=1e12)
    return_std: Float = Field(2.0, gt=0, le=1e12)
    seed: Int = Field(0, ge=0)
    weightings: tuple[Literal[tuple(WEIGHTINGS)], ...] = Field(("ab-mean", "k-elite", "none"), min_length=1)

    @model_validator(mode="after")
    def _k(self):
        if self.k > self.n:
            raise ValueError(f"k ({self.k}) must not exceed n ({self.n})")
        if not (math.isfinite(self.return_mean) and math.isfinite(self.return_std)):
            raise ValueError("return_mean and return_std must be finite")
        return self


class WeightsScenario(BaseModel):
    """Fig. 26: the normalized weights each EPHE variant gives a sorted Gaussian batch."""

    model_config = _STRICT
    scenario: Meta
    weights: WeightsSpec = Field(default_factory=WeightsSpec)
    thesis: dict[str, Union[float, str]] = Field(default_factory=dict, max_length=50)


class PopulationWorld(BaseModel):
    model_config = _STRICT
    n_robots: Int = Field(8, ge=2, le=200)
    n_chargers: Int = Field(3, ge=1, le=50)
    size_m: tuple[Float, Float] = (4.0, 4.0)
    minutes: Float = Field(5.0, gt=0, le=600)
    battery_wh: Float = Field(0.1, gt=0, le=100)  # small, so that robots get hungry in minutes
    battery_level: Float = Field(1.0, gt=0, le=1)
    vision: Literal["analytic", "camera"] = "analytic"
    seed: Int = Field(0, ge=0)

    @field_validator("size_m")
    @classmethod
    def _size(cls, v):
        if not all(math.isfinite(x) and 1.0 <= x <= 100.0 for x in v):
            raise ValueError("each side must lie in [1, 100] m")
        return v


class PopulationGenome(BaseModel):
    model_config = _STRICT
    rule: Literal["adopt", "mix", "record"] = "mix"  # what a receiver does with a genome
    spread: Float = Field(0.05, ge=0, le=1)  # initial relative perturbation of the genes
    cooldown_s: Float = Field(10.0, ge=0, le=600)  # after a mating, before the next
    # a bundle file (relative to the scenario file's folder) the stack's layers start from
    bundle: Annotated[str, Strict()] | None = Field(None, min_length=1, max_length=500)
    _layers = PrivateAttr(None)

    @model_validator(mode="after")
    def _bundle(self, info: ValidationInfo):
        if self.bundle is None:
            return self
        from behaviours.bundle import BundleError, read_bundle

        try:
            data = read_bundle(Path((info.context or {}).get("folder") or ".") / self.bundle)
        except BundleError as exc:
            raise OptionError("bundle", str(exc)) from None
        types = [la["type"] for la in data["layers"]]
        if "mate" not in types:
            raise OptionError("bundle", f"{self.bundle} has no mate layer, the population's genome (its layers: {', '.join(types)})")
        self._layers = tuple(data["layers"])
        return self

    def bundle_params(self, name: str) -> tuple | None:
        """The parameters of the bundle's (first) layer ``name``, or None (no bundle, or
        no such layer in it)."""
        for la in self._layers or ():
            if la["type"] == name:
                return tuple(float(v) for v in la["params"])
        return None


class PopulationScenario(BaseModel):
    """A population living in one room: forage when hungry, mate when fed."""

    model_config = _STRICT
    scenario: Meta
    world: PopulationWorld = Field(default_factory=PopulationWorld)
    genome: PopulationGenome = Field(default_factory=PopulationGenome)
    stack: StackTable  # default: scenarios.population.Population.default_stack
    thesis: dict[str, Union[float, str]] = Field(default_factory=dict, max_length=50)

    @model_validator(mode="before")
    @classmethod
    def _population_stack(cls, data):
        from scenarios.population import Population

        return _default_stack(data, Population.default_stack)

    @model_validator(mode="after")
    def _runs(self):
        from scenarios.population import Population

        _stack_of(Population, self.stack)
        return self

    @property
    def stack_spec(self):
        """The stack that runs: ``[stack]``'s, every layer the ``genome.bundle`` holds
        with that bundle layer's parameters (its options stay the table's)."""
        from dataclasses import replace

        spec = self.stack.spec
        if self.genome.bundle is None:
            return spec
        layers = []
        for use in spec.layers:
            params = self.genome.bundle_params(use.name)
            layers.append(use if params is None else replace(use, params=params, named=None))
        return replace(spec, layers=tuple(layers))


#: a stage's keys that replace its base scenario's ``[experiment]`` values
STAGE_EXPERIMENT = ("runs", "iterations", "popsize", "seed", "n_starts")


class StackStage(BaseModel):
    """One ``[[stage]]`` of a ``stack`` scenario: the layer task it learns, the ``ch3``
    scenario its settings come from (``scenario``: a bundled name or a file relative to
    the stack file's folder; default the bundled scenario named as the task), the
    results subfolder (``name``, default the task's) and the settings it replaces."""

    model_config = _STRICT
    task: Annotated[str, Strict()]
    name: str | None = Field(None, min_length=1, max_length=60, pattern=r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
    scenario: Annotated[str, Strict()] | None = Field(None, min_length=1, max_length=500)
    runs: Int | None = Field(None, ge=1, le=1000)
    iterations: Int | None = Field(None, ge=1, le=10_000)
    popsize: Int | None = Field(None, ge=2, le=10_000)
    seed: Int | None = Field(None, ge=0)
    n_starts: Int | None = Field(None, ge=1, le=100)
    horizon: Int | None = Field(None, ge=1, le=MAX_HORIZON)
    method: tuple[dict[str, Any], ...] | None = Field(None, min_length=1, max_length=50)  # replaces the base's [[method]]
    stack: dict[str, Any] | None = None  # replaces the base's [stack]

    @field_validator("task")
    @classmethod
    def _layer_task(cls, v):
        from arena.layer_tasks import TASKS as LAYER_TASKS

        if v not in LAYER_TASKS:
            raise ValueError(f"must be one of: {one_of(LAYER_TASKS)} (a layer task: it learns one layer of a stack)")
        return v

    @property
    def folder_name(self) -> str:
        return self.name or self.task


class StackBundle(BaseModel):
    """``[bundle]``: the layers of ``stack.json``, bottom to top, each the layer a stage
    learned (its best parameters and the options it learned with)."""

    model_config = _STRICT
    layers: tuple[Annotated[str, Strict()], ...] = Field(("balance", "mate", "forage"), min_length=1, max_length=16)


class StackHil(BaseModel):
    """``[hil]``: the HIL verdict of ``stack.json`` (:func:`hw.hil.run_hil` from lying,
    seeds 0 .. seeds - 1; 0 seeds: none, the summary names the command)."""

    model_config = _STRICT
    seeds: Int = Field(3, ge=0, le=100)
    seconds: Float = Field(60.0, gt=0, le=3600)


class StackScenario(BaseModel):
    """A stack learned in stages, bottom up (:mod:`scenarios.stack`): every stage a
    ``ch3`` scenario of a layer task, the layers the earlier stages learned frozen in its
    stack at their best parameters."""

    model_config = _STRICT
    scenario: Meta
    stage: tuple[StackStage, ...] = Field(min_length=1, max_length=16)
    bundle: StackBundle = Field(default_factory=StackBundle)
    hil: StackHil = Field(default_factory=StackHil)
    thesis: dict[str, Union[float, str]] = Field(default_factory=dict, max_length=50)
    _folder = PrivateAttr(None)
    _bases = PrivateAttr(None)
    _stages = PrivateAttr(None)

    @model_validator(mode="after")
    def _resolve(self, info: ValidationInfo):
        self._folder = (info.context or {}).get("folder")
        names = [st.folder_name for st in self.stage]
        for i, n in enumerate(names):
            if n in ("scenario.json", "summary.json", "stack.json"):
                raise ValueError(f"stage.{i}.name: {n!r} is a file of the stack's results folder; give the stage another name")
            if names.index(n) != i:
                raise ValueError(f"stage.{i}.name: {n!r} is the results folder of stage {names.index(n)} too; give each stage its own name")
        self._bases = [self._base(i) for i in range(len(self.stage))]
        # every stage checked now, the layers learned before it frozen at their initial means
        learned, stages = {}, []
        for i in range(len(self.stage)):
            sc = self.stage_scenario(i, learned)
            use = sc.stack.spec.learned_use
            if use.name in learned:
                raise ValueError(f"stage.{i}.task: learns the {use.name} layer, which stage {learned[use.name][2]} learns (each layer is learned by one stage)")
            learned[use.name] = (list(use.params), dict(use.options), i)
            stages.append(sc)
        for k, name in enumerate(self.bundle.layers):
            if self.bundle.layers.index(name) != k:
                raise ValueError(f"bundle.layers.{k}: {name!r} is layer {self.bundle.layers.index(name)} already; a stage learns one of each")
            if name not in learned:
                raise ValueError(f"bundle.layers.{k}: {name!r} is not learned by a stage (the stages learn: {', '.join(learned)})")
        self._stages = stages
        return self

    @property
    def stages(self) -> list:
        """Each stage's ``ch3`` scenario as checked at load (the layers learned before it
        at those stages' initial means; :meth:`stage_scenario` gives the ones that run)."""
        return list(self._stages)

    @property
    def folder(self):
        """The stack file's folder (stage files and bundles are read relative to it)."""
        return self._folder

    def base_path(self, i: int) -> str:
        """The file of stage ``i``'s base scenario."""
        return self._bases[i][1]

    def _base(self, i: int) -> tuple[dict, str]:
        """Stage ``i``'s base: its ``ch3`` scenario as data (every default written out,
        bundle layers as their parameters) and the base's name."""
        from arena.layer_tasks import TASKS as LAYER_TASKS

        st = self.stage[i]
        where = f"stage.{i}.scenario"
        given = st.scenario or st.task
        if given.endswith(".toml") or "/" in given:
            path = Path(self._folder or ".") / given
        else:
            table = bundled()
            if given not in table:
                raise ValueError(f"{where}: {given!r} is not a bundled scenario (bundled: {', '.join(sorted(table))}); give a file ending in .toml")
            path = table[given]
        try:
            base = load_scenario(path)
        except ScenarioError as exc:
            raise ValueError(f"{where}: {exc}") from None
        if base.scenario.kind != "ch3" or base.experiment.task != st.task:
            got = base.scenario.kind if base.scenario.kind != "ch3" else f"a ch3 scenario of the task {base.experiment.task!r}"
            raise ValueError(f"{where}: {path} is {got}, not a ch3 scenario of the task {st.task!r}")
        if base.stack is None or not isinstance(LAYER_TASKS.get(st.task), type):
            raise ValueError(f"{where}: {path} runs no behaviour stack")
        data = base.model_dump(mode="json")
        for k, (entry, use) in enumerate(zip(data["stack"]["layers"], base.stack.spec.layers)):
            if "bundle" in entry:  # read once, relative to the base's folder
                data["stack"]["layers"][k] = {"name": use.name, "params": list(use.params), "options": dict(use.options)}
        return data, str(path)

    def stage_scenario(self, i: int, learned: dict):
        """Stage ``i``'s ``ch3`` scenario: its base with the stage's settings, every layer
        of its stack that ``learned`` holds (name -> (params, options, stage)) replaced
        by that one, frozen."""
        st = self.stage[i]
        data = copy.deepcopy(self._bases[i][0])
        data["scenario"] = {**data["scenario"], "name": st.folder_name}
        ex = data["experiment"]
        for key in STAGE_EXPERIMENT:
            if getattr(st, key) is not None:
                ex[key] = getattr(st, key)
        if st.horizon is not None:
            ex["task_options"] = {**ex.get("task_options", {}), "horizon": st.horizon}
        if st.method is not None:
            data["method"] = [dict(m) for m in st.method]
        if st.stack is not None:
            data["stack"] = copy.deepcopy(st.stack)
        layers = data["stack"].get("layers") if isinstance(data["stack"], dict) else None
        if isinstance(layers, (list, tuple)):
            data["stack"]["layers"] = [
                {"name": e["name"], "params": list(learned[e["name"]][0]), "options": dict(learned[e["name"]][1])}
                if isinstance(e, dict) and e.get("name") in learned and e.get("name") != data["stack"].get("learned")
                else e
                for e in layers
            ]
        try:
            return Ch3Scenario.model_validate(data, context={"folder": self._folder})
        except ValidationError as err:
            raise ValueError(_format_error(f"stage.{i}", err)) from None


Scenario = Union[Ch2Scenario, Ch3Scenario, WeightsScenario, PopulationScenario, StackScenario]
_KINDS = {"ch2": Ch2Scenario, "ch3": Ch3Scenario, "weights": WeightsScenario, "population": PopulationScenario,
          "stack": StackScenario}  # fmt: skip


_KEYED = re.compile(r"^[A-Za-z_][\w]*(\.[\w]+)*: ")


def _located(e: dict) -> tuple[tuple[str, ...], dict, str | None]:
    """An error's key path, without pydantic's validator names and without the tag of a
    method table (``method.0.ephe.k`` -> ``method.0.k``), and the strategy of that table."""
    loc = [str(p) for p in e["loc"] if not str(p).startswith("function-")]
    strategy = None
    if len(loc) >= 3 and loc[0] == "method" and loc[2] in METHODS:
        strategy = loc.pop(2)
    return tuple(loc), e, strategy


def _not_an_option(key: str, strategy: str) -> str:
    if key in EXPERIMENT_OPTIONS:
        return f"not an option of a method: {EXPERIMENT_OPTIONS[key]} sets it for every method"
    return f"not an option of {strategy} (allowed: {', '.join(METHODS[strategy].model_fields)})"


def _names_its_field(exc) -> bool:
    """An error that names its field below pydantic's location: an OptionError, or the
    arena's StackError (its module is loaded when one was raised)."""
    stack_error = getattr(sys.modules.get("arena.scenario"), "StackError", None)
    return isinstance(exc, OptionError) or (stack_error is not None and isinstance(exc, stack_error))


def _format_error(source: str, err: ValidationError) -> str:
    """One line per independent error: ``FILE: KEY: what is wrong``. An error at a key
    above another error's key is a knock-on of it (pydantic reports a tuple that lost its
    invalid item as too short) and is left out."""
    errors = [_located(e) for e in err.errors()]
    lines = []
    for loc, e, strategy in errors:
        if any(len(other) > len(loc) and other[: len(loc)] == loc for other, _, _ in errors):
            continue
        key = ".".join(loc)
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
            if strategy is not None:
                msg = _not_an_option(loc[-1], strategy)
        if e["type"] in ("union_tag_invalid", "union_tag_not_found"):  # a method's strategy
            if isinstance(e["input"], dict):
                key += ".strategy"
                given = "missing" if "strategy" not in e["input"] else f"got {short(e['input']['strategy'])}"
                msg = f"must be one of: {one_of(METHODS)} ({given})"
            else:
                msg = f"must be a table with label and strategy, got {short(e['input'])}"
        exc = (e.get("ctx") or {}).get("error")
        if _names_its_field(exc):
            key += exc.field if exc.field.startswith("[") or not key else f".{exc.field}"
            msg = exc.reason
        if e["type"] == "literal_error":
            msg = msg.replace("Input should be", "must be one of:")
        if not key and _KEYED.match(msg):  # a whole-scenario check that names its key
            lines.append(f"{source}: {msg}")
        else:
            lines.append(f"{source}: {key or '(top level)'}: {msg}")
    return "\n".join(lines)


def bundled() -> dict[str, Path]:
    """Bundled scenario names -> files (``thesis/ch2_example`` is also ``ch2_example``)."""
    root = resources.files("scenarios")
    found: dict[str, Path] = {}
    for sub in ("", "thesis"):
        folder = root / sub if sub else root
        if not folder.is_dir():
            continue
        for entry in sorted(folder.iterdir(), key=lambda e: e.name):
            if entry.name.endswith(".toml"):
                name = f"{sub}/{entry.name[:-5]}" if sub else entry.name[:-5]
                found[name] = Path(str(entry))
    return found


def parse_scenario(data: dict, source: str = "<scenario>", folder: str | Path | None = None) -> Scenario:
    """Validate a parsed TOML document; raise :class:`ScenarioError` on any problem.
    Bundle files the stack names are read relative to ``folder`` (default: the
    current folder)."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: (top level): must be a TOML table")
    meta = data.get("scenario")
    if not isinstance(meta, dict) or "kind" not in meta:
        raise ScenarioError(f"{source}: scenario.kind: missing (allowed: {', '.join(_KINDS)})")
    kind = meta["kind"]
    if not isinstance(kind, str) or kind not in _KINDS:
        raise ScenarioError(f"{source}: scenario.kind: unknown kind {kind!r} (allowed: {', '.join(_KINDS)})")
    try:
        check_tree(data, source, max_depth=8, max_int=2**63 - 1)
    except UntrustedError as exc:
        raise ScenarioError(f"{source}: {exc.path.removeprefix('$.')}: {exc.reason}") from None
    try:
        return _KINDS[kind].model_validate(data, context={"folder": folder})
    except ValidationError as err:
        raise ScenarioError(_format_error(source, err)) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(raw) > 1_000_000:
        raise ScenarioError(f"{path}: file is larger than 1 MB")
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: TOML syntax error: {exc}") from None
    return parse_scenario(data, str(path), path.parent)
