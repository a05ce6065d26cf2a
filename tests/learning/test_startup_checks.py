"""The learner's start-up checks without rclpy (issue #33 item 7): absurd parameter sets are
refused with one line before anything is allocated (memory estimate vs a limit; output paths);
a flattening l2 is warned."""
from __future__ import annotations

import os

import pytest

from mce_irl_ros.learning.learner import startup_checks as sc
from mce_irl_ros.learning.learner.config import LearnerSettings, SettingsError
from tests.learning.test_session import _params

GIB = 1024 ** 3


def _settings(tmp_path, **kw):
    kw.setdefault("live", True)
    kw.setdefault("output", str(tmp_path / "m.safetensors"))
    return LearnerSettings.from_params(_params(**kw), gym=False)


def _refusal(fn) -> str:
    with pytest.raises(SettingsError) as e:
        fn()
    msg = str(e.value)
    assert "\n" not in msg, msg
    return msg


def test_the_default_problem_is_small_and_accepted(tmp_path):
    s = _settings(tmp_path)
    n = sc.check_problem_size(s, n_actions=9, horizon=50, available=8 * GIB)
    assert 0 < n < 64 * 1024 ** 2     # 12 x 12 cells, 9 actions, 32 samples: a few MiB
    assert sc.check_startup(s, n_actions=9, horizon=50) == []


@pytest.mark.parametrize("kw, words", [
    ({"grid_bins": [100000, 100000]}, ["10000000000 states", "features"]),
    ({"grid_bins": [2000, 2000]}, ["4000000 states", "features"]),
    ({"samples_per_pair": 10**9}, ["samples_per_pair 1000000000", "transition samples"]),
    ({"horizon": 10**9}, ["horizon 1000000000", "per-step tables"]),
])
def test_absurd_problems_are_refused_with_the_estimate(tmp_path, kw, words):
    s = _settings(tmp_path, **kw)
    msg = _refusal(lambda: sc.check_problem_size(s, n_actions=9, horizon=kw.get("horizon", 50),
                                                 available=8 * GIB))
    assert "the tabular problem needs about" in msg and "half the available memory" in msg
    assert "4.0 GiB" in msg, msg          # the limit: half of the 8 GiB available
    for w in words:
        assert w in msg, msg


def test_max_problem_bytes_is_the_limit_when_given(tmp_path):
    s = _settings(tmp_path, max_problem_bytes=1000)
    msg = _refusal(lambda: sc.check_problem_size(s, n_actions=9, horizon=50, available=8 * GIB))
    assert "(max_problem_bytes)" in msg
    # a neural run or a served net has no tabular problem
    s2 = _settings(tmp_path, grid_bins=[100000, 100000], reward_net="x.safetensors", live=False)
    assert sc.check_problem_size(s2, n_actions=9, horizon=50, available=1) == 0


def test_available_memory_is_known_here():
    assert sc.available_memory_bytes() > 0
    assert sc.format_bytes(3 * GIB) == "3.0 GiB" and sc.format_bytes(10) == "10 B"


def test_output_paths_are_checked_up_front(tmp_path):
    (tmp_path / "dir").mkdir()
    (tmp_path / "f.txt").write_text("a file")
    sc.check_output_paths(_settings(tmp_path, output=str(tmp_path / "new" / "sub" / "m.st")))
    for kw, words in (
            ({"output": str(tmp_path / "dir")}, ["'output'", "is an existing directory"]),
            ({"output": str(tmp_path / "f.txt" / "m.safetensors")}, ["'output'", "f.txt",
                                                                    "is not a directory"]),
            ({"checkpoint": str(tmp_path / "dir")}, ["'checkpoint'", "existing directory"])):
        s = _settings(tmp_path, **kw)
        msg = _refusal(lambda s=s: sc.check_output_paths(s))
        for w in words:
            assert w in msg, msg


def test_an_unwritable_output_directory_is_refused(tmp_path, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access    # (root may write anywhere: the permission answer is faked)
    monkeypatch.setattr(sc.os, "access", lambda p, mode: False if str(p) == str(ro) else
                        real(p, mode))
    s = _settings(tmp_path, output=str(ro / "m.safetensors"))
    assert "cannot write to the directory" in _refusal(lambda: sc.check_output_paths(s))


def test_a_flattening_l2_is_warned(tmp_path):
    assert sc.l2_warning(_settings(tmp_path)) == ""
    w = sc.l2_warning(_settings(tmp_path, l2=500.0))
    assert "'l2' = 500" in w and "nearly flat" in w and "\n" not in w
    assert sc.check_startup(_settings(tmp_path, l2=500.0), n_actions=9, horizon=50) == [w]


def test_the_source_parameter_is_checked_up_front(tmp_path):
    from mce_irl_ros.learning.learner.bag_dataset import BagRefused, check_source, is_spec_source

    assert not is_spec_source("") and not is_spec_source("builtin:transition")
    check_source("")
    bad = tmp_path / "bad.yaml"
    bad.write_text("state: [{topic: /joint_states}]\ntiming: {tolerance_s: -1}\n")
    for src in (str(tmp_path / "missing.yaml"), str(bad)):
        with pytest.raises(BagRefused) as e:
            check_source(src)
        assert str(e.value).startswith("parameter 'source': source spec") and "\n" not in str(e.value)
    # live with a spec: the spec's topics make the live transitions (ros.live_source), no warning
    assert sc.check_startup(_settings(tmp_path, source=str(bad)), n_actions=9, horizon=50) == []
