"""The one backend switch: the environment variable, `use`, and its errors."""

import pytest

from agents import backend


def test_use_nests_and_restores(monkeypatch):
    monkeypatch.setenv("PHONEBOTS_BACKEND", "auto")
    assert backend.requested() == "auto" and backend.compiled_allowed()
    with backend.use("numpy"):
        assert backend.requested() == "numpy" and not backend.compiled_allowed()
        with backend.use("compiled"):
            assert backend.requested() == "compiled"
        assert backend.requested() == "numpy"
    assert backend.requested() == "auto"


def test_environment_variable_is_read_and_checked(monkeypatch):
    monkeypatch.setenv("PHONEBOTS_BACKEND", " NumPy ")
    assert backend.requested() == "numpy"
    monkeypatch.setenv("PHONEBOTS_BACKEND", "fortran")
    with pytest.raises(ValueError, match="PHONEBOTS_BACKEND must be one of auto, compiled, numpy, got 'fortran'"):
        backend.requested()
    with pytest.raises(ValueError, match="backend must be one of"):
        with backend.use("gpu"):
            pass


def test_unavailable_is_an_error_only_under_compiled(monkeypatch):
    monkeypatch.setenv("PHONEBOTS_BACKEND", "compiled")
    with pytest.raises(RuntimeError, match="compiled test kernel unavailable .no cc. and PHONEBOTS_BACKEND=compiled"):
        backend.unavailable("test kernel", "no cc")
    monkeypatch.setenv("PHONEBOTS_BACKEND", "auto")
    monkeypatch.setattr(backend, "_SAID", set())
    with pytest.warns(UserWarning, match="compiled test kernel unavailable .no cc.; using numpy"):
        backend.unavailable("test kernel", "no cc")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        backend.unavailable("test kernel", "no cc")  # said once only
