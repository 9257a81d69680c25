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
DIAGNOSTICS_TOPIC = "/diagnostics"

#: Name of the slider joint in legdrop/encoder/joint_state.
SLIDER_JOINT = "slider"
