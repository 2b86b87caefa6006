"""Bag replay: every message, in order, with the recorded spacing / rate; filters, maps, the CLI."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from nav_msgs.msg import OccupancyGrid
from rclpy.qos import DurabilityPolicy, QoSProfile
from ros_support import spin_until
from std_msgs.msg import String

from difftraj_ros.ros.mcap_reader import LoggedMessage, TruncatedLogError
from difftraj_ros.ros.mcap_writer import McapLog
from difftraj_ros.ros.replay import BagReplayer, build_parser, replay_qos

REPO = Path(__file__).resolve().parents[2]
TENTH = 100_000_000   # ns
# (topic, text, log time): the map first, then strings 0.1 s apart alternating between two topics
STRINGS = [("/a", "a0", 1 * TENTH), ("/b", "b0", 2 * TENTH), ("/a", "a1", 3 * TENTH),
           ("/b", "b1", 4 * TENTH), ("/a", "a2", 5 * TENTH)]
MAP_TIME = 50_000_000
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture
def bag(tmp_path):
    """A bag of a 2×2 map (transient local) at 0.05 s and STRINGS; log times offset by 1000 s."""
    path = tmp_path / "bag.mcap"
    grid = OccupancyGrid()
    grid.info.width = grid.info.height = 2
    grid.data = [0, 100, -1, 50]
    with McapLog(path) as log:
        log.write("/map", grid, log_time_ns=1000 * 10 * TENTH + MAP_TIME, transient_local=True)
        for topic, text, stamp in STRINGS:
            log.write(topic, String(data=text), log_time_ns=1000 * 10 * TENTH + stamp)
    return path


class Recorder:
    """A node subscribed to /a, /b (volatile) and /map (transient local), noting what arrives and when."""

    def __init__(self, executor, name="recorder"):
        self.node = rclpy.create_node(name, context=executor.context)
        self.received = []   # (topic, payload, monotonic s)
        for topic in ("/a", "/b"):
            self.node.create_subscription(String, topic, self._note(topic, lambda m: m.data), 10)
        self.node.create_subscription(OccupancyGrid, "/map", self._note("/map", lambda m: list(m.data)), LATCHED)
        executor.add_node(self.node)

    def _note(self, topic, payload):
        return lambda msg: self.received.append((topic, payload(msg), time.monotonic()))

    def items(self):
        return [(topic, payload) for topic, payload, _ in self.received]


def replay_node(executor):
    node = rclpy.create_node("replay_under_test", context=executor.context)
    executor.add_node(node)
    return node


ALL_ITEMS = [("/map", [0, 100, -1, 50])] + [(topic, text) for topic, text, _ in STRINGS]


def test_replays_everything_in_order_with_the_recorded_spacing(executor, bag):
    recorder = Recorder(executor)
    replayer = BagReplayer(replay_node(executor), bag, rate=2.0)
    assert spin_until(executor, lambda: replayer.finished and len(recorder.received) == 6)
    assert recorder.items() == ALL_ITEMS
    assert replayer.published == 6
    span = recorder.received[-1][2] - recorder.received[0][2]
    expected = (STRINGS[-1][2] - MAP_TIME) * 1e-9 / 2.0
    assert 0.5 * expected < span < 3.0 * expected, f"span {span:.3f} s, expected {expected:.3f} s"
    gaps = [b[2] - a[2] for a, b in zip(recorder.received[1:], recorder.received[2:])]
    assert min(gaps) > 0.2 * 0.05, f"messages 0.05 s apart arrived together: gaps {gaps}"


def test_topic_filter(executor, bag):
    recorder = Recorder(executor)
    replayer = BagReplayer(replay_node(executor), bag, rate=4.0, topics=["/b"])
    assert spin_until(executor, lambda: replayer.finished)
    spin_until(executor, lambda: False, timeout=0.2)   # let anything stray arrive
    assert recorder.items() == [("/b", "b0"), ("/b", "b1")]


def test_late_subscriber_still_gets_the_map(executor, bag):
    replayer = BagReplayer(replay_node(executor), bag, rate=10.0)
    assert spin_until(executor, lambda: replayer.finished)
    late = Recorder(executor, name="late")
    assert spin_until(executor, lambda: late.received)
    spin_until(executor, lambda: False, timeout=0.2)
    assert late.items() == [("/map", [0, 100, -1, 50])]   # volatile topics are not replayed to it


def test_waiting_for_subscribers_returns_once_every_topic_has_one(executor, bag):
    replayer = BagReplayer(replay_node(executor), bag, topics=["/a", "/b"])
    start = time.monotonic()
    assert not replayer.wait_for_subscribers(0.2)            # nobody listens yet
    assert time.monotonic() - start >= 0.2
    Recorder(executor)
    assert replayer.wait_for_subscribers(5.0)
    assert replayer.published == 0                            # waiting does not start playback


def test_loop_starts_again(executor, bag):
    recorder = Recorder(executor)
    replayer = BagReplayer(replay_node(executor), bag, rate=10.0, loop=True)
    assert spin_until(executor, lambda: len(recorder.received) >= 13)
    assert not replayer.finished
    # DDS orders messages per topic, not across topics: at 10x the second loop's map may come after /a
    for topic in ("/map", "/a", "/b"):
        once = [payload for t, payload in ALL_ITEMS if t == topic]
        assert [payload for t, payload in recorder.items() if t == topic][:2 * len(once)] == once + once, topic


def test_maps_are_transient_local_even_if_not_recorded_so():
    def logged(type_name, transient_local):
        return LoggedMessage("/t", type_name, b"", 0, 0, transient_local)

    assert replay_qos(logged("nav_msgs/msg/OccupancyGrid", False)).durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert replay_qos(logged("std_msgs/msg/String", True)).durability == DurabilityPolicy.TRANSIENT_LOCAL
    volatile = replay_qos(logged("std_msgs/msg/String", False))
    assert volatile.durability == DurabilityPolicy.VOLATILE and volatile.depth == 10


def test_bad_arguments_are_refused(executor, bag, tmp_path):
    node = replay_node(executor)
    with pytest.raises(FileNotFoundError, match="missing.mcap"):
        BagReplayer(node, tmp_path / "missing.mcap")
    for rate in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="rate must be"):
            BagReplayer(node, bag, rate=rate)
    with pytest.raises(ValueError, match=re.escape("its topics: ['/a', '/b', '/map']")):
        BagReplayer(node, bag, topics=["/nope"])
    (tmp_path / "cut.mcap").write_bytes(bag.read_bytes()[:-100])
    with pytest.raises(TruncatedLogError):
        BagReplayer(node, tmp_path / "cut.mcap")


# --- the command line ----------------------------------------------------------------------------

def replay_process(*args):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="OFF",
               AMENT_PREFIX_PATH=os.environ.get("AMENT_PREFIX_PATH") or sys.prefix)
    return subprocess.Popen([sys.executable, "-m", "difftraj_ros.ros.replay", *map(str, args)], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_main_plays_a_bag_to_the_end(bag):
    process = replay_process(bag, "--rate", "4", "--topics", "/a", "/map", "--wait-for-subscribers", "0",
                             "--ros-args", "-r", "__node:=renamed")
    out, err = process.communicate(timeout=60)
    assert process.returncode == 0, err
    assert re.fullmatch(r"replay: published 4 messages from \S+bag\.mcap in \d+\.\d\d s\n", out), out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_main_stops_cleanly_on_a_signal(bag, sig):
    process = replay_process(bag, "--loop", "--rate", "5", "--wait-for-subscribers", "0")
    time.sleep(2.0)   # past start-up, so rclpy's signal handlers are installed
    process.send_signal(sig)
    out, err = process.communicate(timeout=30)
    assert process.returncode == 0, err
    assert re.fullmatch(r"replay: published \d+ messages from \S+ in \d+\.\d\d s \(interrupted\)\n", out), out


def test_main_reports_a_missing_bag(tmp_path):
    process = replay_process(tmp_path / "missing.mcap")
    _, err = process.communicate(timeout=60)
    assert process.returncode == 1 and "missing.mcap does not exist" in err


def test_main_reports_a_directory_and_refuses_a_negative_wait(tmp_path, capsys):
    (tmp_path / "planner_1.mcap").write_bytes(b"")
    process = replay_process(tmp_path)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 1 and "is a directory; give one .mcap file (it holds 1: e.g." in err, err
    with pytest.raises(SystemExit):
        build_parser().parse_args(["bag.mcap", "--wait-for-subscribers", "-1"])
    assert "must be a finite number of seconds >= 0, got -1" in capsys.readouterr().err


def test_main_fails_when_no_subscriber_matches(bag):
    process = replay_process(bag, "--wait-for-subscribers", "0.3")
    out, err = process.communicate(timeout=60)
    assert process.returncode == 1 and out == "", out
    assert re.fullmatch(r"replay: error: no subscriber on /a, /b, /map after 0\.3 s; nothing published .*\n", err), err


def test_the_planners_outputs_are_not_replayed_unless_asked(executor, tmp_path):
    path = tmp_path / "planner_log.mcap"
    with McapLog(path) as log:
        for i, topic in enumerate(["/ns/lander/state", "/ns/planner/status", "/ns/planner/trajectory",
                                   "/diagnostics", "/ns/planner_extra"]):
            log.write(topic, String(data=topic), log_time_ns=(i + 1) * TENTH)
    node = replay_node(executor)
    inputs = BagReplayer(node, path)
    assert sorted(p.topic_name for p in inputs.publishers) == ["/ns/lander/state", "/ns/planner_extra"]
    everything = BagReplayer(node, path, outputs=True)
    assert len(everything.publishers) == 5
    with McapLog(tmp_path / "outputs_only.mcap") as log:
        log.write("/planner/status", String(data="x"), log_time_ns=1)
    with pytest.raises(ValueError, match="only planner outputs"):
        BagReplayer(node, tmp_path / "outputs_only.mcap")


def test_clock_follows_the_bag_time(executor, bag):
    from rosgraph_msgs.msg import Clock as ClockMsg

    clocks = []
    listener = rclpy.create_node("clock_listener", context=executor.context)
    listener.create_subscription(ClockMsg, "/clock", lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec),
                                 10)
    executor.add_node(listener)
    recorder = Recorder(executor)
    replayer = BagReplayer(replay_node(executor), bag, rate=2.0, clock=True)
    assert spin_until(executor, lambda: replayer.finished and len(recorder.received) == 6)
    spin_until(executor, lambda: False, timeout=0.1)
    start, end = 1000 * 10 * TENTH + MAP_TIME, 1000 * 10 * TENTH + STRINGS[-1][2]
    assert len(clocks) >= 5 and clocks == sorted(clocks)          # at least every 20 ms of 0.225 s
    assert start <= clocks[0] < start + TENTH and end - TENTH < clocks[-1] <= end + TENTH
