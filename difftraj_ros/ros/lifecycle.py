"""``change_state`` answers ``success=false`` to a transition the current state does not offer.

The one place the package uses rclpy's private lifecycle attributes (docs/planner_node.md, "Lifecycle").
rclpy 7.1 (Jazzy, the version installed here) creates the ``<node>/change_state`` service inside
``LifecycleNode.__init__`` with a name-mangled callback; for a transition id the state machine does not
offer, that callback raises ``RCLError`` out of the executor instead of answering. No public hook exists:
the constructor takes no service callback, ``enable_communication_interface=False`` drops all five
lifecycle services and the transition-event publisher (each to be rebuilt on the same private state
machine), and the node has no public current-state getter. ros2/rclpy#1319 catches the error in
``__change_state`` from rclpy 8.0 on; on such an rclpy this wrap only adds the log line.
"""


def refuse_unavailable_transitions(node):
    """Answer ``success=false`` (with a warning) to a ``change_state`` request for a transition, by id or
    label, that the current state of lifecycle ``node`` does not offer; pass the others to rclpy."""
    service = node._service_change_state
    rclpy_callback = service.callback

    def on_change_state(request, response):
        transitions = node._state_machine.available_transitions   # (id, label, start, ..., goal, ...)
        wanted = request.transition
        known = (any(label == wanted.label for _, label, *_ in transitions) if wanted.label
                 else any(transition_id == wanted.id for transition_id, *_ in transitions))
        if known:
            return rclpy_callback(request, response)
        node.get_logger().warning(
            f"change_state refused: transition {wanted.label or wanted.id} is not available in state "
            f"{node._state_machine.current_state[1]!r} (available: {', '.join(t[1] for t in transitions)})")
        response.success = False
        return response

    service.callback = on_change_state
