"""DDS-level settings and waits: the Fast DDS profile the node processes use
(:func:`configure_dds`, the package data file ``fastdds_profile_bounded.xml``; the same without
the reader sample limit in ``fastdds_profile.xml``), and waiting for
publishers to match (:func:`wait_matched`) or for subscribers to acknowledge
(:func:`wait_acked`)."""
from __future__ import annotations

import functools
import os
import re
import stat
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rclpy.node import Node

__all__ = ["PROFILE_PATH", "BOUNDED_PROFILE_PATH", "QOS_FROM_XML_VAR", "READER_MAX_SAMPLES",
           "LIMITED_TOPICS", "UNBOUNDED_BY_DEFAULT", "configure_dds", "check_profile",
           "namespaced_topics", "check_topic_name", "bounded_profile_xml", "limited_readers",
           "unlimited_data_readers", "wait_matched", "wait_acked"]


#: The Fast DDS profile of the node processes without the reader sample limit (the recorder's
#: default, :data:`UNBOUNDED_BY_DEFAULT`; the other nodes' default, :data:`BOUNDED_PROFILE_PATH`,
#: is this file plus that limit), shipped as package data (both are
#: static; nothing is written at run time, and nothing is read from a shared temp directory). It
#: gives writers a 50 ms heartbeat instead of the default 3 s: a reliable writer learns that a
#: reader has everything (and a reader that matched the writer a moment after the writer matched it
#: asks for what it missed) only on a heartbeat: with 3 s, ``wait_for_all_acked`` took ~2.5 s and a
#: recorder that was matched late by a second got the first samples only after seconds, or never if
#: the simulator had exited. Participants announce themselves every 0.5 s with a 3 s lease (Fast
#: DDS defaults: 3 s / 20 s), so the peers of a killed process (kill -9: no goodbye) unmatch it
#: after ~3 s, not 20 s: a lockstep simulator with ``pause_when_unmatched`` stops publishing to a
#: dead recorder that much sooner (see docs/reliability.md).
#:
#: With it, :func:`configure_dds` sets ``RMW_FASTRTPS_USE_QOS_FROM_XML=1`` so that the profile's
#: data reader history memory policy DYNAMIC is used (rmw_fastrtps otherwise forces
#: PREALLOCATED_WITH_REALLOC, whose payload pool keeps every buffer it grew: after a flood of
#: 8 MB samples the gigabytes stayed resident). That variable also hands the writers' publish
#: mode, data sharing and the discovery endpoints' history memory to the XML; the profile sets
#: each to what rmw_fastrtps sets by default (SYNCHRONOUS, OFF, PREALLOCATED_WITH_REALLOC).
#:
#: The default of every node but the recorder, :data:`BOUNDED_PROFILE_PATH`, is this profile
#: plus a sample limit on the
#: readers of the contract's data topics (:data:`LIMITED_TOPICS`:
#: rmw_fastrtps gives a reader the profile named after its ROS topic) to
#: :data:`READER_MAX_SAMPLES` samples held at once (resourceLimitsQos; received and not yet
#: taken, or being reassembled from fragments, + 1 extra), whatever the ROS depth: what a flood
#: of large samples leaves waiting in a node is ~9 x the sample size (rclpy hands a sample to
#: Python only after Fast DDS stored it whole, and Fast DDS has no per-reader byte limit). A
#: sample that arrives while the reader is full is neither stored nor acknowledged, so a reliable
#: writer sends it again: nothing is overwritten in the reader, the writer's own history
#: (KEEP_LAST 1000 for these topics) is the buffer. Fast DDS's intra-process delivery is off:
#: with the limit it lost refused samples for good (docs/reliability.md "Bounded memory under
#: floods"). A refused sample waits in the writer, so a writer must wait for the
#: acknowledgements before it exits (the simulator does, ``ack_timeout_s``): before it did, a
#: simulator stopped while the recorder was behind lost that backlog (tests/faults/
#: test_shutdown_drain.py); a writer killed -9 cannot, hence the recorder's default
#: (:data:`UNBOUNDED_BY_DEFAULT`). ``MCE_IRL_ROS_FASTDDS_PROFILE=unbounded`` selects
#: :data:`PROFILE_PATH` (no sample limit) for every node, ``=bounded`` the limit for every node.
PROFILE_PATH = Path(__file__).resolve().with_name("fastdds_profile.xml")
#: The default profile of every node but the recorder: :data:`PROFILE_PATH` with the reader
#: sample limit of the data topics.
BOUNDED_PROFILE_PATH = Path(__file__).resolve().with_name("fastdds_profile_bounded.xml")
#: max_samples (and max_samples_per_instance) of the readers of :data:`LIMITED_TOPICS`.
READER_MAX_SAMPLES = 8
#: The topics whose readers get the sample limit (absolute names: a namespaced node's readers
#: get the default reader profile, without it, unless the profile in use names them too:
#: :func:`bounded_profile_xml`, the ``dds_profile`` command): the simulator's data topics but
#: ``joint_states`` (a standard topic that source specs read BEST_EFFORT, where a full reader
#: would lose samples instead of having them sent again).
LIMITED_TOPICS = ("/transition", "/observation", "/action", "/episode_event",
                  "/evaluation/true_reward")

_MAX_PROFILE_BYTES = 1 << 20
#: rmw_fastrtps' switch: "1" = take history memory policy, publish mode and data sharing from the
#: XML profile instead of its built-in overrides.
QOS_FROM_XML_VAR = "RMW_FASTRTPS_USE_QOS_FROM_XML"


def check_profile(path: str | os.PathLike) -> str | None:
    """None if ``path`` is a readable regular file that looks like a Fast DDS profile, else
    the reason. Opened non-blocking (a FIFO or device there is refused, never waited on) and
    checked with fstat on the open descriptor."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        return f"cannot open {path}: {exc.strerror or exc}"
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            return f"{path} is not a regular file"
        if st.st_size > _MAX_PROFILE_BYTES:
            return f"{path} is larger than {_MAX_PROFILE_BYTES} bytes"
        head = os.read(fd, 4096)
    except OSError as exc:
        return f"cannot read {path}: {exc.strerror or exc}"
    finally:
        os.close(fd)
    if b"<profiles" not in head:
        return f"{path} is not a Fast DDS profile (no <profiles> element)"
    return None


#: Nodes whose default is the profile WITHOUT the reader sample limit (:data:`PROFILE_PATH`):
#: the recorder, whose job is to lose nothing. With the limit, what a lagging reader has not
#: accepted waits in its writer, and a writer killed -9 (a simulator, a controller) takes it
#: along: in tests/faults/test_restart_record.py at load 5-6, 3 of 11 runs with every node
#: bounded lost 2-7 of a killed demonstrator's actions from the bag (0 of 6 with the recorder
#: unbounded); a CI run lost a killed simulator's last episode. The recorder's reader takes
#: everything up to the ROS depth instead, so a flood of large messages can hold up to depth
#: x their size in it (freed once taken: DYNAMIC memory). ``MCE_IRL_ROS_FASTDDS_PROFILE=bounded``
#: bounds it too (docs/reliability.md "Bounded memory under floods").
UNBOUNDED_BY_DEFAULT = ("recorder",)


def configure_dds(profile: str | os.PathLike | None = None, *, node: str = "") -> str | None:
    """Point Fast DDS (``FASTRTPS_DEFAULT_PROFILES_FILE``) at the package's profile
    (:data:`BOUNDED_PROFILE_PATH`, or ``profile``) and set ``RMW_FASTRTPS_USE_QOS_FROM_XML=1``
    so that its reader history memory policy applies, unless the user set a profile file,
    another RMW is selected, or ``MCE_IRL_ROS_FASTDDS_PROFILE=0`` (``=unbounded``:
    :data:`PROFILE_PATH`, the profile without the reader sample limit). What the user set wins:
    with their own profile file nothing is changed; a user-set ``RMW_FASTRTPS_USE_QOS_FROM_XML``
    (e.g. ``0``: rmw_fastrtps's own overrides, the behaviour before) or
    ``RMW_FASTRTPS_PUBLICATION_MODE`` (which rmw_fastrtps ignores in XML mode) is kept and the
    variable is not set. ``node`` (the node process's name, as :func:`runtime.run` passes it):
    the nodes of :data:`UNBOUNDED_BY_DEFAULT` (the recorder) get :data:`PROFILE_PATH` unless
    ``MCE_IRL_ROS_FASTDDS_PROFILE=bounded``. Any other value of ``MCE_IRL_ROS_FASTDDS_PROFILE``
    is the path of a profile file to use the same way (e.g. one :func:`bounded_profile_xml`
    wrote for a namespace). Call before ``rclpy.init``; child processes inherit both variables.
    ``FASTRTPS_DEFAULT_PROFILES_FILE`` naming one of the package's two profiles is what a parent
    process's ``configure_dds`` set, not the user's choice: it is decided again here (a recorder
    started by a process that configured itself as a bounded node still gets its own default).

    Returns None when the profile is in use (or left alone on purpose), else the reason it
    cannot be used (the node then runs on Fast DDS's defaults: the caller logs the reason).
    Nothing is written, and no predictable path in a shared directory is touched."""
    rmw = os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    choice = os.environ.get("MCE_IRL_ROS_FASTDDS_PROFILE", "")
    if not rmw.startswith("rmw_fastrtps") or choice == "0":
        return None
    inherited = os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", "")
    if (inherited and inherited not in (os.fspath(PROFILE_PATH), os.fspath(BOUNDED_PROFILE_PATH))) \
            or os.environ.get("FASTDDS_DEFAULT_PROFILES_FILE"):
        return None   # the user's own profile file
    default = _user_profile(choice)
    if default is None:
        unbounded = choice == "unbounded" or (not choice and node in UNBOUNDED_BY_DEFAULT)
        default = PROFILE_PATH if unbounded else BOUNDED_PROFILE_PATH
    path = os.fspath(default if profile is None else profile)
    problem = check_profile(path)
    if problem is not None:
        return (f"Fast DDS profile not used ({problem}): running on Fast DDS defaults (3 s "
                "writer heartbeat, 20 s participant lease); reinstall mce_irl_ros or set "
                "FASTRTPS_DEFAULT_PROFILES_FILE")
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = path
    if QOS_FROM_XML_VAR not in os.environ and "RMW_FASTRTPS_PUBLICATION_MODE" not in os.environ:
        os.environ[QOS_FROM_XML_VAR] = "1"
    return None


def _user_profile(choice: str) -> Path | None:
    """The profile file ``MCE_IRL_ROS_FASTDDS_PROFILE=<path>`` names (e.g. one written by
    ``dds_profile --namespace /robot1``); None for ``""``, ``0``, ``bounded``, ``unbounded``."""
    return None if choice in ("", "0", "bounded", "unbounded") else Path(choice).expanduser()


def check_topic_name(topic: str) -> None:
    """Raise ValueError naming ``topic`` unless it is a valid absolute ROS topic name."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_full_topic_name import validate_full_topic_name

    try:
        validate_full_topic_name(topic)
    except InvalidTopicNameException as exc:
        first = str(exc).splitlines()[0]
        raise ValueError(f"not an absolute ROS topic name: {topic!r} ({first})") from None


_READER_RE = re.compile(r'(?s)\n  <data_reader profile_name="/transition">.*?</data_reader>\n')


def namespaced_topics(namespace: str) -> tuple[str, ...]:
    """:data:`LIMITED_TOPICS` as a node in ``namespace`` (e.g. ``/robot1``) names them."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return tuple(ns + t for t in LIMITED_TOPICS)


def bounded_profile_xml(topics: Sequence[str]) -> str:
    """The text of the default profile (:data:`BOUNDED_PROFILE_PATH`) with the reader sample
    limit on ``topics`` too: absolute ROS topic names, e.g. :func:`namespaced_topics` of a
    namespace, or where a remapping put a data topic. rmw_fastrtps matches a reader's profile
    by its exact topic name, so a node in ``/robot1`` needs ``/robot1/transition`` named.
    Raises ValueError naming a topic that is not a valid absolute ROS topic name
    (:func:`check_topic_name`)."""
    for topic in topics:
        check_topic_name(topic)
    text = BOUNDED_PROFILE_PATH.read_text(encoding="utf-8")
    block = _READER_RE.search(text)
    if block is None:   # pragma: no cover - the package file is tested
        raise RuntimeError(f"{BOUNDED_PROFILE_PATH}: no /transition reader profile to copy")
    added: list[str] = []
    for topic in topics:
        if topic not in LIMITED_TOPICS and topic not in added:
            added.append(topic)
    extra = "".join(block.group(0).replace('"/transition"', f'"{t}"', 1) for t in added)
    end = text.rindex("</profiles>")
    return text[:end].rstrip("\n") + "\n" + extra.lstrip("\n") + text[end:]


@functools.lru_cache(maxsize=8)
def limited_readers(path: str) -> frozenset[str]:
    """The topics that the profile file ``path`` gives a reader sample limit (named
    data_reader profiles with a ``max_samples``); empty if it cannot be read or parsed. Read
    once per process and path (Fast DDS, too, reads its profile file once)."""
    import xml.etree.ElementTree as ET

    if check_profile(path) is not None:
        return frozenset()
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return frozenset()
    ns = root.tag[:root.tag.index("}") + 1] if root.tag.startswith("{") else ""
    return frozenset(el.get("profile_name", "") for el in root.iter(ns + "data_reader")
                     if el.get("is_default_profile") != "true"
                     and el.find(f"{ns}topic/{ns}resourceLimitsQos/{ns}max_samples") is not None)


def unlimited_data_readers(topic_names: Sequence[str]) -> list[str]:
    """Of a node's subscription topics, the data topics (named like one of
    :data:`LIMITED_TOPICS`, in any namespace) whose readers get no sample limit from the
    bounded profile in use (``FASTRTPS_DEFAULT_PROFILES_FILE`` is the package's
    :data:`BOUNDED_PROFILE_PATH` or the file ``MCE_IRL_ROS_FASTDDS_PROFILE`` names, as
    :func:`configure_dds` sets it here or in a parent process): a namespaced node with the
    package profile. Empty with no profile, the unbounded one, or a profile file of the user's
    set directly (theirs to decide)."""
    active = os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", "")
    choice = os.environ.get("MCE_IRL_ROS_FASTDDS_PROFILE", "")
    user = _user_profile(choice)
    mine = os.fspath(user) if user is not None else \
        os.fspath(BOUNDED_PROFILE_PATH) if choice in ("", "bounded") else None
    if not active or active != mine:
        return []
    limited = limited_readers(active)
    bases = {t.rsplit("/", 1)[1] for t in LIMITED_TOPICS}
    return sorted({t for t in topic_names
                   if t.rsplit("/", 1)[-1] in bases and t not in limited})


def wait_matched(node: Node, publisher: Any, timeout_s: float) -> bool:
    """Block (polling, up to ``timeout_s``) until ``publisher`` has matched every subscription
    the graph knows on its topic. A VOLATILE writer never sends a reader what it wrote before
    matching it, so call this before the first publish that a late-matched subscriber (e.g. a
    recorder) must not miss. True if all matched."""
    topic = publisher.topic_name
    deadline = time.monotonic() + timeout_s
    while publisher.get_subscription_count() < node.count_subscribers(topic):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.002)
    return True


def wait_acked(node: Node, publishers: dict[str, Any], timeout_s: float) -> list[str]:
    """Wait (up to ``timeout_s`` in all) until every matched subscriber of each publisher has
    acknowledged all samples; returns the topics that timed out."""
    from rclpy.duration import Duration

    late = []
    deadline = time.monotonic() + timeout_s
    for name, pub in publishers.items():
        if not pub.get_subscription_count():
            continue
        left = max(deadline - time.monotonic(), 0.001)
        if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            late.append(name)
    return late
