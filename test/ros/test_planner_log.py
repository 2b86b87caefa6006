"""The planner's MCAP logs open in every reader (rosbags, mcap) whatever the order inputs arrive in,
and split into complete files by size and duration."""

import json
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
from difftraj_msgs.msg import LanderState
from log_readers import read_everywhere
from mcap.reader import make_reader
from nav_msgs.msg import OccupancyGrid
from planner_harness import FAST, Harness
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_support import spin_until
from std_msgs.msg import String

from difftraj_ros.core.layout import CHANNELS, HORIZON
from difftraj_ros.ros import conversions as messages
from difftraj_ros.ros.demo import run_demo
from difftraj_ros.ros.inputs import STATE
from difftraj_ros.ros.interfaces import LANDER_STATE, MAP_QOS, RISK_MAP
from difftraj_ros.ros.mcap_reader import has_footer
from difftraj_ros.ros.plan_log import SUMMARY_RESERVE, PlanLog
from difftraj_ros.ros.planner_node import PlannerNode
from difftraj_ros.vehicle.problem import Problem

SECOND = 1_000_000_000
MIB = 2**20


def closed_log(planner, directory):
    planner.close_log()
    [log] = directory.glob("*.mcap")
    return log


def test_a_map_received_before_the_state_is_logged_in_order(harness, obstacle_map, tmp_path):
    harness.send_map(obstacle_map)
    harness.settle(0.5)
    harness.send_state()
    harness.settle()
    assert harness.planner.plan_now().status.accepted
    harness.send_state()
    harness.settle()
    assert harness.planner.plan_now().status.accepted
    topics = read_everywhere(closed_log(harness.planner, tmp_path))
    assert topics.count("/landing/risk_map") == 1 and topics.count("/lander/state") == 2
    assert topics.index("/landing/risk_map") < topics.index("/lander/state")
    assert topics.count("/planner/trajectory") == 2


def test_a_state_that_arrives_during_a_plan_is_logged_in_order(executor, ros_context, bundled_pipeline, obstacle_map,
                                                               tmp_path):
    # no staleness limit: on a loaded machine the first plan may outlast the state's 1 s
    harness = Harness(executor, ros_context, bundled_pipeline, tmp_path, state_timeout_s=0.0)
    harness.send_map(obstacle_map)
    harness.send_state()
    harness.settle()
    first = threading.Thread(target=harness.planner.plan_now)
    first.start()
    assert spin_until(harness.executor, harness.planner.plan_lock.locked, timeout=10.0)
    during = harness.send_state()
    first.join(timeout=120.0)
    assert not first.is_alive()
    plan = harness.planner.plan_now()
    assert plan.status.accepted, plan.message
    assert harness.planner.inputs.latest(STATE).msg.header.stamp == during.header.stamp
    topics = read_everywhere(closed_log(harness.planner, tmp_path))
    assert topics.count("/lander/state") == 2 and topics.count("/planner/status") == 2


def test_a_namespaced_planners_log_opens_everywhere(executor, ros_context, bundled_pipeline, obstacle_map, tmp_path):
    planner = PlannerNode(pipeline=bundled_pipeline, context=ros_context, namespace="lander1",
                          parameter_overrides=[Parameter(k, value=v) for k, v in
                                               {**FAST, "mcap_dir": str(tmp_path)}.items()])
    feeder = Node("feeder", namespace="lander1", context=ros_context)
    state_pub = feeder.create_publisher(LanderState, LANDER_STATE, 10)
    map_pub = feeder.create_publisher(OccupancyGrid, RISK_MAP, MAP_QOS)
    executor.add_node(planner)
    executor.add_node(feeder)
    now = feeder.get_clock().now().to_msg()
    map_pub.publish(messages.risk_map_to_msg(obstacle_map, now, "map"))
    state_pub.publish(messages.state_to_msg(Problem().x0, now, "map"))
    assert spin_until(executor, lambda: planner.inputs.holds())
    assert planner.plan_now().status.accepted
    topics = read_everywhere(closed_log(planner, tmp_path))
    assert {"/lander1/lander/state", "/lander1/landing/risk_map", "/lander1/planner/trajectory"} <= set(topics)


def test_the_demos_log_opens_everywhere(tmp_path):
    result = run_demo(tmp_path, planner_parameters={"candidates": 8})
    assert result.plan.status.accepted, result.plan.message
    topics = read_everywhere(result.log_path)
    assert {"/lander/state", "/landing/risk_map", "/planner/trajectory", "/planner/status"} <= set(topics)


# --- splitting ------------------------------------------------------------------------------------

def attempt_records(index):
    """One attempt's records as the node writes them (the map latched, the rest volatile)."""
    trajectory = np.zeros((HORIZON, CHANNELS))
    trajectory[:, 13] = 2.0 + np.linspace(0.0, 0.1, HORIZON)[::-1]
    stamp = messages.seconds_to_stamp(float(index))
    return [("/lander/state", messages.state_to_msg(Problem().x0, stamp, "map"), False, None),
            ("/planner/trajectory", messages.trajectory_to_msg(trajectory, 3.0, stamp=stamp, frame_id="map",
                                                               plan_id=index, status=0), False, None),
            ("/planner/status", String(data=f"plan {index}"), False, None)]


def test_an_hour_of_1_hz_replanning_splits_into_complete_files_within_the_size(tmp_path, obstacle_map):
    split_bytes = MIB // 2   # zstd chunks: ~0.65 kB a plan, so a size split every ~800 s
    events = []
    log = PlanLog(tmp_path, lambda *event: events.append(event), split_bytes=split_bytes,
                  split_duration_ns=1200 * SECOND)
    risk_map = messages.risk_map_to_msg(obstacle_map, messages.seconds_to_stamp(0.0), "map")
    for second in range(3600):   # simulated node time
        log.write([("/landing/risk_map", risk_map, True, None)] + attempt_records(second), second * SECOND)
    log.close()
    files = sorted(tmp_path.glob("*.mcap"))
    assert files == log.files and len(files) >= 4 and not events
    plans = 0
    for path in files:
        assert has_footer(path) and path.stat().st_size <= split_bytes
        with open(path, "rb") as stream:   # indexed: a reader seeks to the chunks, no scan
            summary = make_reader(stream).get_summary()
        topics = read_everywhere(path)
        assert len(summary.chunk_indexes) >= 1 and summary.statistics.message_count == len(topics)
        assert topics[0] == "/landing/risk_map" and topics.count("/landing/risk_map") == 1   # each replays alone
        plans += topics.count("/planner/trajectory")
    assert plans == 3600
    assert all(path.stat().st_size >= split_bytes - SUMMARY_RESERVE - 64 * 1024 for path in files[:-1])


def test_a_duration_split_and_the_file_cap(tmp_path):
    log = PlanLog(tmp_path, lambda *event: None, split_duration_ns=60 * SECOND, max_files=3)
    for second in range(0, 600, 5):
        log.write(attempt_records(second), second * SECOND)
    log.close()
    files = sorted(tmp_path.glob("*.mcap"))
    assert files == log.files and len(files) == 3   # 10 minutes in 1-minute files, the newest 3 kept
    for path in files:
        topics = read_everywhere(path)
        assert topics.count("/planner/trajectory") == 12   # 60 s of plans every 5 s


def test_a_clock_jump_back_starts_a_new_file_in_which_the_records_keep_their_times(tmp_path, obstacle_map):
    """issue 34: after /clock jumped back 500 s every record of that phase was logged at one time (a file's
    log times may not decrease)."""
    events = []
    log = PlanLog(tmp_path, lambda kind, message: events.append((kind, message)))
    risk_map = ("/landing/risk_map", messages.risk_map_to_msg(obstacle_map, messages.seconds_to_stamp(0.0), "map"),
                True, None)
    for second in (1000, 1001, 1002):
        log.write([risk_map, *attempt_records(second)], second * SECOND)
    for second in (500, 501, 502):   # the clock jumped back 502 s
        log.write([risk_map, *attempt_records(second)], second * SECOND)
    log.close()
    first, second = log.files
    assert [kind for kind, message in events] == ["ok"] and "jumped back 502 s" in events[0][1], events
    with open(second, "rb") as stream:
        times = [message.log_time for _, _, message in make_reader(stream).iter_messages(log_time_order=False)]
    assert times == sorted(times) and times[0] == 500 * SECOND and times[-1] == 502 * SECOND
    assert read_everywhere(second)[0] == "/landing/risk_map"   # the new file replays alone
    assert read_everywhere(first).count("/planner/status") == 3


# A PlanLog in its own process (RLIMIT_FSIZE is per process): a first file, then every file this process
# writes limited to just over the first one's size (a disk that fills up: its next batch fails, and each
# retry's header fits but its batch does not), then to 10 bytes (not even a header), then no limit.
FULL_DISK = """
import json, random, resource, signal, string, sys
from pathlib import Path
from std_msgs.msg import String
import difftraj_ros.ros.plan_log as plan_log
plan_log.RETRY_S = 0.0
directory, events, seen = Path(sys.argv[1]), [], []
log = plan_log.PlanLog(directory, lambda kind, message: events.append(kind))
log.write([("/planner/status", String(data="first"), False, None)], 1)
first = log.path
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
rng = random.Random(0)
noise = "".join(rng.choice(string.ascii_letters) for _ in range(20000))   # zstd cannot shrink it much
for limit in (first.stat().st_size + 100, 10):
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, hard))
    for time in range(3):
        log.write([("/planner/status", String(data=noise), False, None)], 2 + time)
        seen.append(sorted(p.name for p in directory.iterdir()))
fault = log.fault
resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
log.write([("/planner/status", String(data="resumed"), False, None)], 10)
log.close()
print(json.dumps({"first": first.name, "seen": seen, "fault": fault, "events": events,
                  "files": sorted(p.name for p in directory.iterdir())}))
"""


def test_a_full_disk_leaves_no_empty_files_and_the_fault_says_since_when(tmp_path):
    """issue 34: each 5-s retry on a full disk left a 0-byte planner_*.mcap that readers reject."""
    repo = Path(__file__).resolve().parents[2]
    done = subprocess.run([sys.executable, "-c", FULL_DISK, str(tmp_path)], cwd=repo, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout)
    assert all(files == [out["first"]] for files in out["seen"]), out["seen"]   # the given-up first file only
    assert "logging down since" in out["fault"] and "UTC" in out["fault"]
    assert out["events"][0] == "error" and out["events"][-1] == "ok" and out["events"].count("ok") == 1
    [resumed] = [name for name in out["files"] if name != out["first"]]
    assert read_everywhere(tmp_path / resumed) == ["/planner/status"]
