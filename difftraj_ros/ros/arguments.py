"""The startup check of the ``planner`` executable's ``--params-file`` / ``-p`` arguments (no ROS import).

:func:`check_arguments` reads the parameter files and ``-p`` names of the command line before rclpy
does, so a misspelt name, a file without a section for this node, or an unreadable or malformed file
ends startup with one line naming it instead of being ignored (or a traceback from rcl).
"""

from difftraj_ros.core.validation import ConfigError
from difftraj_ros.ros.parameters import applies, flatten, read_parameter_file

# Names rclpy (not this node) declares or interprets; they may appear in this node's section.
ROS_NAMES = ("use_sim_time", "start_type_description_service")
ROS_PREFIXES = ("qos_overrides.",)


def check_arguments(argv, node_name, owned):
    """Check the ``--params-file`` and ``-p`` arguments in ``argv`` for node ``node_name``.

    Raises :class:`ConfigError` (one line) for an unreadable or malformed parameter file, a file
    with no section that applies to the node (``/ns/name``, ``name``, ``/**``, wildcards), a name
    in a section for exactly this node that the node does not own, a name in a shared (wildcard)
    section within two edits of one it owns (a misspelling: other names there may be other
    nodes'), a ``-p`` rule without a value, or an unknown ``-p`` name.
    ``__node``/``__ns`` remappings are honoured.
    """
    ros_args = _ros_arguments(argv)
    name, namespace = node_name, "/"
    for rule in ros_args["remap"]:
        target, _, value = rule.partition(":=")
        if target.rsplit(":", 1)[-1] == "__node":
            name = value
        elif target.rsplit(":", 1)[-1] == "__ns":
            namespace = value if value.startswith("/") else "/" + value
    fqn = namespace.rstrip("/") + "/" + name
    known = set(owned)
    for path in ros_args["params_file"]:
        _check_parameter_file(path, fqn, known)
    for rule in ros_args["param"]:
        target, _, value = rule.partition(":=")
        node, _, param = target.rpartition(":")
        if node and not applies(node, fqn):
            continue
        if not value:
            raise ConfigError(param, f"-p {rule} has no value (rcl cannot parse it); an empty string is "
                                     f"-p {target}:=''")
        if not _is_known(param, known):
            raise ConfigError(param, f"-p {rule}: unknown parameter of node {fqn}; {_hint(param, known)}")


def _ros_arguments(argv):
    """``{"remap": [...], "params_file": [...], "param": [...]}`` from the ``--ros-args`` parts of argv."""
    found = {"remap": [], "params_file": [], "param": []}
    options = {"-r": "remap", "--remap": "remap", "--params-file": "params_file", "-p": "param", "--param": "param"}
    inside, argv = False, list(argv)
    for index, arg in enumerate(argv):
        if arg == "--ros-args":
            inside = True
        elif arg == "--":
            inside = False
        elif inside and arg in options and index + 1 < len(argv):
            found[options[arg]].append(argv[index + 1])
    return found


def _check_parameter_file(path, fqn, known):
    sections = read_parameter_file(path)
    applying = [(key, parameters) for key, parameters in sections.items() if applies(key, fqn)]
    if not applying:
        raise ConfigError(str(path), f"no section for node {fqn} (sections: {', '.join(sections)})")
    for key, parameters in applying:
        for name in flatten(parameters):
            if _is_known(name, known):
                continue
            if "*" not in key:
                raise ConfigError(str(path), f"{key}: unknown parameter {name!r} of node {fqn}; {_hint(name, known)}")
            # A shared (wildcard) section carries other nodes' parameters too; a near-miss of ours is a misspelling.
            close = [k for k in sorted(known) if _similar(name, k)]
            if close:
                raise ConfigError(str(path), f"{key}: {name!r} is not a parameter of node {fqn}; did you mean "
                                             f"{close[0]!r}? (a shared section may hold other nodes' names, "
                                             f"but not near-misses of this node's)")


def _is_known(name, known):
    return name in known or name in ROS_NAMES or name.startswith(ROS_PREFIXES)


def _hint(name, known):
    close = [k for k in sorted(known) if _similar(name, k)]
    return f"did you mean {close[0]!r}?" if close else "see config/planner.yaml"


def _similar(a, b):
    """Edit distance ≤ 2 (a misspelling)."""
    if abs(len(a) - len(b)) > 2:
        return False
    previous = list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        current = [i]
        for j, cb in enumerate(b, 1):
            current.append(min(previous[j] + 1, current[j - 1] + 1, previous[j - 1] + (ca != cb)))
        previous = current
    return previous[-1] <= 2

