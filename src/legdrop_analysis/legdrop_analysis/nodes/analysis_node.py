"""analysis_node: drops and work loops, live.

Subscribes to legdrop/encoder/samples, legdrop/force/samples and
legdrop/condition, feeds every decoded batch to the
:class:`~legdrop_analysis.segmentation.DropAnalyser` (the one the offline
command ``legdrop-analyze`` runs on bags, so both give the same figures),
and publishes for each contact

- legdrop/drop: a DiagnosticArray stamped at touch-down with one status
  named "legdrop drop" ("legdrop bounce" for a bounce), hardware_id the
  setup, message the one-line summary, level WARN when the drop was
  incomplete, had gaps or flagged samples, values the drop's record (the
  keys of ``legdrop-analyze --json``; :mod:`legdrop_analysis.drop_messages`);
- legdrop/work_loop: the M x 2 table compression_m, force_n (TD to LO),
  published right after its drop message, whose ``work_loop_points`` says
  how many rows it has;

and while the leg is on the plate

- legdrop/contact: a JointState per force sample, joint "leg": position =
  compression (m), velocity = its rate (m/s), effort = force (N), one stamp:
  the live work loop, provisional until its drop
  (:mod:`legdrop_analysis.live_contact`); at most 1.1 x the force rate a
  second of wall time (streams played faster are thinned, and counted);

and its own health on /diagnostics once a second. Stamps come from the
samples, so use_sim_time and bag replay need nothing special; a jump back in
time (a looped replay) resets the analysis with a log line.

Parameters (all changeable at run time, e.g. ``ros2 param set
/analysis_node force_span_samples 5``; a bad value is refused with the
reason): mass_kg (used until a condition arrives), filter_preset ("" = the
spans below; "study" = 35 / 200; "default"), encoder_span_samples,
force_span_samples, contact_threshold_n (0 = automatic), min_contact_s,
min_flight_s, slow_speed_mps, rest_s, max_contact_s, encoder_internal_rate_hz
(``auto``: the encoder's sample-and-hold, rate and phase found in the data;
a number forces the rate, e.g. ``-p encoder_internal_rate_hz:=10400.0``;
``0`` = reads are instantaneous), force_alignment, force_lag_s,
force_lag_history, include_flagged (drops with incomplete samples count in
compositions made from legdrop/drop), setup, orifice, mode
("" = from the condition / the touch-down speed), report_period_s,
idle_exit_s (0 = never; otherwise finish the open contact and exit once the
streams have been silent this long after data came), contact_stream (true;
false = no legdrop/contact).
"""

from __future__ import annotations

import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from legdrop_analysis.drop_messages import drop_message, to_rclpy
from legdrop_analysis.filters import DEFAULT, FilterError, preset
from legdrop_analysis.live_contact import ContactRows, LiveContact, RowBudget
from legdrop_analysis.segmentation import (
    WARN,
    AnalysisSettings,
    DropAnalyser,
    DropResult,
    SettingsError,
)
from legdrop_daq.contract import (
    BATCH_QOS,
    CONDITION_QOS,
    CONDITION_TOPIC,
    CONTACT_QOS,
    CONTACT_TOPIC,
    DIAGNOSTICS_QOS,
    DIAGNOSTICS_TOPIC,
    DROP_TOPIC,
    ENCODER,
    FORCE,
    LEG_JOINT,
    RESULT_QOS,
    WORK_LOOP,
    WORK_LOOP_TOPIC,
    BatchError,
    BatchStream,
    ConditionError,
    diagnostics_status_name,
    parse_condition,
    rclpy_qos,
    stamp_parts,
)
from legdrop_daq.node_main import run_node
from legdrop_daq.nodes.cdr import rclpy_batches
from legdrop_daq.nodes.intake import Intake
from legdrop_daq.params import check_float, warn_unknown_parameters

_BASE = AnalysisSettings()
#: how often the batches that have come are taken: a drop waits at most this
#: much longer (its latency target is 100 ms)
_INTAKE_PERIOD_S = 0.02
#: parameter -> (default, description, settings field or None)
_PARAMETERS: dict[str, tuple[Any, str, str | None]] = {
    "mass_kg": (_BASE.mass_kg, "body mass, kg (until a condition says otherwise)", "mass_kg"),
    "filter_preset": ("", "'' = the spans below; 'study' (35/200) or 'default'", None),
    "encoder_span_samples": (DEFAULT.encoder, "encoder moving-average span", "encoder_span"),
    "force_span_samples": (DEFAULT.force, "force moving-average span", "force_span"),
    "contact_threshold_n": (0.0, "contact threshold, N; 0 = automatic", "contact_threshold_n"),
    "min_contact_s": (_BASE.min_contact_s, "shorter contacts are chatter", "min_contact_s"),
    "min_flight_s": (_BASE.min_flight_s, "shorter dips do not end a contact", "min_flight_s"),
    "slow_speed_mps": (_BASE.slow_speed_mps, "slower touch-downs are slow drops", "slow_speed_mps"),
    "rest_s": (_BASE.rest_s, "at rest this long in contact = no lift-off", "rest_s"),
    "max_contact_s": (_BASE.max_contact_s, "longest contact analysed", "max_contact_s"),
    "encoder_internal_rate_hz": (
        _BASE.encoder_internal_rate_hz,
        "encoder's internal sample-and-hold: 'auto' (found in the data), a rate in Hz"
        " (forced; e.g. 10400.0) or 0 (none)",
        "encoder_internal_rate_hz",
    ),
    "force_alignment": (
        _BASE.force_alignment,
        "force stamps against position: 'none', 'fixed' (by force_lag_s) or 'fit'",
        "force_alignment",
    ),
    "force_lag_s": (
        _BASE.force_lag_s,
        "lag of the force stamps, s (fixed; or until a fit is accepted)",
        "force_lag_s",
    ),
    "force_lag_history": (
        _BASE.force_lag_history,
        "fitted lags pooled into the force stamps' lag; 0 = every contact so far",
        "force_lag_history",
    ),
    "setup": ("", "setup label; '' = from legdrop/condition", "setup"),
    "orifice": ("", "orifice; '' = from legdrop/condition", "orifice"),
    "mode": ("", "'' = from the touch-down speed; 'free' or 'slow'", "mode"),
    "damper_setups": (
        "",
        "setups of isolated damper drops, comma-separated (legdrop-analyze --damper-setup)",
        "damper_setups",
    ),
    "include_flagged": (
        False,
        "drops with lost, flagged or out-of-order samples count in compositions"
        " (they are WARN either way)",
        "include_flagged",
    ),
    "report_period_s": (1.0, "/diagnostics period", None),
    "contact_stream": (True, "publish legdrop/contact, the live work loop", None),
    "idle_exit_s": (0.0, "exit once the streams are silent this long; 0 = never", None),
}
_INTS = ("encoder_span_samples", "force_span_samples", "force_lag_history")
_STRINGS = ("filter_preset", "setup", "orifice", "mode", "force_alignment", "damper_setups")
_SIGNED = ("force_lag_s",)
_BOOLS = ("include_flagged", "contact_stream")
#: a string ("auto") or a number: a ROS parameter of either type
_TEXT_OR_NUMBER = ("encoder_internal_rate_hz",)


def settings_from_parameters(values: dict[str, Any]) -> AnalysisSettings:
    """The analysis settings of parameter ``values`` (ValueError naming the bad one)."""
    fields: dict[str, Any] = {}
    for name, (_, _, field) in _PARAMETERS.items():
        value = values[name]
        if name in _BOOLS:
            if not isinstance(value, bool):
                raise ValueError(f"parameter {name} must be true or false, got {value!r}")
        elif name in _TEXT_OR_NUMBER:
            if isinstance(value, bool) or not isinstance(value, (str, int, float)):
                raise ValueError(f"parameter {name} must be 'auto' or a number, got {value!r}")
        elif name in _STRINGS:
            if not isinstance(value, str):
                hint = " (ROS reads off as false: write none)" if isinstance(value, bool) else ""
                raise ValueError(f"parameter {name} must be a string, got {value!r}{hint}")
        elif name in _BOOLS:
            if not isinstance(value, bool):
                raise ValueError(f"parameter {name} must be true or false, got {value!r}")
        elif name in _INTS:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"parameter {name} must be a whole number, got {value!r}")
        else:
            minimum = None if name in _SIGNED else 0.0
            value = check_float(name, value, minimum=minimum, positive=name == "mass_kg")
        if name == "damper_setups":
            value = tuple(part.strip() for part in value.split(",") if part.strip())
        if field is not None:
            fields[field] = value
    settings = AnalysisSettings(**fields)
    if values["filter_preset"]:
        settings = settings.with_spans(preset(values["filter_preset"]))
    check_float("report_period_s", values["report_period_s"], positive=True)
    return settings


def _text(value: Any) -> str:
    if value is None:
        return "nan"
    if isinstance(value, bool):
        return "1" if value else "0"
    return str(value)  # floats: the shortest text that reads back to the same number


class AnalysisNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("analysis_node", **kwargs)
        for name, (default, description, _) in _PARAMETERS.items():
            self.declare_parameter(
                name, default, ParameterDescriptor(description=description, dynamic_typing=True)
            )
        warn_unknown_parameters(self)
        try:
            settings = settings_from_parameters(self._values())
        except (SettingsError, FilterError, ValueError) as exc:
            raise ValueError(str(exc)) from None
        self.analyser = DropAnalyser(settings)
        self.published = 0
        self.rejected = 0
        self.finished = Future()
        self._last_data = 0.0
        self._last_latency: float | None = None
        qos = rclpy_qos(BATCH_QOS)
        # The batches' bytes, decoded by the contract without building messages
        self._decoders = {s.name: rclpy_batches(s) for s in (ENCODER, FORCE)}
        # taken every two batches, not one wake each (legdrop_daq.nodes.intake)
        self._intake = Intake(self, _INTAKE_PERIOD_S)
        for stream in (ENCODER, FORCE):
            self._intake.subscribe(
                Float64MultiArray, stream.topic, lambda m, s=stream: self._on_batch(s, m), qos,
                raw=True,
            )  # fmt: skip
        # the condition too: in the order it came among the batches
        self._intake.subscribe(
            String, CONDITION_TOPIC, self._on_condition, rclpy_qos(CONDITION_QOS)
        )
        self._drops = self.create_publisher(DiagnosticArray, DROP_TOPIC, rclpy_qos(RESULT_QOS))
        self._loops = self.create_publisher(
            Float64MultiArray, WORK_LOOP_TOPIC, rclpy_qos(RESULT_QOS)
        )
        self._live = LiveContact()
        self._budget = RowBudget()
        self._resets_reported = 0
        self._contact = self.create_publisher(JointState, CONTACT_TOPIC, rclpy_qos(CONTACT_QOS))
        self._contact_msg = JointState(
            name=[LEG_JOINT], position=[0.0], velocity=[0.0], effort=[0.0]
        )
        self._diagnostics = self.create_publisher(
            DiagnosticArray, DIAGNOSTICS_TOPIC, rclpy_qos(DIAGNOSTICS_QOS)
        )
        self.add_on_set_parameters_callback(self._check_change)
        self.add_post_set_parameters_callback(self._apply_change)
        self._report_timer = self.create_timer(
            float(self.get_parameter("report_period_s").value), self._report
        )
        # Wall time: under use_sim_time the clock stops with the replay.
        self.create_timer(0.05, self._check_idle, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"analysing drops: spans {settings.encoder_span}/{settings.force_span} samples,"
            f" contact threshold "
            + (f"{settings.contact_threshold_n:g} N" if settings.contact_threshold_n else "auto")
        )

    # ------------------------------------------------------------ parameters

    def _values(self) -> dict[str, Any]:
        return {name: self.get_parameter(name).value for name in _PARAMETERS}

    def _check_change(self, parameters: list[Any]) -> SetParametersResult:
        values = self._values()
        values.update({p.name: p.value for p in parameters if p.name in _PARAMETERS})
        try:
            settings_from_parameters(values)
        except (SettingsError, FilterError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_change(self, parameters: list[Any]) -> None:
        settings = settings_from_parameters(self._values())
        self.analyser.update_settings(settings)
        names = ", ".join(f"{p.name}={p.value!r}" for p in parameters)
        self.get_logger().info(f"parameters changed: {names}")
        if any(p.name == "report_period_s" for p in parameters):
            self._report_timer.cancel()
            self._report_timer = self.create_timer(
                float(self.get_parameter("report_period_s").value), self._report
            )

    # -------------------------------------------------------------- input

    def _on_condition(self, msg: String) -> None:
        try:
            condition = parse_condition(msg.data)
        except ConditionError as exc:
            self.get_logger().error(f"ignored an invalid condition: {exc}")
            return
        self.analyser.set_condition(condition)
        self.get_logger().info(f"condition: {condition.to_json()}")

    def _on_batch(self, stream: BatchStream, raw: bytes) -> None:
        try:
            table = self._decoders[stream.name].decode(raw)
        except BatchError as exc:
            series = self.analyser.encoder if stream is ENCODER else self.analyser.force
            series.health.reject(exc)
            self.rejected += 1
            self.get_logger().error(f"rejected a batch: {exc}")
            return
        self._last_data = time.monotonic()
        # Batch by batch, as they came, however many a take holds: a drop goes
        # out as soon as the look-ahead after its lift-off is in, and the live
        # work loop follows each contact to its end.
        if stream is ENCODER:
            results = self.analyser.add_encoder(table)
        else:
            results = self.analyser.add_force(table)
        if self.get_parameter("contact_stream").value:
            self._publish_contact(self._live.update(self.analyser))
        self._publish(results)

    def _publish_contact(self, rows: ContactRows | None) -> None:
        if rows is None:
            return
        thinned = self._budget.thinned
        rows = self._budget.thin(rows, time.monotonic())
        if self._budget.thinned and not thinned:
            self.get_logger().warning(
                "legdrop/contact thinned: the streams come faster than real time"
                " (counted in /diagnostics, contact_rows_thinned)"
            )
        msg = self._contact_msg  # one message, refilled: publish serialises it
        for stamp, c, rate, f in zip(
            rows.stamp_s.tolist(),
            rows.compression_m.tolist(),
            rows.rate_mps.tolist(),
            rows.force_n.tolist(),
            strict=True,
        ):
            msg.header.stamp.sec, msg.header.stamp.nanosec = stamp_parts(stamp)
            msg.position[0], msg.velocity[0], msg.effort[0] = c, rate, f
            self._contact.publish(msg)

    def _publish(self, results: list[DropResult]) -> None:
        for note in self.analyser.notes:
            self.get_logger().warning(note)
        self.analyser.notes.clear()
        if self.analyser.resets != self._resets_reported:
            # a reset is news: report it now, not at the next period (whose
            # timer, on a replay's clock, waits for time to catch up again)
            self._resets_reported = self.analyser.resets
            self._report()
        watermark = min(self.analyser.encoder.covered_until, self.analyser.force.covered_until)
        for result in results:
            t_end = result.figures.get("t_lift_off_s")
            if t_end is not None:
                self._last_latency = watermark - t_end
            live = {"stream_time_at_publish_s": watermark}
            self._drops.publish(to_rclpy(drop_message(result, live)))
            if result.loop is not None:
                self._loops.publish(WORK_LOOP.to_rclpy(result.loop.table()))
            self.published += 1
            f = result.as_dict()
            energy = f["e_effective_j"]
            self.get_logger().info(
                f"drop {result.index}"
                + (f" bounce {result.bounce}" if result.bounce else "")
                + f" ({f['setup'] or '-'}, {f['mode']}): "
                + (f"E_effective {energy * 1e3:.2f} mJ" if energy is not None else "no lift-off")
                + (f", E_loading {f['e_loading_j'] * 1e3:.2f} mJ" if f["e_loading_j"] else "")
                + (f" [{result.message}]" if result.level == WARN else "")
            )

    # ----------------------------------------------------------- reporting

    def _report(self) -> None:
        a = self.analyser
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        status = DiagnosticStatus(
            name=diagnostics_status_name(self.get_fully_qualified_name(), "analysis"),
            hardware_id="analysis",
        )
        healthy = all(s.health.intact or s.health.samples == 0 for s in (a.encoder, a.force))
        status.level = DiagnosticStatus.OK if healthy else DiagnosticStatus.WARN
        status.message = "ok" if healthy else "samples lost, repeated or rejected"
        values = {
            "drops": a.drops,
            "contacts": a.contacts,
            "published": self.published,
            "chatter": a.chatter,
            "resets": a.resets,
            "rejected_batches": self.rejected,
            "force_noise_rms_n": a.noise_rms_n,
            "contact_threshold_n": a.contact_threshold_n,
            "encoder_span_samples": a.settings.encoder_span,
            "force_span_samples": a.settings.force_span,
            "last_latency_stream_s": self._last_latency,
            "contact_rows_thinned": self._budget.thinned,
        }
        for series in (a.encoder, a.force):
            h = series.health
            prefix = series.stream.name
            values.update(
                {
                    f"{prefix}_samples": h.samples,
                    f"{prefix}_gaps": h.gaps,
                    f"{prefix}_missing": h.missing,
                    f"{prefix}_duplicates": h.duplicates,
                    f"{prefix}_flagged": h.flagged,
                }
            )
        status.values = [KeyValue(key=k, value=_text(v)) for k, v in values.items()]
        array.status.append(status)
        self._diagnostics.publish(array)

    def _check_idle(self) -> None:
        idle = float(self.get_parameter("idle_exit_s").value)
        if self.finished.done() or idle <= 0 or self._last_data == 0.0:
            return
        if time.monotonic() - self._last_data >= idle:
            self._intake.take_all()  # anything that came since the last take
            self._publish(self.analyser.finish())
            for pub in (self._drops, self._loops):
                pub.wait_for_all_acked(Duration(seconds=5.0))
            self.finished.set_result(True)

    def destroy_node(self) -> None:
        intake = getattr(self, "_intake", None)
        if intake is not None:
            intake.destroy()
        super().destroy_node()

    def finish(self) -> int:
        # (printed: after Ctrl-C the context that logs to /rosout is gone)
        print(
            f"analysis done: {self.analyser.drops} drop(s), {self.published} contact(s) published",
            flush=True,
        )
        return 0


def main(args: list[str] | None = None) -> int:
    return run_node(AnalysisNode, args, prog="analysis_node", events_executor=True)


if __name__ == "__main__":
    sys.exit(main())
