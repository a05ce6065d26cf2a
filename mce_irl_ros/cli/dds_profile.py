"""``dds_profile``: a Fast DDS profile with the reader sample limit for namespaced nodes.

The package's default profile (``mce_irl_ros/ros/fastdds_profile_bounded.xml``) limits the
readers of the data topics to a few samples held at once, so that a flood of large messages
waits in the flooding writer and not in a node's memory (docs/reliability.md, "Bounded memory
under floods"). rmw_fastrtps finds a reader's profile by its exact topic name, so a node
started in a namespace (``-r __ns:=/robot1``, launch ``namespace=``) reads
``/robot1/transition``, which the package file does not name. This writes the package profile
with those names added:

    dds_profile --namespace /robot1 --namespace /robot2 -o ~/mce_dds.xml
    MCE_IRL_ROS_FASTDDS_PROFILE=~/mce_dds.xml ros2 launch ...

``--topic NAME`` adds a remapped data topic (an absolute name). Without ``-o`` the profile is
printed. Every node started with ``MCE_IRL_ROS_FASTDDS_PROFILE=FILE`` uses it as it uses the
package's (XML mode on); a node whose data reader has no limit says so in its log.

``python -m mce_irl_ros.cli.dds_profile ...`` runs it too. Exit status: 0 written, 2 a name
that is not an absolute ROS name, or a file that cannot be written.
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from mce_irl_ros.io.files import atomic_write_text
from mce_irl_ros.ros.dds import (
    LIMITED_TOPICS,
    bounded_profile_xml,
    check_topic_name,
    namespaced_topics,
)

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="dds_profile", description=__doc__.split("\n\n")[1])
    ap.add_argument("--namespace", action="append", default=[], metavar="NS",
                    help="a namespace the nodes run in, e.g. /robot1 (repeatable): its "
                         f"{', '.join(t.lstrip('/') for t in LIMITED_TOPICS)} readers are "
                         "limited")
    ap.add_argument("--topic", action="append", default=[], metavar="NAME",
                    help="an absolute topic name to limit too, e.g. a remapped data topic "
                         "(repeatable)")
    ap.add_argument("-o", "--output", default="", help="file to write (default: stdout)")
    a = ap.parse_args(argv)
    if not a.namespace and not a.topic:
        ap.error("give at least one --namespace or --topic")
    topics: list[str] = []
    for ns in a.namespace:
        if not ns.startswith("/"):
            print(f"dds_profile: error: --namespace {ns!r}: not absolute (start it with '/')",
                  file=sys.stderr)
            return 2
        names = namespaced_topics(ns)
        try:
            for t in names:
                check_topic_name(t)
        except ValueError as exc:
            print(f"dds_profile: error: --namespace {ns!r}: {exc}", file=sys.stderr)
            return 2
        topics.extend(names)
    topics.extend(a.topic)
    try:
        text = bounded_profile_xml(topics)
    except ValueError as exc:
        print(f"dds_profile: error: {exc}", file=sys.stderr)
        return 2
    if not a.output:
        sys.stdout.write(text)
        return 0
    try:
        path = atomic_write_text(a.output, text)
    except OSError as exc:
        print(f"dds_profile: error: cannot write {a.output}: {exc.strerror or exc}",
              file=sys.stderr)
        return 2
    added = sorted(set(topics) - set(LIMITED_TOPICS))
    print(f"dds_profile: wrote {path}: reader sample limit on {len(LIMITED_TOPICS)} + "
          f"{len(added)} topics ({', '.join(added)}); start the nodes with "
          f"MCE_IRL_ROS_FASTDDS_PROFILE={path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
