"""condition_node: publishes the experimental condition on legdrop/condition.

The acquisition nodes do not know which leg set-up is on the rail, how it is
dropped or from where. The researcher says it here, with parameters, and this
node publishes it as the contract's condition JSON with transient-local QoS,
so that a recorder or an analysis node started later still receives it and
every bag carries it::

    ros2 run legdrop_daq condition_node --ros-args \\
        -p setup:=hydraulic_1214H -p orifice:=2 -p drop:=free \\
        -p height_m:=0.14 -p mass_kg:=0.408

Between trials change it at run time (``ros2 param set /condition_node
drop slow``); an invalid change is refused with the reason and the previous
condition stays in force.
"""

from __future__ import annotations

import sys
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from std_msgs.msg import String

from legdrop_daq.contract import (
    CONDITION_QOS,
    CONDITION_TOPIC,
    Condition,
    ConditionError,
    rclpy_qos,
)
from legdrop_daq.nodes.main import run_node

_PARAMETERS: dict[str, tuple[Any, str]] = {
    "setup": ("", "label of the leg set-up, e.g. spring_only, hydraulic_1214H"),
    "orifice": ("", "damper orifice setting; empty for none"),
    "drop": ("free", "free (released from height_m) or slow (lowered by hand)"),
    "height_m": (0.14, "foot clearance at release, metres"),
    "mass_kg": (0.408, "drop mass, kilograms"),
}


def condition_from_parameters(values: dict[str, Any]) -> Condition:
    """The condition that parameter ``values`` describe (ConditionError if none).

    The parameters are dynamically typed, because a command line types
    ``-p orifice:=2`` as an integer and ``-p height_m:=0`` as an integer too;
    the condition's own checks decide what is acceptable.
    """
    orifice = values["orifice"]
    return Condition(
        setup=values["setup"],
        orifice=None if orifice in ("", None) else orifice,
        drop=values["drop"],
        height_m=values["height_m"],
        mass_kg=values["mass_kg"],
    )


class ConditionNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("condition_node", **kwargs)
        for name, (default, description) in _PARAMETERS.items():
            self.declare_parameter(
                name, default, ParameterDescriptor(description=description, dynamic_typing=True)
            )
        try:
            self.condition = condition_from_parameters(self._values())
        except ConditionError as exc:
            raise ConditionError(
                f"{exc} (set the parameters with -p name:=value or a params file,"
                " e.g. --params-file config/bench.yaml)"
            ) from None
        self._publisher = self.create_publisher(String, CONDITION_TOPIC, rclpy_qos(CONDITION_QOS))
        self.add_on_set_parameters_callback(self._check_change)
        self.add_post_set_parameters_callback(self._apply_change)
        self._publish()

    def _values(self) -> dict[str, Any]:
        return {name: self.get_parameter(name).value for name in _PARAMETERS}

    def _check_change(self, parameters: list[Any]) -> SetParametersResult:
        values = self._values()
        values.update({p.name: p.value for p in parameters if p.name in _PARAMETERS})
        try:
            condition_from_parameters(values)
        except ConditionError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_change(self, parameters: list[Any]) -> None:
        if any(p.name in _PARAMETERS for p in parameters):
            self.condition = condition_from_parameters(self._values())
            self._publish()

    def _publish(self) -> None:
        text = self.condition.to_json()
        self._publisher.publish(String(data=text))
        self.get_logger().info(f"condition: {text}")


def main(args: list[str] | None = None) -> int:
    return run_node(ConditionNode, args, prog="condition_node")


if __name__ == "__main__":
    sys.exit(main())
