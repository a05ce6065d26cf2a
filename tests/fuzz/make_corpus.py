"""(Re)build the committed seed corpus of tests/fuzz/corpus/ from real bags: a small bag
written by io.bag.BagWriter (the recorder's writer) with every data topic, and the legacy
point-mass bag of tests/data; the params seeds are the repository's config/*.yaml files.

    .venv/bin/python -m tests.fuzz.make_corpus
"""
from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

from mce_irl_ros.io import bag
from mce_irl_ros.io.bag import serializer_for
from mce_irl_ros.ros import conversions as conv
from mce_irl_ros.ros.qos import qos_for_topic
from tests.fuzz.targets import _TYPES, CORPUS, SEED_BAG, _classes

ROOT = Path(__file__).resolve().parents[2]
LEGACY = ROOT / "tests" / "data" / "legacy" / "point_mass_bag"


def _seed_messages():
    from sensor_msgs.msg import JointState

    out = []
    for k in range(3):
        out.append(("/transition", conv.transition_msg(0, k, [0.1 * k, 0.0, 0.2, -0.1], k % 5,
                                                       [0.1, 0.0, 0.2, -0.1], reward=-1.0,
                                                       stamp_ns=10 ** 9 + k)))
        out.append(("/action", conv.action_msg(k % 5, 0, k, stamp_ns=10 ** 9 + k)))
        js = JointState()
        js.name, js.position, js.velocity = ["x", "y"], [0.1, 0.2], [0.0, -0.3]
        conv.ns_to_time(10 ** 9 + k, js.header.stamp)
        out.append(("/joint_states", js))
    out.append(("/episode_event", conv.episode_event_msg(conv.EVENT_END, 0, 3,
                                                         stamp_ns=10 ** 9 + 9)))
    return out


def _write(d: Path, data: bytes) -> None:
    d.mkdir(parents=True, exist_ok=True)
    (d / hashlib.sha1(data).hexdigest()[:16]).write_bytes(data)


def compact_metadata(text: str) -> bytes:
    """A real bag's metadata.yaml with the same fields, shorter (for the metadata target's
    speed: PyYAML parses ~4 us per byte, the 3 KB originals take ~20 ms): the first topic keeps
    its full QoS list, the second has it as a YAML string (older rosbag2 writers), the others
    none; no type hashes or serialization_format."""
    import yaml

    doc = yaml.safe_load(text)
    for i, t in enumerate(doc["rosbag2_bagfile_information"]["topics_with_message_count"]):
        tm = t["topic_metadata"]
        tm.pop("type_description_hash", None)
        tm.pop("serialization_format", None)
        qos = tm.pop("offered_qos_profiles", None) or [{}]
        if i == 0:
            tm["offered_qos_profiles"] = qos
        elif i == 1:
            short = [{k: v for k, v in qos[0].items() if k in ("history", "depth")}]
            tm["offered_qos_profiles"] = yaml.safe_dump(short, default_flow_style=True).strip()
    return yaml.safe_dump(doc, sort_keys=False).encode()


def _write_bag(path: Path, **kw) -> None:
    msgs = _seed_messages()
    added: set[str] = set()
    with bag.BagWriter(path, custom_data={"mce_irl_ros.task": "point_mass"}, **kw) as w:
        for i, (topic, m) in enumerate(msgs):
            if topic not in added:
                added.add(topic)
                w.add_topic(topic, f"{type(m).__module__.split('.')[0]}/msg/{type(m).__name__}",
                            qos_for_topic(topic))
            w.write(topic, serializer_for(type(m))(m), 10 ** 9 + i)


def variant_seeds() -> list[bytes]:
    """The seed bag's messages written again with zstd and lz4 chunks and with 512-byte chunks
    (many chunks): the .mcap files, for the decompression and multi-chunk paths."""
    import tempfile

    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, kw in enumerate([{"compression": "zstd"}, {"compression": "lz4"},
                                {"chunk_size": 512}]):
            _write_bag(Path(tmp) / f"b{i}", **kw)
            out += [f.read_bytes() for f in sorted((Path(tmp) / f"b{i}").glob("*.mcap"))]
    return out


def compact_params(text: str) -> bytes:
    """A config file without its comments (re-dumped): a fifth of the size, same values."""
    import yaml

    return yaml.safe_dump(yaml.safe_load(text), sort_keys=False).encode()


def main() -> None:
    if CORPUS.exists():
        shutil.rmtree(CORPUS)
    _write_bag(SEED_BAG)
    for data in variant_seeds():
        _write(CORPUS / "bag_reader", data)
    classes = _classes()
    for src in (SEED_BAG, LEGACY):
        for f in sorted(src.glob("*.mcap")):
            _write(CORPUS / "bag_reader", f.read_bytes())
        _write(CORPUS / "metadata", (src / "metadata.yaml").read_bytes())
        _write(CORPUS / "metadata", compact_metadata((src / "metadata.yaml").read_text()))
        with bag.BagReader(src) as r:
            for raw in r.raw_messages():
                name = raw.msgtype.rsplit("/", 1)[-1]
                if name in classes:
                    _write(CORPUS / "conversion", bytes([_TYPES.index(name), 1]) + raw.data)
    for f in sorted((ROOT / "config").glob("*.yaml")):
        _write(CORPUS / "params", f.read_bytes())
        _write(CORPUS / "params", compact_params(f.read_text()))
    for t in _TYPES:   # a structured (field-values) seed per message type
        _write(CORPUS / "conversion", bytes([_TYPES.index(t), 0]) + bytes(range(64)))


if __name__ == "__main__":
    main()
