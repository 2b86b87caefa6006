"""MCAP logs (ros/mcap_writer, mcap_reader, mcap_recovery): round trips checked by rclpy and by independent
readers, unknown types named, recovery of cut-off files; the schema text is test_mcap_schema.py's."""

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from builtin_interfaces.msg import Time
from difftraj_msgs.msg import Trajectory
from geometry_msgs.msg import Point, Quaternion, Vector3
from log_readers import rosbags_messages
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import OccupancyGrid
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability
from std_msgs.msg import String

from difftraj_ros.ros.mcap_reader import LoggedMessage, TruncatedLogError, decode, read_messages
from difftraj_ros.ros.mcap_recovery import recover, recover_in_place
from difftraj_ros.ros.mcap_schema import message_definition
from difftraj_ros.ros.mcap_writer import McapLog

REPO = Path(__file__).resolve().parents[2]
SECOND = 1_000_000_000


def make_trajectory(plan_id, nodes=6):
    """A Trajectory with every array filled with values that depend on ``plan_id``."""
    msg = Trajectory(plan_id=plan_id, t_f=4.5, fuel=0.25, status=Trajectory.STATUS_OK_COLD_START,
                     status_message=f"plan {plan_id}", landing_risk=0.125)
    msg.header.frame_id = "map"
    msg.header.stamp = Time(sec=plan_id, nanosec=7)
    msg.input_stamp = Time(sec=3, nanosec=99)
    msg.time_from_start = [0.5 * k for k in range(nodes)]
    msg.positions = [Point(x=float(k), y=-float(k), z=float(plan_id)) for k in range(nodes)]
    msg.velocities = [Vector3(x=0.1 * k) for k in range(nodes)]
    msg.orientations = [Quaternion(x=0.0, y=0.0, z=0.6, w=0.8) for _ in range(nodes)]
    msg.angular_velocities = [Vector3(z=-0.2 * k) for k in range(nodes)]
    msg.masses = [2.0 - 0.01 * k for k in range(nodes)]
    msg.thrusts = [Vector3(z=1.5 + k) for k in range(nodes)]
    msg.landing_site = Point(x=0.5, y=-0.25, z=0.0)
    return msg


def make_grid():
    msg = OccupancyGrid()
    msg.header.frame_id = "map"
    msg.info.resolution = 0.5
    msg.info.width, msg.info.height = 3, 2
    msg.info.origin.position.x = -1.0
    msg.data = [0, 10, 100, -1, 50, 0]
    return msg


def write_sample_log(path, chunked=False):
    """A log of a map (transient local), three strings and two trajectories; returns what was written
    as ``[(topic, msg, log_time_ns)]`` in log-time order."""
    written = [("/map", make_grid(), 1 * SECOND),
               ("/chatter", String(data="a"), 2 * SECOND),
               ("/planner/trajectory", make_trajectory(1), 3 * SECOND),
               ("/chatter", String(data="b"), 4 * SECOND),
               ("/planner/trajectory", make_trajectory(2), 5 * SECOND),
               ("/chatter", String(data="c"), 6 * SECOND)]
    with McapLog(path, chunked=chunked) as log:
        for topic, msg, stamp in written:
            log.write(topic, msg, log_time_ns=stamp, transient_local=topic == "/map")
    return written


def test_unknown_types_are_named(tmp_path):
    with pytest.raises(ValueError, match="nope_msgs/msg/Missing"):
        message_definition("nope_msgs/msg/Missing")
    with McapLog(tmp_path / "log.mcap") as log, pytest.raises(ValueError, match="nope_msgs/msg/Missing"):
        log.write_serialized("/x", "nope_msgs/msg/Missing", b"\0\1\0\0", 0)
    with pytest.raises(ValueError, match="no Python class nope_msgs.msg.Missing"):
        decode(LoggedMessage("/x", "nope_msgs/msg/Missing", b"", 0, 0, False))
    with pytest.raises(ValueError, match="std_msgs/msg/NoSuchType"):
        message_definition("std_msgs/msg/NoSuchType")
    with pytest.raises(ValueError, match="expected 'package/msg/Type'"):
        message_definition("String")


# --- writing and reading -------------------------------------------------------------------------

@pytest.mark.parametrize("chunked", [False, True], ids=["unchunked", "chunked"])
def test_round_trip_with_rclpy(tmp_path, chunked):
    written = write_sample_log(tmp_path / "log.mcap", chunked)
    logged = list(read_messages(tmp_path / "log.mcap"))
    assert [(m.topic, m.log_time_ns, m.publish_time_ns) for m in logged] == [(t, s, s) for t, _, s in written]
    assert [decode(m) for m in logged] == [msg for _, msg, _ in written]
    assert [m.transient_local for m in logged] == [topic == "/map" for topic, _, _ in written]
    assert logged[0].type_name == "nav_msgs/msg/OccupancyGrid"


def test_rosbags_reads_the_log_with_its_own_schema_parser(tmp_path):
    written = write_sample_log(tmp_path / "log.mcap")
    with AnyReader([tmp_path / "log.mcap"]) as reader:
        durability = {c.topic: c.ext.offered_qos_profiles[0].durability for c in reader.connections}
        decoded = [(c.topic, stamp, reader.deserialize(raw, c.msgtype)) for c, stamp, raw in reader.messages()]
    assert durability == {"/map": QosDurability.TRANSIENT_LOCAL, "/chatter": QosDurability.VOLATILE,
                          "/planner/trajectory": QosDurability.VOLATILE}
    assert [(t, s) for t, s, _ in decoded] == [(t, s) for t, _, s in written]
    grid, trajectory = decoded[0][2], decoded[4][2]
    assert list(grid.data) == [0, 10, 100, -1, 50, 0] and grid.info.width == 3
    assert decoded[5][2].data == "c"
    expected = make_trajectory(2)
    assert trajectory.plan_id == 2 and trajectory.status_message == "plan 2"
    assert list(trajectory.masses) == list(expected.masses)
    assert [p.y for p in trajectory.positions] == [p.y for p in expected.positions]
    assert [q.w for q in trajectory.orientations] == [0.8] * 6
    assert trajectory.input_stamp.nanosec == 99


def test_mcap_ros2_decodes_with_the_schema_in_the_file(tmp_path):
    written = write_sample_log(tmp_path / "log.mcap", chunked=True)
    with open(tmp_path / "log.mcap", "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded = [(channel.topic, msg) for _, channel, _, msg in reader.iter_decoded_messages()]
    assert [topic for topic, _ in decoded] == [topic for topic, _, _ in written]
    trajectory = decoded[2][1]
    assert trajectory.plan_id == 1 and [t.z for t in trajectory.thrusts] == [1.5 + k for k in range(6)]
    assert trajectory.header.stamp.sec == 1 and trajectory.header.frame_id == "map"
    assert list(decoded[0][1].data) == [0, 10, 100, -1, 50, 0]


def test_log_times_never_decrease_the_publish_time_is_kept_and_topics_filter(tmp_path):
    # rosbags refuses an unindexed file whose log times decrease; the arrival time survives as publish time.
    with McapLog(tmp_path / "log.mcap") as log:
        for topic, stamp, text in [("/a", 30, "late"), ("/a", 10, "early"), ("/b", 35, "other"), ("/a", 40, "last")]:
            log.write(topic, String(data=text), log_time_ns=stamp, publish_time_ns=stamp)
    logged = list(read_messages(tmp_path / "log.mcap"))
    assert [(decode(m).data, m.log_time_ns, m.publish_time_ns) for m in logged] == [
        ("late", 30, 30), ("early", 30, 10), ("other", 35, 35), ("last", 40, 40)]
    assert [decode(m).data for m in read_messages(tmp_path / "log.mcap", topics=["/b"])] == ["other"]
    assert [stamp for _, stamp, _ in rosbags_messages(tmp_path / "log.mcap")] == [30, 30, 35, 40]


def test_log_bookkeeping(tmp_path):
    path = tmp_path / "new" / "folder" / "log.mcap"
    log = McapLog(path)
    start = log.bytes_written
    log.write("/a", String(data="x" * 100))
    assert log.bytes_written > start + 100
    with pytest.raises(ValueError, match="first logged with transient_local=False"):
        log.write("/a", String(data="y"), transient_local=True)
    log.close()
    log.close()
    assert log.bytes_written == path.stat().st_size
    with pytest.raises(ValueError, match="closed"):
        log.write("/a", String(data="z"))
    assert [decode(m).data for m in read_messages(path)] == ["x" * 100]


def test_every_write_reaches_the_file_at_once(tmp_path):
    log = McapLog(tmp_path / "log.mcap")
    log.write("/a", String(data="hello"))
    assert log.bytes_written == (tmp_path / "log.mcap").stat().st_size
    log.close()


# --- cut-off files and recovery ------------------------------------------------------------------

WRITER_SCRIPT = textwrap.dedent("""
    import os, sys
    from std_msgs.msg import String
    from difftraj_ros.ros.mcap_writer import McapLog
    log = McapLog(sys.argv[1])
    log.write("/map", String(data="map"), log_time_ns=0, transient_local=True)
    count = int(sys.argv[2])
    i = 0
    while count < 0 or i < count:
        log.write("/count", String(data=str(i)), log_time_ns=i + 1)
        i += 1
        if count < 0 and i % 50 == 0:
            print(i, flush=True)
    os._exit(0)   # no close(): like a crash
""")


def start_writer(path, count):
    env = dict(os.environ, AMENT_PREFIX_PATH=os.environ.get("AMENT_PREFIX_PATH") or sys.prefix)
    return subprocess.Popen([sys.executable, "-c", WRITER_SCRIPT, str(path), str(count)], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, text=True)


def counts(path):
    """The ``/count`` payloads of a complete log, as ints."""
    return [int(decode(m).data) for m in read_messages(path, topics=["/count"])]


def test_unclosed_log_is_refused_then_recovered_whole(tmp_path):
    src = tmp_path / "crashed.mcap"
    assert start_writer(src, 40).wait(timeout=60) == 0
    with pytest.raises(TruncatedLogError, match="difftraj mcap recover") as error:
        read_messages(src)
    assert str(src) in str(error.value)
    assert recover(src, tmp_path / "out" / "recovered.mcap") == 41
    assert counts(tmp_path / "out" / "recovered.mcap") == list(range(40))
    with AnyReader([tmp_path / "out" / "recovered.mcap"]) as reader:
        assert reader.message_count == 41
        assert {c.topic: c.ext.offered_qos_profiles[0].durability for c in reader.connections}["/map"] \
            == QosDurability.TRANSIENT_LOCAL


def test_sigkilled_writer_loses_at_most_the_message_in_flight(tmp_path):
    src = tmp_path / "killed.mcap"
    writer = start_writer(src, -1)
    acknowledged = 0
    while acknowledged < 500:
        acknowledged = int(writer.stdout.readline())
    writer.send_signal(signal.SIGKILL)
    writer.wait(timeout=10)
    writer.stdout.close()
    recovered = recover(src, tmp_path / "recovered.mcap") - 1
    assert recovered >= acknowledged   # every write that returned is on disk
    assert counts(tmp_path / "recovered.mcap") == list(range(recovered))
    with AnyReader([tmp_path / "recovered.mcap"]) as reader:
        assert reader.message_count == recovered + 1


def test_recover_stops_before_a_record_cut_in_half(tmp_path):
    ends = []
    with McapLog(tmp_path / "full.mcap") as log:
        for i in range(5):
            log.write("/count", String(data=str(i)), log_time_ns=i)
            ends.append(log.bytes_written)
    data = (tmp_path / "full.mcap").read_bytes()
    for kept in range(4):
        cut = tmp_path / f"cut{kept}.mcap"
        cut.write_bytes(data[:ends[kept] + 12])   # the next message record is incomplete
        assert recover(cut, tmp_path / f"recovered{kept}.mcap") == kept + 1
        assert counts(tmp_path / f"recovered{kept}.mcap") == list(range(kept + 1))


def test_recover_copies_a_complete_file(tmp_path):
    written = write_sample_log(tmp_path / "log.mcap", chunked=True)
    assert recover(tmp_path / "log.mcap", tmp_path / "copy.mcap") == len(written)
    original = list(read_messages(tmp_path / "log.mcap"))
    assert list(read_messages(tmp_path / "copy.mcap")) == original


def test_recover_refuses_bad_paths(tmp_path):
    write_sample_log(tmp_path / "log.mcap")
    with pytest.raises(ValueError, match="is the source file; choose another --out, or leave --out out"):
        recover(tmp_path / "log.mcap", tmp_path / "." / "log.mcap")
    (tmp_path / "text.mcap").write_text("not mcap")
    with pytest.raises(ValueError, match="not an MCAP file"):
        recover(tmp_path / "text.mcap", tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists()


def test_recover_in_place_keeps_a_backup(tmp_path):
    path = tmp_path / "crashed.mcap"
    assert start_writer(path, 10).wait(timeout=60) == 0
    original = path.read_bytes()
    assert recover_in_place(path) == 11
    assert counts(path) == list(range(10))
    assert (tmp_path / "crashed.mcap.bak").read_bytes() == original
    assert sorted(p.name for p in tmp_path.iterdir()) == ["crashed.mcap", "crashed.mcap.bak"]
    with pytest.raises(FileExistsError, match="crashed.mcap.bak"):
        recover_in_place(path)
