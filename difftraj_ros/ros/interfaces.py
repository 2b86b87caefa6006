"""The ROS interface of the planning graph, named once: topics, services, actions and their QoS.

Names are relative (resolved against the node's namespace and remappings, as nav2 does), except
``/diagnostics``, which is global by convention. Code that needs the name a topic really has in
the graph (the MCAP log, for instance) asks the publisher or subscription (``.topic_name``).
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
DIAGNOSTICS = "/diagnostics"             # diagnostic_msgs/DiagnosticArray
PLANNER_OUTPUTS = (TRAJECTORY, PLAN_STATUS, PATH, CANDIDATE_MARKERS, PLAN_CANDIDATES, DIAGNOSTICS)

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


def is_planner_output(topic):
    """Whether resolved topic ``topic`` (e.g. ``/ns/planner/status``) is one the planner publishes."""
    return topic == DIAGNOSTICS or any(topic.endswith("/" + name) for name in PLANNER_OUTPUTS[:-1])
