"""Scenario files (TOML, shipped as package data), their schema, the runner and the CLI.

``phonebots list`` names the bundled scenarios; ``phonebots run NAME|FILE --out DIR``
runs one. :func:`bundled` maps names (``ch2_example`` or ``thesis/ch2_example``) to
files; :func:`run` runs a validated scenario and writes its outputs.
"""

from scenarios.runner import DEFAULT_SCENARIO, resolve, run
from scenarios.errors import ScenarioError
from scenarios.schema import bundled, load_scenario, parse_scenario

__all__ = ["DEFAULT_SCENARIO", "bundled", "resolve", "run", "ScenarioError", "load_scenario", "parse_scenario"]
