"""Loss curves of an adversarial run as a PNG (matplotlib, Agg; no rclpy)."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mce_irl_ros.io.files import atomic_path

__all__ = ["plot_history"]


def plot_history(history: dict[str, Sequence[float]], path, *, title: str = "") -> str:
    """Loss curves (PNG): discriminator / reward loss, accuracies, generator objective and
    entropy, per iteration.  Returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("discriminator / reward loss", ["disc_loss", "loss"]),
              ("discriminator accuracy", ["disc_acc_expert", "disc_acc_gen"]),
              ("generator objective", ["gen_objective"]),
              ("generator entropy (-mean log pi)", ["gen_entropy"])]
    if "log_z" in history or "log_z_estimate" in history:
        panels.append(("log Z", ["log_z", "log_z_estimate"]))
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.2))
    x_key = "env_steps" if history.get("env_steps") else None
    for ax, (name, keys) in zip(np.atleast_1d(axes), panels):
        for k in keys:
            y = history.get(k)
            if y:
                x = history[x_key][:len(y)] if x_key else np.arange(1, len(y) + 1)
                ax.plot(x[:len(y)], y, label=k)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("environment steps" if x_key else "iteration", fontsize=8)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(str(tmp), dpi=80)
    plt.close(fig)
    return str(path)


