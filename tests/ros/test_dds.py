"""ros/dds.py: the Fast DDS profile is the package's data file, never a file in a shared temp
directory (issue #33 finding 1), it is left alone where it does not apply, and a profile that
cannot be used is said in the node log. The profile is used with RMW_FASTRTPS_USE_QOS_FROM_XML=1
(data readers with DYNAMIC history memory and a sample limit, everything else as rmw_fastrtps
sets it; issue #33 flood), Fast DDS parses it without an error, a burst over the readers' limit
arrives whole, and what the user set wins."""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import textwrap
import threading
import xml.etree.ElementTree as ET

import pytest

pytest.importorskip("rclpy")

from mce_irl_ros.ros import dds  # noqa: E402

_VARS = ("RMW_IMPLEMENTATION", "MCE_IRL_ROS_FASTDDS_PROFILE", "FASTRTPS_DEFAULT_PROFILES_FILE",
         "FASTDDS_DEFAULT_PROFILES_FILE", "RMW_FASTRTPS_USE_QOS_FROM_XML",
         "RMW_FASTRTPS_PUBLICATION_MODE")
_NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


@pytest.fixture
def env(monkeypatch, tmp_path):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    for k in _VARS:
        monkeypatch.delenv(k, raising=False)
    return monkeypatch


def _old_path(tmp_path) -> str:
    """Where the profile used to be written (a guessable name in the shared temp dir)."""
    return os.path.join(str(tmp_path), f"mce_irl_ros_fastdds_{os.getuid()}_v2.xml")


def _configure_in_thread(timeout_s: float = 5.0):
    out: dict = {}
    th = threading.Thread(target=lambda: out.setdefault("r", dds.configure_dds()), daemon=True)
    th.start()
    th.join(timeout_s)
    assert not th.is_alive(), "configure_dds hung"
    return out["r"]


def test_profile_is_package_data(env, tmp_path):
    for path in (dds.PROFILE_PATH, dds.BOUNDED_PROFILE_PATH):
        assert path.is_file() and path.parent.name == "ros"
        text = path.read_text(encoding="utf-8")
        assert "<heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec>" in text
        assert "<leaseDuration><sec>3</sec>" in text
    assert dds.configure_dds() is None
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(dds.BOUNDED_PROFILE_PATH)
    assert os.environ["RMW_FASTRTPS_USE_QOS_FROM_XML"] == "1"
    assert not list(tmp_path.iterdir())  # (d) nothing written, no .tmp left behind


def _default(root, tag):
    (el,) = [e for e in root.iter(_NS + tag) if e.get("is_default_profile") == "true"]
    return el


@pytest.mark.parametrize("which", ["PROFILE_PATH", "BOUNDED_PROFILE_PATH"])
def test_profile_sets_what_rmw_fastrtps_would_except_reader_memory(which):
    """In XML mode rmw_fastrtps leaves publish mode, history memory policy, data sharing and the
    discovery endpoints' memory to the profile: each is what rmw sets, but the readers' memory."""
    root = ET.parse(getattr(dds, which)).getroot()
    builtin = _default(root, "participant").find(f"{_NS}rtps/{_NS}builtin")
    assert builtin.findtext(_NS + "readerHistoryMemoryPolicy") == "PREALLOCATED_WITH_REALLOC"
    assert builtin.findtext(_NS + "writerHistoryMemoryPolicy") == "PREALLOCATED_WITH_REALLOC"
    writer, reader = _default(root, "data_writer"), _default(root, "data_reader")
    assert writer.findtext(f"{_NS}qos/{_NS}publishMode/{_NS}kind") == "SYNCHRONOUS"
    assert writer.findtext(_NS + "historyMemoryPolicy") == "PREALLOCATED_WITH_REALLOC"
    assert reader.findtext(_NS + "historyMemoryPolicy") == "DYNAMIC"
    for el in (writer, reader):
        assert el.findtext(f"{_NS}qos/{_NS}data_sharing/{_NS}kind") == "OFF"


def test_profile_bounds_what_waits_in_a_reader():
    """The readers of the contract's data topics (profiles named after the topic) hold at most
    READER_MAX_SAMPLES samples (+ 1 extra) whatever the ROS depth (issue #33 flood), consistently
    (max_samples = max_instances x per instance), with the default reader's settings otherwise;
    other readers keep Fast DDS's limits; the intra-process shortcut is off (with the limit it
    lost refused samples for good). In the bounded profile (the default); the unbounded one
    (``MCE_IRL_ROS_FASTDDS_PROFILE=unbounded``) has no named reader profiles."""
    plain = ET.parse(dds.PROFILE_PATH).getroot()
    assert [e for e in plain.iter(_NS + "data_reader")
            if e.get("is_default_profile") != "true"] == []
    assert plain.find(_NS + "library_settings") is None
    root = ET.parse(dds.BOUNDED_PROFILE_PATH).getroot()
    default = _default(root, "data_reader")
    assert default.find(_NS + "topic") is None
    named = {e.get("profile_name"): e for e in root.iter(_NS + "data_reader")
             if e.get("is_default_profile") != "true"}
    assert sorted(named) == sorted(dds.LIMITED_TOPICS)
    for el in named.values():
        rl = el.find(f"{_NS}topic/{_NS}resourceLimitsQos")
        val = {e.tag[len(_NS):]: int(e.text) for e in rl}
        assert val == {"max_samples": dds.READER_MAX_SAMPLES, "max_instances": 1,
                       "max_samples_per_instance": dds.READER_MAX_SAMPLES,
                       "allocated_samples": dds.READER_MAX_SAMPLES, "extra_samples": 1}
        assert el.findtext(_NS + "historyMemoryPolicy") == "DYNAMIC"
        assert el.findtext(f"{_NS}qos/{_NS}data_sharing/{_NS}kind") == "OFF"
    assert root.findtext(f"{_NS}library_settings/{_NS}intraprocess_delivery") == "OFF"


def _shared_part(path) -> list[bytes]:
    """The profile's elements other than the reader sample limit's (the named data_reader
    profiles and library_settings), whitespace dropped: what both package profiles must share."""
    root = ET.parse(path).getroot()
    for el in root.iter():
        el.text = (el.text or "").strip() or None
        el.tail = None
    return [ET.tostring(el) for el in root             # root: <profiles>
            if el.tag != _NS + "library_settings"
            and not (el.tag == _NS + "data_reader" and el.get("is_default_profile") != "true")]


def test_the_two_profiles_differ_only_in_the_reader_limit():
    """fastdds_profile_bounded.xml is fastdds_profile.xml plus the limit: a change to one's
    participant, writer or default reader settings must be made in the other too."""
    assert _shared_part(dds.BOUNDED_PROFILE_PATH) == _shared_part(dds.PROFILE_PATH)


@pytest.mark.parametrize("var,value", [("RMW_FASTRTPS_USE_QOS_FROM_XML", "0"),
                                       ("RMW_FASTRTPS_PUBLICATION_MODE", "ASYNCHRONOUS")])
def test_user_set_rmw_variables_win(env, var, value):
    env.setenv(var, value)
    assert dds.configure_dds() is None
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(dds.BOUNDED_PROFILE_PATH)
    assert os.environ[var] == value
    if var != "RMW_FASTRTPS_USE_QOS_FROM_XML":
        assert "RMW_FASTRTPS_USE_QOS_FROM_XML" not in os.environ


@pytest.mark.parametrize("choice", ["", "unbounded"])
def test_fast_dds_parses_the_profile_in_xml_mode(tmp_path, choice):
    """A node process with the package's settings (the default bounded profile, and the
    unbounded one): Fast DDS reports no XML error (one bad element drops the whole file, heartbeat and
    lease included) and a message goes through a reader and a service made with it."""
    code = textwrap.dedent("""
        import os, time
        from mce_irl_ros.ros import dds
        assert dds.configure_dds() is None
        assert os.environ["RMW_FASTRTPS_USE_QOS_FROM_XML"] == "1"
        want = dds.PROFILE_PATH if os.environ.get("MCE_IRL_ROS_FASTDDS_PROFILE") \
            else dds.BOUNDED_PROFILE_PATH
        assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(want)
        import rclpy
        from std_msgs.msg import String
        from std_srvs.srv import Trigger
        rclpy.init()
        n = rclpy.create_node("dds_xml_probe")
        got = []
        n.create_subscription(String, "probe", lambda m: got.append(m), 10)
        n.create_service(Trigger, "probe_srv", lambda rq, rs: rs)
        cli = n.create_client(Trigger, "probe_srv")
        pub = n.create_publisher(String, "probe", 10)
        t = time.monotonic()
        while not got and time.monotonic() - t < 20:
            pub.publish(String(data="x" * 100000))
            rclpy.spin_once(n, timeout_sec=0.05)
        assert cli.wait_for_service(timeout_sec=20)
        print("received", len(got))
        # a burst of 8 x the sample limit on a limited topic, published before the reader takes
        # any: the refused ones are sent again by the reliable writer, none is lost
        from mce_irl_interfaces.msg import Transition
        burst = []
        topic = dds.LIMITED_TOPICS[0]
        n.create_subscription(Transition, topic, lambda m: burst.append(m.step), 1000)
        bpub = n.create_publisher(Transition, topic, 1000)
        while bpub.get_subscription_count() < 1 and time.monotonic() - t < 40:
            rclpy.spin_once(n, timeout_sec=0.05)
        total = 8 * dds.READER_MAX_SAMPLES
        for k in range(total):
            bpub.publish(Transition(step=k, episode_id=987654321))
        t = time.monotonic()
        while len(burst) < total and time.monotonic() - t < 20:
            rclpy.spin_once(n, timeout_sec=0.05)
        print("burst", burst == list(range(total)), len(burst))
    """)
    envv = {k: v for k, v in os.environ.items() if k not in _VARS}
    envv.setdefault("ROS_LOG_DIR", str(tmp_path / "log"))
    envv["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if choice:
        envv["MCE_IRL_ROS_FASTDDS_PROFILE"] = choice
    p = subprocess.run([sys.executable, "-c", code], env=envv, capture_output=True, text=True,
                       timeout=90)
    out = p.stdout + p.stderr
    assert p.returncode == 0, out
    assert "XMLPARSER" not in out and "received" in out, out
    assert "burst True" in out, out


def test_symlink_at_old_temp_path_is_never_followed(env, tmp_path):
    # (a) an attacker's symlink at the old name pointing at a file of the victim
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    os.symlink(victim, _old_path(tmp_path))
    assert dds.configure_dds() is None
    assert victim.read_text() == "precious"
    assert os.path.islink(_old_path(tmp_path))           # not replaced either
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(dds.BOUNDED_PROFILE_PATH)


def test_foreign_file_at_old_temp_path_is_not_used(env, tmp_path):
    # (b) a file someone else planted, with the expected content or not: never what Fast DDS
    # is pointed at (CI runs as root, so "another user" is simulated by an unrelated file)
    planted = _old_path(tmp_path)
    with open(planted, "w", encoding="utf-8") as fh:
        fh.write(dds.PROFILE_PATH.read_text(encoding="utf-8"))
    if os.getuid() == 0:
        os.chown(planted, 65534, 65534)
    before = os.stat(planted)
    assert dds.configure_dds() is None
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(dds.BOUNDED_PROFILE_PATH)
    after = os.stat(planted)
    assert (after.st_ino, after.st_mtime_ns) == (before.st_ino, before.st_mtime_ns)


def test_fifo_at_old_temp_path_does_not_hang(env, tmp_path):
    # (c) open() of a FIFO blocks until a writer comes: it used to hang every node
    os.mkfifo(_old_path(tmp_path))
    assert _configure_in_thread() is None
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(dds.BOUNDED_PROFILE_PATH)


@pytest.mark.parametrize("kind", ["missing", "fifo", "directory", "not_xml"])
def test_unusable_profile_gives_the_reason(env, tmp_path, kind):
    # (d) a profile that cannot be used is reported (it used to be silent)
    bad = tmp_path / "profile.xml"
    if kind == "fifo":
        os.mkfifo(bad)
    elif kind == "directory":
        bad.mkdir()
    elif kind == "not_xml":
        bad.write_text("hello")
    env.setattr(dds, "BOUNDED_PROFILE_PATH", bad)
    out: dict = {}
    th = threading.Thread(target=lambda: out.setdefault("r", dds.configure_dds()), daemon=True)
    th.start()
    th.join(5.0)
    assert not th.is_alive()
    why = out["r"]
    assert why and str(bad) in why and "Fast DDS defaults" in why
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in os.environ


def test_missing_profile_is_in_the_node_log(tmp_path):
    """runtime.run logs configure_dds' reason through the node's logger."""
    code = textwrap.dedent(f"""
        from pathlib import Path
        from mce_irl_ros.ros import dds
        dds.BOUNDED_PROFILE_PATH = Path({str(tmp_path / 'gone.xml')!r})
        import mce_irl_ros.ros.runtime as rt
        rt.configure_dds = dds.configure_dds
        class N(rt.NodeBase):
            def __init__(self, ctx):
                super().__init__("dds_probe", context=ctx)
                self.request_exit(0, "probe done")
        raise SystemExit(rt.run(lambda ctx, argv: N(ctx), ["dds_probe"], prog="dds_probe"))
    """)
    envv = {k: v for k, v in os.environ.items() if k not in _VARS}
    envv.setdefault("ROS_LOG_DIR", str(tmp_path / "log"))
    envv["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    p = subprocess.run([sys.executable, "-c", code], env=envv, capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    log = p.stdout + p.stderr
    assert "Fast DDS profile not used" in log and "gone.xml" in log and "dds_probe" in log


@pytest.mark.parametrize("var,value", [("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp"),
                                       ("MCE_IRL_ROS_FASTDDS_PROFILE", "0"),
                                       ("FASTDDS_DEFAULT_PROFILES_FILE", "/x.xml")])
def test_profile_left_alone(env, tmp_path, var, value):
    env.setenv(var, value)
    assert dds.configure_dds() is None and not list(tmp_path.iterdir())
    assert os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") is None
    assert os.environ.get("RMW_FASTRTPS_USE_QOS_FROM_XML") is None   # a user's profile: not XML mode


# ------------------------------------------------------------------ namespaced data topics
def test_bounded_profile_xml_names_the_namespaced_topics():
    """bounded_profile_xml: the package's bounded profile plus the same reader limit on the
    given absolute names (a namespace's data topics), everything else unchanged."""
    ns = dds.namespaced_topics("/robot1")
    assert ns == tuple("/robot1" + t for t in dds.LIMITED_TOPICS)
    assert dds.namespaced_topics("/") == dds.LIMITED_TOPICS
    text = dds.bounded_profile_xml([*ns, "/remapped/transition", ns[0]])   # a repeat: once
    root = ET.fromstring(text)
    named = [e.get("profile_name") for e in root.iter(_NS + "data_reader")
             if e.get("is_default_profile") != "true"]
    assert named == [*dds.LIMITED_TOPICS, *ns, "/remapped/transition"]
    for el in root.iter():           # whitespace dropped, as in _shared_part
        el.text = (el.text or "").strip() or None
        el.tail = None
    blocks = {ET.tostring(e).replace(e.get("profile_name").encode(), b"T")
              for e in root.iter(_NS + "data_reader") if e.get("is_default_profile") != "true"}
    assert len(blocks) == 1          # every named reader has the /transition reader's settings
    shared = [ET.tostring(el) for el in root if el.tag != _NS + "library_settings"
              and not (el.tag == _NS + "data_reader" and el.get("is_default_profile") != "true")]
    assert shared == _shared_part(dds.PROFILE_PATH)
    assert text.startswith(dds.BOUNDED_PROFILE_PATH.read_text(encoding="utf-8")[:200])
    assert dds.bounded_profile_xml([]) == dds.BOUNDED_PROFILE_PATH.read_text(encoding="utf-8")


@pytest.mark.parametrize("bad", ["robot1/transition", "/a b/transition", "/x\"/><y",
                                 "/trailing/", ""])
def test_bounded_profile_xml_refuses_what_is_not_a_topic_name(bad):
    with pytest.raises(ValueError, match="not an absolute ROS topic name"):
        dds.bounded_profile_xml(["/ok", bad])


def test_unlimited_data_readers_follows_the_profile_in_use(env, tmp_path):
    """The data topics (by their last name, in any namespace) that the bounded profile in use
    does not limit; nothing when no bounded profile of ours is in use."""
    topics = ["/transition", "/robot1/transition", "/robot1/evaluation/true_reward",
              "/robot1/joint_states", "/robot1/recorder/resend"]
    assert dds.configure_dds() is None
    assert dds.unlimited_data_readers(topics) == ["/robot1/evaluation/true_reward",
                                                  "/robot1/transition"]
    mine = tmp_path / "mine.xml"
    mine.write_text(dds.bounded_profile_xml(dds.namespaced_topics("/robot1")), encoding="utf-8")
    for k in _VARS:
        env.delenv(k, raising=False)
    env.setenv("MCE_IRL_ROS_FASTDDS_PROFILE", str(mine))
    assert dds.configure_dds() is None
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(mine)
    assert os.environ["RMW_FASTRTPS_USE_QOS_FROM_XML"] == "1"
    assert dds.unlimited_data_readers(topics) == []
    assert dds.limited_readers(str(mine)) >= set(dds.namespaced_topics("/robot1"))
    for choice in ("unbounded", "0"):   # no limit asked for: nothing to say
        for k in _VARS:
            env.delenv(k, raising=False)
        env.setenv("MCE_IRL_ROS_FASTDDS_PROFILE", choice)
        dds.configure_dds()
        assert dds.unlimited_data_readers(topics) == []


def test_profile_path_in_the_variable_is_checked(env, tmp_path):
    env.setenv("MCE_IRL_ROS_FASTDDS_PROFILE", str(tmp_path / "typo.xml"))
    why = dds.configure_dds()
    assert why and "typo.xml" in why and "Fast DDS defaults" in why
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in os.environ


_LIMIT_PROBE = textwrap.dedent("""
    import sys, time
    from mce_irl_ros.ros import dds
    assert dds.configure_dds() is None
    import rclpy
    from rclpy.duration import Duration
    from mce_irl_interfaces.msg import Transition
    from mce_irl_ros.ros.runtime import NodeBase
    rclpy.init()
    n = NodeBase("limit_probe", namespace=sys.argv[1])
    got = []
    n.create_subscription(Transition, "transition", lambda m: got.append(m.step), 1000)
    n.say_unlimited_readers()
    pub = n.create_publisher(Transition, "transition", 1000)
    t = time.monotonic()
    while pub.get_subscription_count() < 1 and time.monotonic() - t < 30:
        time.sleep(0.02)
    total = 8 * dds.READER_MAX_SAMPLES
    for k in range(total):
        pub.publish(Transition(step=k, episode_id=1))
    # nothing taken yet: a limited reader holds READER_MAX_SAMPLES and refuses the rest, so the
    # writer cannot have every sample acknowledged; an unlimited one stores all at once
    print("topic", pub.topic_name, "all_acked_untaken", pub.wait_for_all_acked(Duration(seconds=2)))
    t = time.monotonic()
    while len(got) < total and time.monotonic() - t < 30:
        rclpy.spin_once(n, timeout_sec=0.05)
    print("in_order", got == list(range(total)), len(got))
""")


@pytest.mark.parametrize("profile,namespace,limited", [
    ("package", "/", True),          # the contract's topics: limited
    ("package", "/robot1", False),   # the gap: a namespaced node's readers are not (and it says so)
    ("generated", "/robot1", True),  # dds_profile's file for the namespace closes it
])
def test_reader_limit_holds_in_dds(tmp_path, profile, namespace, limited):
    """What the profile does in Fast DDS: a burst of 8 x the limit to a reader that takes
    nothing: with the limit not all can be acknowledged (the rest waits in the writer), without
    it all are; either way every sample arrives, in order, once the node takes them."""
    envv = {k: v for k, v in os.environ.items() if k not in _VARS}
    envv.setdefault("ROS_LOG_DIR", str(tmp_path / "log"))
    envv["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if profile == "generated":
        mine = tmp_path / "robot1_dds.xml"
        mine.write_text(dds.bounded_profile_xml(dds.namespaced_topics(namespace)),
                        encoding="utf-8")
        envv["MCE_IRL_ROS_FASTDDS_PROFILE"] = str(mine)
    p = subprocess.run([sys.executable, "-c", _LIMIT_PROBE, namespace], env=envv,
                       capture_output=True, text=True, timeout=120)
    out = p.stdout + p.stderr
    assert p.returncode == 0, out
    topic = namespace.rstrip("/") + "/transition"
    assert f"topic {topic} all_acked_untaken {not limited}" in out, out
    assert f"in_order True {8 * dds.READER_MAX_SAMPLES}" in out, out
    assert "XMLPARSER" not in out, out
    warned = f"no reader sample limit on {topic}:" in out
    assert warned == (not limited), out
    if warned:
        assert f"dds_profile --namespace {namespace} -o FILE" in out, out


def test_the_recorder_defaults_to_the_unbounded_profile(env):
    """The recorder loses nothing when a writer is killed while it lags: its readers take
    everything (dds.UNBOUNDED_BY_DEFAULT); every other node is bounded; the variable decides
    for all. A package profile inherited from a parent's configure_dds is decided again."""
    assert dds.configure_dds(node="recorder") is None
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(dds.PROFILE_PATH)
    assert os.environ["RMW_FASTRTPS_USE_QOS_FROM_XML"] == "1"
    assert dds.unlimited_data_readers(["/robot1/transition"]) == []   # unbounded: nothing to say
    assert dds.configure_dds(node="learner") is None     # inherited from the "parent" above
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(dds.BOUNDED_PROFILE_PATH)
    assert dds.configure_dds(node="recorder") is None
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(dds.PROFILE_PATH)
    env.setenv("MCE_IRL_ROS_FASTDDS_PROFILE", "bounded")
    assert dds.configure_dds(node="recorder") is None
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(dds.BOUNDED_PROFILE_PATH)
    env.setenv("MCE_IRL_ROS_FASTDDS_PROFILE", "unbounded")
    assert dds.configure_dds(node="simulator") is None
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(dds.PROFILE_PATH)
    env.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", "/elsewhere/mine.xml")   # the user's: kept
    assert dds.configure_dds(node="recorder") is None
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/elsewhere/mine.xml"
