"""Topic names and joint names of the contract (DESIGN.md section 4).

All relative, so that one namespace per bench works
(``--ros-args -r __ns:=/bench2``); only /diagnostics is global by ROS
convention.
"""

ENCODER_SAMPLES_TOPIC = "legdrop/encoder/samples"
FORCE_SAMPLES_TOPIC = "legdrop/force/samples"
ENCODER_JOINT_STATE_TOPIC = "legdrop/encoder/joint_state"
FORCE_WRENCH_TOPIC = "legdrop/force/wrench"
CONDITION_TOPIC = "legdrop/condition"
DROP_TOPIC = "legdrop/drop"
WORK_LOOP_TOPIC = "legdrop/work_loop"
CONTACT_TOPIC = "legdrop/contact"
DIAGNOSTICS_TOPIC = "/diagnostics"

#: Name of the slider joint in legdrop/encoder/joint_state.
SLIDER_JOINT = "slider"
#: Name of the leg joint in legdrop/contact (position = compression).
LEG_JOINT = "leg"


def diagnostics_status_name(node_fqn: str, task: str) -> str:
    """A /diagnostics status name: the node's fully qualified name without its
    leading slash, ": ", the task ("bench2/force_bridge_node: force").

    diagnostic_updater's form (node name, ": ", task) with the namespace in
    it, so that two benches in two namespaces do not share names; in the root
    namespace it is the plain node name.
    """
    return f"{node_fqn.lstrip('/')}: {task}"
