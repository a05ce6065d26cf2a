"""The replay node's ROS-free parts: its start condition and its clock.

* :func:`parse_wait` / :func:`wait_status`: ``wait_for_subscribers`` is an int N (start once
  >= N subscriptions on the replayed topics are known and every known one is matched; 0 = at
  once) or a list of topics ``'name'`` / ``'name:N'`` (each has >= N matched subscribers).
* :class:`DamageReport`: the damaged chunks a reader skipped (``BagReader.skipped_chunks``)
  and its notes, reported as they come, counted for the summary, and the exit code they give
  (1 unless ``allow_skip_corrupt``).
* :class:`Schedule`: a bag message is due at ``t0 + (log_time - first_log_time + offset) /
  rate``; a loop's next pass starts one mean message interval after the previous pass ended.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from mce_irl_ros.ros.params import ConfigError

__all__ = ["parse_wait", "wait_status", "DamageReport", "Schedule"]

WaitSpec = int | list[tuple[str, int]]


def parse_wait(spec: Any, replayed: Iterable[str]) -> WaitSpec:
    """The checked ``wait_for_subscribers`` (an int >= 0, or [(absolute topic, count)]), or a
    :class:`ConfigError` naming the parameter."""
    replayed = list(replayed)
    if isinstance(spec, bool) or spec is None:
        raise ConfigError(f"parameter 'wait_for_subscribers' must be an int or a list of "
                          f"topics, got {spec!r}")
    if isinstance(spec, int):
        if spec < 0:
            raise ConfigError(f"parameter 'wait_for_subscribers' must be >= 0, got {spec}")
        return spec
    if isinstance(spec, str):
        spec = spec.replace(",", " ").split()
    targets: list[tuple[str, int]] = []
    for item in spec:
        name, _, n = str(item).partition(":")
        name = "/" + name.strip().lstrip("/")
        if name not in replayed:
            raise ConfigError(f"parameter 'wait_for_subscribers': {name} is not replayed "
                              f"(replayed: {replayed})")
        try:
            targets.append((name, int(n) if n else 1))
        except ValueError:
            raise ConfigError(f"parameter 'wait_for_subscribers': bad count in "
                              f"{item!r}") from None
    return targets


def wait_status(spec: WaitSpec, known: Mapping[str, int],
                matched: Mapping[str, int]) -> tuple[bool, str]:
    """(start now?, what is missing) from the subscriptions ``known`` in the graph and
    ``matched`` to our publishers, per replayed topic."""
    if isinstance(spec, int):
        if spec == 0:
            return True, ""
        total = sum(known.values())
        unmatched = [t for t in known if matched[t] < known[t]]
        if total >= spec and not unmatched:
            return True, ""
        return False, (f"{total}/{spec} subscriptions known"
                       + (f", not yet matched on {unmatched}" if unmatched else ""))
    missing = [f"{t}: {matched[t]}/{n}" for t, n in spec if matched[t] < n]
    return (not missing), ", ".join(missing)


class DamageReport:
    """What a bag reader skipped, told once each: :meth:`new_notes` returns the reader's notes
    not yet reported (the damaged chunks named by file and byte offset among them)."""

    def __init__(self, reader: Any, allow_skip_corrupt: bool):
        self.reader = reader
        self.allow = bool(allow_skip_corrupt)
        self._told = 0

    def new_notes(self) -> list[str]:
        notes = list(getattr(self.reader, "notes", []))
        out, self._told = notes[self._told:], len(notes)
        return out

    @property
    def chunks(self) -> int:
        return len(getattr(self.reader, "skipped_chunks", {}))

    @property
    def messages(self) -> int:
        """Messages in the skipped chunks (from their message indexes; a lower bound)."""
        return sum(getattr(self.reader, "skipped_chunks", {}).values())

    def exit_code(self) -> int:
        return 1 if self.chunks and not self.allow else 0

    def summary(self) -> str:
        if not self.chunks:
            return ""
        return (f"; skipped {self.chunks} damaged chunk(s) (>= {self.messages} messages)"
                + ("" if self.allow else ": exit 1 (allow_skip_corrupt:=true to accept)"))


class Schedule:
    """Wall-clock due times of bag messages at ``rate``, across loops."""

    def __init__(self, rate: float):
        self.rate = float(rate)
        self.bag_t0: int | None = None
        self.bag_last: int | None = None
        self.offset_ns = 0
        self.per_loop = 0
        self.loops_done = 0
        self.wall_t0 = 0.0
        self.max_late_s = 0.0

    def start(self, first_log_ns: int, wall_now: float) -> None:
        self.bag_t0 = first_log_ns
        self.wall_t0 = wall_now

    def due(self, log_ns: int) -> float:
        return self.wall_t0 + (log_ns - self.bag_t0 + self.offset_ns) / 1e9 / self.rate

    def sent(self, log_ns: int, late_s: float) -> None:
        self.bag_last = log_ns
        if late_s > self.max_late_s:
            self.max_late_s = late_s

    def next_loop(self, published_total: int) -> None:
        """The bag ended: shift the next pass by its span plus one mean message interval."""
        if self.loops_done == 0:
            self.per_loop = published_total
        self.loops_done += 1
        span = (self.bag_last or self.bag_t0) - self.bag_t0
        self.offset_ns += span + span // max(1, self.per_loop - 1)
