"""Benchmark: the planner's ``planner/plan`` round trip, quiet and under a fast ``lander/state`` stream.

``difftraj bench flood [--rate 1000] [--invalid 0.5] [--plans 5] [--topic T] [--out FILE.json]``

A real planner node (the bundled model, ``config/planner.yaml`` defaults, no replan timer) and a
client node run on one executor in this process. A second process publishes LanderState at
``--rate`` Hz, every message fresh, a share ``--invalid`` of them with a NaN position (a bounded
loop: ``rate × duration`` messages, then it exits). Discovery is limited to this machine
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) on a domain id that ``domain_coordinator`` reserves.

For each phase (quiet, then stream) the client publishes a valid state and calls
``planner/plan`` ``--plans`` times; it reports per phase the round trips (median, max), the
statuses, the sampling times and the deadline overrun (``time_total − deadline_s``, max).
"""

import os
import statistics
import subprocess
import sys
import textwrap
import threading
import time

PUBLISHER = textwrap.dedent("""
    import math, sys, time
    import rclpy
    from rclpy.node import Node
    from difftraj_msgs.msg import LanderState
    from difftraj_ros.ros import conversions
    from difftraj_ros.ros.interfaces import LANDER_STATE
    from difftraj_ros.vehicle.problem import Problem

    rate, invalid, count, topic = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    rclpy.init()
    node = Node("state_stream")
    publisher = node.create_publisher(LanderState, topic, 10)
    while topic == LANDER_STATE and publisher.get_subscription_count() == 0:
        time.sleep(0.01)
    print("MATCHED", flush=True)
    start, bad_every = time.perf_counter(), round(1 / invalid) if invalid > 0 else 0
    for i in range(count):
        msg = conversions.state_to_msg(Problem().x0, node.get_clock().now().to_msg(), "map")
        if bad_every and i % bad_every == 0:
            msg.position.x = math.nan
        publisher.publish(msg)
        delay = start + (i + 1) / rate - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    print(f"SENT {count} in {time.perf_counter() - start:.2f} s", flush=True)
    node.destroy_node()
    rclpy.shutdown()
""")


def _phase(planner, client_node, client, state_pub, plans):
    from std_srvs.srv import Trigger

    from difftraj_ros.ros import conversions
    from difftraj_ros.vehicle.problem import Problem

    rows = []
    for _ in range(plans):
        state_pub.publish(conversions.state_to_msg(Problem().x0, client_node.get_clock().now().to_msg(), "map"))
        time.sleep(0.05)
        start = time.perf_counter()
        future = client.call_async(Trigger.Request())
        while not future.done():
            time.sleep(0.002)
        round_trip = time.perf_counter() - start
        plan = planner.last_plan
        rows.append({"round_trip_s": round_trip, "status": plan.status.name, "accepted": plan.status.accepted,
                     "time_sampling_s": plan.time_sampling})
    return rows


def _summary(rows, deadline_s):
    trips = [r["round_trip_s"] for r in rows]
    return {"round_trip_median_s": statistics.median(trips), "round_trip_max_s": max(trips),
            "accepted": sum(r["accepted"] for r in rows), "plans": len(rows),
            "statuses": sorted({r["status"] for r in rows}),
            "sampling_median_s": statistics.median(r["time_sampling_s"] for r in rows),
            "deadline_overrun_max_s": max(r["round_trip_s"] - deadline_s for r in rows)}


def run(rate=1000.0, invalid=0.5, plans=5, mcap_dir="", topic=None):
    """Both phases; returns ``{"quiet": summary, "stream": summary, ...}`` (module docstring)."""
    import domain_coordinator

    with domain_coordinator.domain_id() as domain:
        os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
        return _run(domain, rate, invalid, plans, mcap_dir, topic)


def _run(domain, rate, invalid, plans, mcap_dir, topic):
    import rclpy
    from difftraj_msgs.msg import LanderState
    from nav_msgs.msg import OccupancyGrid
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    from difftraj_ros.core.risk_map import RiskMap
    from difftraj_ros.ros import conversions
    from difftraj_ros.ros.interfaces import LANDER_STATE, MAP_QOS, PLAN_SERVICE, RISK_MAP
    from difftraj_ros.ros.planner_node import PlannerNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    planner = PlannerNode(context=context, parameter_overrides=[Parameter("replan_rate_hz", value=0.0),
                                                                 Parameter("mcap_dir", value=mcap_dir)])
    deadline_s = planner.get_parameter("deadline_s").value
    client_node = Node("flood_client", context=context)
    state_pub = client_node.create_publisher(LanderState, LANDER_STATE, 10)
    map_pub = client_node.create_publisher(OccupancyGrid, RISK_MAP, MAP_QOS)
    client = client_node.create_client(Trigger, PLAN_SERVICE)
    executor = MultiThreadedExecutor(num_threads=3, context=context)
    executor.add_node(planner)
    executor.add_node(client_node)
    spinning = threading.Thread(target=executor.spin, daemon=True)
    spinning.start()
    stream = None
    try:
        map_pub.publish(conversions.risk_map_to_msg(RiskMap([[0.0] * 80] * 80, (-4.0, -4.0), 0.1),
                                                    client_node.get_clock().now().to_msg(), "map"))
        assert client.wait_for_service(timeout_sec=10.0)
        _phase(planner, client_node, client, state_pub, 1)   # warm
        quiet = _phase(planner, client_node, client, state_pub, plans)
        duration_s = 2.0 + plans * 3.0 * max(r["round_trip_s"] for r in quiet)
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
        arguments = [str(rate), str(invalid), str(int(rate * duration_s)), topic or LANDER_STATE]
        stream = subprocess.Popen([sys.executable, "-c", PUBLISHER, *arguments], env=env, stdout=subprocess.PIPE,
                                  text=True)
        assert stream.stdout.readline().strip() == "MATCHED"
        time.sleep(1.0)   # the stream at full rate
        streamed = _phase(planner, client_node, client, state_pub, plans)
        rejected = planner.inputs.rejections.totals().get("lander state", 0)
        still_streaming = stream.poll() is None
    finally:
        if stream is not None:
            stream.kill()
            stream.wait()
        executor.shutdown()
        planner.destroy_node()
        client_node.destroy_node()
        context.try_shutdown()
    return {"rate_hz": rate, "invalid_share": invalid, "deadline_s": deadline_s, "topic": topic or LANDER_STATE,
            "quiet": _summary(quiet, deadline_s), "stream": _summary(streamed, deadline_s),
            "stream_ran_through_the_phase": still_streaming, "stream_rejections_counted": rejected,
            "plans_rows": {"quiet": quiet, "stream": streamed}}
