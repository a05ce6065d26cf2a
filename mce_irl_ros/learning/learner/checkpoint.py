"""The tabular learner's checkpoint: the last model and every live transition, with the
counters and the configuration a resume must agree on (safetensors, atomic; no rclpy).

:class:`CheckpointKeeper` saves a :class:`~mce_irl_ros.learning.learner.session.LearnerSession`'s state
to ``checkpoint`` (after each learn, and periodically while new transitions come in) and
reloads it at start-up (``resume``), refusing one of another configuration.
"""
from __future__ import annotations

import time
from typing import Any

from mce_irl_ros.io.reward_model import (
    LearnerCheckpoint,
    RewardModelFileError,
    load_learner_checkpoint,
    save_learner_checkpoint,
)
from mce_irl_ros.learning.learner.config import SettingsError

__all__ = ["CheckpointKeeper"]


class CheckpointKeeper:
    def __init__(self, session: Any):
        self.session = session
        self.saved = 0                 # checkpoints written
        self._saved_len = 0            # live transitions in the last checkpoint
        self._saved_model = None

    @property
    def path(self) -> str:
        return self.session.settings.checkpoint

    def config(self) -> dict:
        """What a checkpoint must agree on to be resumed."""
        ss = self.session
        s = ss.settings
        return {"task": ss.task.name, "grid_bins": list(s.bins), "horizon": ss.horizon,
                "algorithm": s.algorithm, "features": s.features, "state_dim": ss.state_dim}

    def save(self, why: str) -> None:
        ss = self.session
        t0 = time.perf_counter()
        try:
            ck = LearnerCheckpoint(
                self.config(),
                {**ss.live.counters(), "learns": ss.learns,
                 "transitions_heard": ss.transitions_heard},
                ss.live.columns(), ss.model)
            save_learner_checkpoint(ck, self.path)
        except (OSError, ValueError) as exc:
            ss.log.error(f"cannot save the checkpoint {self.path}: {exc}",
                         throttle_duration_sec=10.0)
            return
        self._saved_len = len(ss.live)
        self._saved_model = ss.model
        self.saved += 1
        text = (f"checkpoint saved ({why}): {len(ss.live)} live transitions, model "
                f"{ss.model.reward_model_id if ss.model else '(none)'} -> "
                f"{self.path} in {time.perf_counter() - t0:.3f} s")
        if why == "after learning":
            ss.log.info(text)
        else:
            ss.log.info(text, throttle_duration_sec=30.0)

    def periodic(self) -> None:
        ss = self.session
        if len(ss.live) != self._saved_len or ss.model is not self._saved_model:
            self.save("periodic")

    def load(self, accept=None) -> None:
        """Reload the checkpoint (SettingsError naming it when it cannot be used)."""
        ss = self.session
        try:
            ck = load_learner_checkpoint(self.path)
        except RewardModelFileError as exc:
            raise SettingsError(f"parameter 'checkpoint': {exc}") from None
        want = self.config()
        diff = {k: (ck.config.get(k), v) for k, v in want.items() if ck.config.get(k) != v}
        if diff:
            raise SettingsError(f"checkpoint {self.path!r} does not match this learner: "
                                + "; ".join(f"{k} {a!r} in the checkpoint, {b!r} here"
                                            for k, (a, b) in diff.items()))
        cols = ck.live
        if cols["state"].shape[0] and cols["state"].shape[1] != ss.state_dim:
            raise SettingsError(f"checkpoint {self.path!r}: states have "
                                f"{cols['state'].shape[1]} elements, expected {ss.state_dim}")
        if ck.model is not None and ck.model.grid_bins != ss.settings.bins:
            raise SettingsError(f"checkpoint {self.path!r}: its model's grid "
                                f"{list(ck.model.grid_bins)} is not {list(ss.settings.bins)}")
        ss.live.restore(cols, ck.counters, accept)
        if ck.model is not None:
            ss.model = ck.model
            ss.disc = ck.model.discretiser()
        self._saved_len = len(ss.live)
        self._saved_model = ss.model
        ss.resumed = {"transitions": ck.n_transitions, "complete_episodes": ss.live.complete,
                      "model": ck.model.reward_model_id if ck.model else ""}
        ss.log.info(f"resumed from checkpoint {self.path}: {ck.n_transitions} live "
                    f"transitions ({ss.live.complete} complete episodes), model "
                    f"{ck.model.reward_model_id if ck.model else '(none)'}")
