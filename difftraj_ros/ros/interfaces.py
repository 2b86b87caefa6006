"""The ROS interface of the planning graph, named once: topics, services, actions and their QoS.

The constants are the names a client in the planner's namespace uses for a planner of the default
name (``planner/trajectory``). The planner itself creates its outputs, services and action
node-relative (:func:`own`: ``~/trajectory``), so ``-r __node:=NAME`` and ``-r __ns:=/NS`` move
them all together with the node, as its parameter and lifecycle services move; its inputs are
namespace-relative (``lander/state``, ``landing/risk_map``: remap them with ``-r lander/state:=...``
to read another publisher's). ``/diagnostics`` is global by convention. Code that needs the name a
topic really has in the graph (the MCAP log, for instance) asks the publisher or subscription
(``.topic_name``).
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

PLANNER_NODE = "planner"

# Inputs of the planner.
LANDER_STATE = "lander/state"            # difftraj_msgs/LanderState, volatile
RISK_MAP = "landing/risk_map"            # nav_msgs/OccupancyGrid, transient local (MAP_QOS)

# Outputs of the planner.
TRAJECTORY = "planner/trajectory"        # difftraj_msgs/Trajectory: accepted plans
PLAN_STATUS = "planner/status"           # difftraj_msgs/PlanStatus: every attempt and input rejection
PATH = "planner/path"                    # nav_msgs/Path
CANDIDATE_MARKERS = "planner/candidates"     # visualization_msgs/MarkerArray
PLAN_CANDIDATES = "planner/plan_candidates"  # difftraj_msgs/PlanCandidates
CONFIGURATION = "planner/configuration"      # std_msgs/String: the parameters in force, JSON (logged only)
DIAGNOSTICS = "/diagnostics"             # diagnostic_msgs/DiagnosticArray
PLANNER_OUTPUTS = (TRAJECTORY, PLAN_STATUS, PATH, CANDIDATE_MARKERS, PLAN_CANDIDATES, CONFIGURATION, DIAGNOSTICS)

# Requests.
PLAN_SERVICE = "planner/plan"            # std_srvs/Trigger: plan once from the latest inputs
PLAN_ACTION = "planner/plan_landing"     # difftraj_msgs/action/PlanLanding

DEPTH = 10   # queue depth of every volatile topic
# The plan_landing action's goal, cancel and result services: reliable, keep last 100 requests, so a
# burst of goals (and their result requests) waits in DDS until the server takes it, where rclpy's
# default (depth 10) drops all but the last 10. What is accepted is the goal queue's decision
# (``goal_queue``, planner_action.py).
ACTION_REQUEST_DEPTH = 100
ACTION_SERVICE_QOS = QoSProfile(depth=ACTION_REQUEST_DEPTH, history=HistoryPolicy.KEEP_LAST,
                                reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# A map: reliable and transient local with depth 1, so a late subscriber gets the latest one.
MAP_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def own(name):
    """The node-relative form of planner interface ``name``: ``planner/trajectory`` → ``~/trajectory``."""
    return "~/" + name.split("/", 1)[1]


def is_planner_output(topic):
    """Whether resolved topic ``topic`` (``/ns/NAME/status`` for any planner name) is one a planner publishes."""
    leaves = {name.split("/", 1)[1] for name in PLANNER_OUTPUTS[:-1]}
    return topic == DIAGNOSTICS or (topic.count("/") >= 2 and topic.rsplit("/", 1)[1] in leaves)
