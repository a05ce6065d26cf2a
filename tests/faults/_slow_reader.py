"""A deliberately slow ``transition`` subscriber for test_shutdown_drain (run as
``python -m tests.faults._slow_reader DELAY_S``): the package's DDS profile as selected by the
environment (``MCE_IRL_ROS_FASTDDS_PROFILE``), a raw KEEP_LAST 1000 RELIABLE subscription that
sleeps ``DELAY_S`` per message. Prints ``READY`` once subscribed, ``COUNT <n>`` whenever the
count of messages taken changed and, on SIGINT / SIGTERM, ``RECEIVED <n>``."""
from __future__ import annotations

import signal
import sys
import time


def main() -> int:
    delay = float(sys.argv[1])
    from mce_irl_ros.ros.dds import configure_dds

    problem = configure_dds()
    if problem:
        print(problem, flush=True)
        return 1
    import rclpy
    from mce_irl_interfaces.msg import Transition
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("slow_reader")
    got = [0]

    def take(_raw: bytes) -> None:
        got[0] += 1
        time.sleep(delay)

    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                     reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(Transition, "transition", take, qos, raw=True)
    print("READY", flush=True)
    shown = 0
    while not stop:
        rclpy.spin_once(node, timeout_sec=0.05)
        if got[0] != shown:
            shown = got[0]
            print(f"COUNT {shown}", flush=True)
    print(f"RECEIVED {got[0]}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
