"""Order of the ``(episode_id, step, stamp)`` messages of one topic: :class:`SequenceGuard`."""
from __future__ import annotations

import math

from mce_irl_ros.ros.conversions.validation import ConversionError

__all__ = ["SequenceGuard", "NEW", "NEXT", "REPEAT", "RESTART"]

_INF = math.inf


#: :meth:`SequenceGuard.check` results.
NEW, NEXT, REPEAT, RESTART = "new", "next", "repeat", "restart"


class _EpisodeSeen:
    __slots__ = ("steps", "max_step", "last_stamp", "capped")

    def __init__(self) -> None:
        self.steps: set = set()
        self.max_step = -1
        self.last_stamp = -_INF
        self.capped = False


class SequenceGuard:
    """Checks the order of the ``(episode_id, step, stamp)`` messages of one topic.

    One simulator publishes each episode's steps once, in order, with non-decreasing stamps,
    and episode ids that grow. :meth:`check` classifies a message against what was accepted
    before (the last ``window`` episodes are remembered, at most ``max_steps`` steps each):

    * ``NEW``: an episode id above every id seen (also the first message of all: a receiver
      that starts mid-episode accepts it), or step 0 of an older, forgotten id (a restarted
      publisher that counts ids from 0 again: the window is reset);
    * ``NEXT``: a step of a known episode not seen before, stamp not older than the last one;
    * ``REPEAT``: a step already accepted (the caller drops it as a duplicate, or -- for the
      lockstep observation consumers -- answers the re-sent request again);
    * ``RESTART`` (only with ``restart_on_step0``): step 0 of a known episode that had got
      further: a restarted simulator reusing ids; the episode is tracked afresh.

    Raises :class:`ConversionError` with reason ``out_of_order`` (a stamp older than the last
    accepted one of that episode) or ``unknown_episode`` (a step > 0 of an id older than the
    current episode and not remembered). A step below the highest one seen but never seen
    itself is accepted (a gap filled: which of two messages is the wrong one is not for a
    receiver to guess). Stamps of 0 (unset) take part like any other value.
    """

    def __init__(self, what: str, *, window: int = 8, max_steps: int = 65536,
                 restart_on_step0: bool = False):
        self.what = what
        self.window = max(1, int(window))
        self.max_steps = int(max_steps)
        self.restart_on_step0 = restart_on_step0
        self._eps: dict[int, _EpisodeSeen] = {}
        self.latest: int | None = None

    def _new(self, episode_id: int) -> _EpisodeSeen:
        e = self._eps[episode_id] = _EpisodeSeen()
        while len(self._eps) > self.window:
            del self._eps[next(iter(self._eps))]      # dicts keep insertion order
        return e

    @staticmethod
    def _accept(e: _EpisodeSeen, step: int, stamp_ns: int, max_steps: int) -> None:
        if not e.capped:
            e.steps.add(step)
            if len(e.steps) > max_steps:  # bounded memory: from now on only the maximum
                e.capped = True
                e.steps = set()
        if step > e.max_step:
            e.max_step = step
        if stamp_ns > e.last_stamp:
            e.last_stamp = stamp_ns

    def check(self, episode_id: int, step: int, stamp_ns: int) -> str:
        e = self._eps.get(episode_id)
        where = f"{self.what} episode {episode_id} step {step}"
        if e is None:
            if self.latest is not None and episode_id < self.latest:
                if step != 0:
                    raise ConversionError(
                        f"{self.what}.episode_id", "unknown_episode",
                        f"{where}: unknown episode (older than the current episode "
                        f"{self.latest} and not among the last {self.window})")
                self._eps.clear()                      # a restarted publisher
            self.latest = episode_id
            self._accept(self._new(episode_id), step, stamp_ns, self.max_steps)
            return NEW
        if self.restart_on_step0 and step == 0 and e.max_step > 0:
            e = self._eps[episode_id] = _EpisodeSeen()
            self._accept(e, step, stamp_ns, self.max_steps)
            return RESTART
        if stamp_ns < e.last_stamp:
            raise ConversionError(f"{self.what}.header.stamp", "out_of_order",
                                  f"{where}: stamp {stamp_ns} ns is older than the last "
                                  f"accepted stamp {e.last_stamp} ns of that episode")
        if (step in e.steps) if not e.capped else (step <= e.max_step):
            if stamp_ns > e.last_stamp:
                e.last_stamp = stamp_ns
            return REPEAT
        self._accept(e, step, stamp_ns, self.max_steps)
        return NEXT

    def duplicate_error(self, episode_id: int, step: int) -> ConversionError:
        """The ConversionError a caller raises for a ``REPEAT`` it drops."""
        return ConversionError(f"{self.what}.step", "duplicate",
                               f"{self.what} episode {episode_id} step {step} was already "
                               "received (duplicate)")

    def accept(self, episode_id: int, step: int, stamp_ns: int) -> str:
        """:meth:`check`, with a ``REPEAT`` raised as a ``duplicate`` ConversionError."""
        r = self.check(episode_id, step, stamp_ns)
        if r == REPEAT:
            raise self.duplicate_error(episode_id, step)
        return r

    def __len__(self) -> int:
        return len(self._eps)
