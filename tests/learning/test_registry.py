"""The one algorithm registry (learning/registry.py): names, labels, configs, trainers, and the
places that read it (pipeline, adversarial run, learner settings) without rclpy."""
from __future__ import annotations

import dataclasses

import pytest

from mce_irl_ros.learning import pipeline as pl
from mce_irl_ros.learning import registry
from mce_irl_ros.learning.adversarial.config import AdversarialConfig


def test_every_algorithm_is_registered_once_with_a_config_and_a_trainer():
    assert registry.names() == ("mce", "me", "airl", "gcl", "gan_gcl")
    assert registry.names(registry.TABULAR) == ("mce", "me")
    assert registry.names(registry.ADVERSARIAL) == ("airl", "gcl", "gan_gcl")
    for name in registry.names():
        a = registry.get(name)
        assert dataclasses.is_dataclass(a.config_class)
        t = a.trainer
        if a.tabular:
            assert callable(t) and a.default_method in ("newton", "lbfgs")
            assert a.config_class is pl.TabularConfig
        else:
            assert all(hasattr(t, k) for k in ("build", "save_extra", "load_extra"))
            assert a.config_class is AdversarialConfig
    assert registry.get("mce").label == "mce_irl" and registry.get("me").label == "me_irl"
    assert registry.get("airl").accepts("replay") and not registry.get("gcl").accepts("replay")


def test_lookup_by_name_or_label_any_case_and_clear_errors():
    assert registry.lookup("MCE").name == "mce"
    assert registry.lookup(" me_irl ").name == "me"
    assert registry.lookup("airl", registry.TABULAR) is None
    assert pl.check_algorithm("MCE_IRL") == "mce"
    with pytest.raises(ValueError, match=r"unknown IRL algorithm 'foo': supported are \['mce', 'me'\]"):
        pl.check_algorithm("foo")
    with pytest.raises(registry.UnknownAlgorithm, match="supported are"):
        registry.get("nope")
    with pytest.raises(ValueError, match="registered twice"):
        registry.register(registry.get("mce"))


def test_an_adversarial_run_refuses_a_tabular_name():
    from mce_irl_ros.learning.adversarial.run import AdversarialRun

    with pytest.raises(ValueError, match="unknown adversarial algorithm 'mce'"):
        AdversarialRun("mce", None, lambda: None)


def test_learner_defaults_come_from_one_table():
    from mce_irl_ros.learning.adversarial.config import TASK_DEFAULTS, learner_defaults

    for gym in (False, True):
        d = learner_defaults(gym)
        for k, v in TASK_DEFAULTS["gym" if gym else "point_mass"].items():
            assert d[k] == v
        assert d["iterations"] == AdversarialConfig().iterations
        assert d["hidden"] == list(AdversarialConfig().hidden)


def test_the_learner_reads_its_algorithm_choices_from_the_registry():
    pytest.importorskip("rclpy")
    from mce_irl_ros.nodes.learner import PARAMS

    assert PARAMS.get("method").choices == ("", *registry.methods())
    assert set(registry.get("me").methods) <= set(registry.methods())
    text = PARAMS.get("algorithm").description + PARAMS.get("algorithm").constraint_text()
    assert all(repr(n) in text for n in registry.names())
