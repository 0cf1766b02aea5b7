"""The strategies' options models: the one declaration of their hyperparameters, and
the tables of docs/learning.md made from them."""

from pathlib import Path

import numpy as np
import pytest

from learning import STRATEGIES, EPHE, FiniteDifference
from learning.options import GaussianOptions, options_table

DOC = Path(__file__).resolve().parents[2] / "docs" / "learning.md"
BEGIN = "<!-- options tables: made by tests/learning/test_options.py from the Options models -->"
END = "<!-- end of the options tables -->"


def options_section() -> str:
    """What docs/learning.md holds between BEGIN and END."""
    parts = [BEGIN, "", "Common options (each strategy has those its `Options` model lists below):", "", options_table(GaussianOptions), ""]
    for name, cls in STRATEGIES.items():
        common = [n for n in cls.Options.model_fields if n in GaussianOptions.model_fields]
        own = options_table(cls.Options, own=True)
        parts += [f"#### `{name}`: `{cls.__module__}.{cls.__name__}`, options `{cls.Options.__name__}`", ""]
        parts += [own if own.count("\n") > 1 else "No options of its own.", ""]
        parts += [f"Common options: {', '.join(f'`{n}`' for n in common)}.", ""]
    return "\n".join(parts + [END])


def test_the_doc_tables_are_the_models():
    text = DOC.read_text(encoding="utf-8")
    assert BEGIN in text and END in text
    found = text[text.index(BEGIN) : text.index(END) + len(END)]
    assert found == options_section(), "docs/learning.md is stale; paste:\n" + options_section()


def test_every_option_has_a_meaning_and_every_strategy_a_model():
    for name, cls in STRATEGIES.items():
        assert cls.name == name and cls.Options.model_config["frozen"], name
        for key, field in cls.Options.model_fields.items():
            assert field.description, f"{name}.{key} has no line saying what it is"


def test_the_constructor_defaults_are_the_models():
    es = EPHE(np.zeros(3), 1.0, seed=0)
    defaults = EPHE.Options()
    assert es.hyper == {**dict(defaults), "k": defaults.popsize // 2}
    assert FiniteDifference(np.zeros(2), 0.5, seed=0).hyper == {"popsize": 20, "max_iterations": None, "perturbation": [0.5, 0.5], "alpha": [0.1, 0.1]}


def test_unknown_options_are_refused_naming_the_ones_there_are():
    with pytest.raises(TypeError, match=r"EPHE got an unknown option 'beta' \(options: popsize, max_iterations, sigma_tol, sigma_floor, weighting, k, m, epsilon, reuse\)"):
        EPHE(np.zeros(2), 1.0, beta=0.5)
    with pytest.raises(ValueError, match=r"EPHE arguments: \$\.hyper\.k: must lie in \[1, popsize = 4\], got 5"):
        EPHE(np.zeros(2), 1.0, popsize=4, k=5)
    with pytest.raises(ValueError, match=r"\$\.hyper\.alpha\[1\]: must be finite, got nan"):
        FiniteDifference(np.zeros(2), 1.0, alpha=np.array([0.1, np.nan]))
    es = EPHE(np.zeros(2), 1.0, popsize=np.int64(6), m=np.float64(2.0), seed=0)  # numpy scalars are numbers
    assert es.hyper["popsize"] == 6 and type(es.hyper["popsize"]) is int and es.hyper["m"] == 2.0
