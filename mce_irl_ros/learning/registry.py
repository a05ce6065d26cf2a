"""The one table of IRL algorithms: name -> config dataclass -> trainer.

Every algorithm the project learns with is registered here once, by one :func:`register`
line: its ``algorithm`` parameter name, the label a learned model carries
(``RewardModel.algorithm``), its kind (``"tabular"``: a linear reward on the point-mass grid,
:mod:`mce_irl_ros.learning.pipeline`; ``"adversarial"``: a reward net against a
stable-baselines3 generator, :mod:`mce_irl_ros.learning.adversarial.run`), its config
dataclass and its trainer.  Config and trainer are ``"module:attribute"`` references,
imported when first used, so reading the table imports neither torch nor the algorithms.

* a tabular trainer is ``trainer(mdp, features, trajectories, *, method, max_iter, gap_tol,
  l2, callback) -> IRLResult`` (:func:`~mce_irl_ros.core.mce_irl.mce_irl`'s signature);
  ``default_method`` is its optimiser when none is asked for;
* an adversarial trainer is an object with ``build(run)`` (makes ``run.net`` and
  ``run.trainer``), ``save_extra(run) -> (tensors, state)`` and ``load_extra(run, tensors)``
  (:mod:`mce_irl_ros.learning.adversarial.algorithms`).

``options`` names the algorithm-specific settings it accepts (``"replay"``: a replay buffer of
past generator episodes; ``"reward_input_norm"``: running input normalisation of its nets).

Adding an algorithm touches two files: the module with its trainer, and one ``register``
line below.  The learner's ``algorithm`` parameter, its description and its checks, the
model labels and the unknown-name errors all come from this table.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any

__all__ = ["FEATURES", "Algorithm", "register", "get", "names", "lookup", "describe", "methods", "UnknownAlgorithm",
           "TABULAR", "ADVERSARIAL"]

#: Feature maps of the tabular algorithms' linear reward (one-hot): r(s) or r(s, a).
FEATURES = ("state", "state_action")
TABULAR = "tabular"
ADVERSARIAL = "adversarial"


class UnknownAlgorithm(ValueError):
    """An algorithm name that is not registered (of the kind asked for)."""


def _resolve(ref: str) -> Any:
    module, _, attr = ref.partition(":")
    return getattr(importlib.import_module(module), attr)


@dataclass(frozen=True)
class Algorithm:
    """One registered algorithm (see the module docstring)."""

    name: str                    # the learner's ``algorithm`` parameter value
    label: str                   # RewardModel.algorithm / the net files' "algorithm"
    kind: str                    # TABULAR | ADVERSARIAL
    config_ref: str              # "module:Class" of its config dataclass
    trainer_ref: str             # "module:callable_or_object" of its trainer
    summary: str                 # a few words for the parameter description
    default_method: str = ""     # tabular: the optimiser when ``method`` is ''
    methods: tuple[str, ...] = ()    # tabular: the optimisers its trainer takes
    options: frozenset[str] = field(default_factory=frozenset)

    @property
    def config_class(self) -> type:
        return _resolve(self.config_ref)

    @property
    def trainer(self) -> Any:
        return _resolve(self.trainer_ref)

    @property
    def tabular(self) -> bool:
        return self.kind == TABULAR

    def accepts(self, option: str) -> bool:
        return option in self.options


_REGISTRY: dict[str, Algorithm] = {}


def register(algorithm: Algorithm) -> Algorithm:
    if algorithm.kind not in (TABULAR, ADVERSARIAL):
        raise ValueError(f"algorithm {algorithm.name!r}: unknown kind {algorithm.kind!r}")
    if algorithm.name in _REGISTRY:
        raise ValueError(f"algorithm {algorithm.name!r} is registered twice")
    _REGISTRY[algorithm.name] = algorithm
    return algorithm


def names(kind: str | None = None) -> tuple[str, ...]:
    """Registered names (of ``kind``), in registration order."""
    return tuple(n for n, a in _REGISTRY.items() if kind is None or a.kind == kind)


def lookup(name: str, kind: str | None = None) -> Algorithm | None:
    """The algorithm called ``name`` (its parameter name or its label, any case), or None."""
    key = str(name).strip().lower()
    for a in _REGISTRY.values():
        if (kind is None or a.kind == kind) and key in (a.name, a.label):
            return a
    return None


def methods() -> tuple[str, ...]:
    """Every tabular optimiser of the registry, in order (the learner's ``method`` choices)."""
    out: list[str] = []
    for a in _REGISTRY.values():
        out += [m for m in a.methods if m not in out]
    return tuple(out)


def describe(kind: str | None = None) -> str:
    """``'mce' = ..., 'me' = ...`` for messages and parameter descriptions."""
    return ", ".join(f"{a.name!r} = {a.summary}" for a in _REGISTRY.values()
                     if kind is None or a.kind == kind)


def get(name: str, kind: str | None = None) -> Algorithm:
    """:func:`lookup` or :class:`UnknownAlgorithm` listing the supported names."""
    a = lookup(name, kind)
    if a is None:
        what = "IRL" if kind in (None, TABULAR) else kind
        raise UnknownAlgorithm(f"unknown {what} algorithm {name!r}: supported are "
                               f"{sorted(names(kind))} ({describe(kind)})")
    return a


_TAB_CFG = "mce_irl_ros.learning.pipeline:TabularConfig"
_ADV_CFG = "mce_irl_ros.learning.adversarial.config:AdversarialConfig"
_ADV = "mce_irl_ros.learning.adversarial.algorithms:"

# ---------------------------------------------------------------------------- the table
register(Algorithm("mce", "mce_irl", TABULAR, _TAB_CFG, "mce_irl_ros.core.mce_irl:mce_irl",
                   "maximum causal entropy IRL", default_method="newton",
                   methods=("newton", "lbfgs", "gradient", "adam")))
register(Algorithm("me", "me_irl", TABULAR, _TAB_CFG, "mce_irl_ros.core.me_irl:me_irl",
                   "maximum entropy IRL, eq. 56", default_method="lbfgs",
                   methods=("lbfgs", "gradient", "adam")))
register(Algorithm("airl", "airl", ADVERSARIAL, _ADV_CFG, _ADV + "AIRL_SPEC",
                   "adversarial IRL", options=frozenset({"replay", "reward_input_norm"})))
register(Algorithm("gcl", "gcl", ADVERSARIAL, _ADV_CFG, _ADV + "GCL_SPEC",
                   "guided cost learning"))
register(Algorithm("gan_gcl", "gan_gcl", ADVERSARIAL, _ADV_CFG, _ADV + "GAN_GCL_SPEC",
                   "GAN-guided cost learning"))
