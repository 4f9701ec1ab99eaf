"""``kspin.deep.train`` stays the training function after the CLI module is imported."""

from __future__ import annotations

import importlib

import pytest


def test_train_is_callable_after_importing_the_cli_module(monkeypatch):
    import kspin.deep
    import kspin.deep.run

    mod = importlib.import_module("kspin.deep.train")
    assert kspin.deep.train is mod or kspin.deep.train is kspin.deep.run.train
    calls = []
    monkeypatch.setattr("kspin.deep.train._train", lambda *a, **k: calls.append((a, k)) or "ran")
    assert mod("cfg", resume=None) == "ran"
    assert calls == [(("cfg",), {"resume": None})]


def test_train_rejects_bad_config_through_the_module():
    mod = importlib.import_module("kspin.deep.train")
    from kspin.deep import PPOConfig

    with pytest.raises(ValueError, match="lam"):
        mod(PPOConfig(env_id="Hopper-v5", lam=-1.0))
