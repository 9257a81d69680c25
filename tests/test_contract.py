"""The topic contract (DESIGN.md section 4): names, QoS, flags, batches, condition.

Expected names, labels and bit values are written out here from DESIGN.md,
not read from the module under test.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from legdrop_daq import contract
from legdrop_daq.contract import (
    ENCODER,
    FORCE,
    WORK_LOOP,
    BatchError,
    Condition,
    ConditionError,
    EncoderFlag,
    ForceFlag,
    parse_condition,
)

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
MSGTYPE = "std_msgs/msg/Float64MultiArray"


def encoder_table(n: int = 80, start: int = 1000, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    table = np.empty((n, 4))
    table[:, 0] = np.arange(start, start + n)
    table[:, 1] = 1_765_000_000.0 + table[:, 0] / 8000.0
    table[:, 2] = 0.3 + rng.normal(0.0, 0.01, n)
    table[:, 3] = 0.0
    table[::7, 3] = 64.0  # LATE
    return table


# -- names, QoS and flags -------------------------------------------------------


def test_topic_names_are_those_of_the_design_and_relative():
    assert contract.ENCODER_SAMPLES_TOPIC == "legdrop/encoder/samples"
    assert contract.FORCE_SAMPLES_TOPIC == "legdrop/force/samples"
    assert contract.ENCODER_JOINT_STATE_TOPIC == "legdrop/encoder/joint_state"
    assert contract.FORCE_WRENCH_TOPIC == "legdrop/force/wrench"
    assert contract.CONDITION_TOPIC == "legdrop/condition"
    assert contract.DROP_TOPIC == "legdrop/drop"
    assert contract.WORK_LOOP_TOPIC == "legdrop/work_loop"
    assert contract.DIAGNOSTICS_TOPIC == "/diagnostics"
    assert ENCODER.topic == "legdrop/encoder/samples"
    assert FORCE.topic == "legdrop/force/samples"


def test_batch_columns_are_those_of_the_design():
    assert ENCODER.label == "index,stamp_s,position_m,flags"
    assert FORCE.label == "index,stamp_s,force_n,flags"
    assert WORK_LOOP.label == "compression_m,force_n"
    assert (ENCODER.rate_hz, FORCE.rate_hz) == (8000.0, 1000.0)


def test_flag_bits_are_those_of_the_design():
    assert {f.name: int(f) for f in EncoderFlag} == {
        "PARITY_ERROR": 1,
        "CORDIC_OVERFLOW": 2,
        "LINEARITY_ALARM": 4,
        "FIELD_TOO_STRONG": 8,
        "FIELD_TOO_WEAK": 16,
        "OFFSET_NOT_READY": 32,
        "LATE": 64,
    }
    assert {f.name: int(f) for f in ForceFlag} == {"SAMPLES_LOST": 1, "SATURATED": 2}


def test_unusable_flags_are_the_ones_after_which_a_value_is_wrong():
    # parity, COF, LIN and OCF = 0 make an AS5311 reading invalid (DESIGN.md 1);
    # a late read, or a field warning on its own, leaves a right value
    assert ENCODER.unusable_flags == 1 | 2 | 4 | 32
    # an ADC at its rail may hide the force; "samples lost before" does not
    assert FORCE.unusable_flags == 2


def test_batch_qos_is_reliable_keep_last_with_depth_of_at_least_100():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    qos = contract.rclpy_qos(contract.BATCH_QOS)
    assert qos.reliability == ReliabilityPolicy.RELIABLE
    assert qos.history == HistoryPolicy.KEEP_LAST
    assert qos.depth >= 100
    assert qos.durability == DurabilityPolicy.VOLATILE


def test_condition_qos_is_transient_local_so_late_nodes_get_it():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    qos = contract.rclpy_qos(contract.CONDITION_QOS)
    assert qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.reliability == ReliabilityPolicy.RELIABLE


# -- batches: round trips ---------------------------------------------------------


def test_rclpy_batch_has_the_design_layout():
    msg = ENCODER.to_rclpy(encoder_table(n=80))
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [
        ("sample", 80, 320),
        ("index,stamp_s,position_m,flags", 4, 4),
    ]
    assert msg.layout.data_offset == 0
    assert len(msg.data) == 320


def test_rclpy_batch_round_trip_keeps_every_value():
    table = encoder_table()
    back = ENCODER.from_msg(ENCODER.to_rclpy(table))
    assert back.shape == table.shape
    assert np.array_equal(back, table)


def test_rclpy_batch_survives_cdr_serialisation():
    table = encoder_table()
    wire = serialize_message(ENCODER.to_rclpy(table))
    assert np.array_equal(ENCODER.from_msg(deserialize_message(wire, Float64MultiArray)), table)


def test_rosbags_batch_round_trip_through_cdr_keeps_every_value():
    table = encoder_table()
    msg = ENCODER.to_rosbags(table, TYPESTORE)
    wire = TYPESTORE.serialize_cdr(msg, MSGTYPE)
    back = ENCODER.from_msg(TYPESTORE.deserialize_cdr(wire, MSGTYPE))
    assert np.array_equal(back, table)


def test_rclpy_and_rosbags_batches_read_each_other_from_the_wire():
    table = encoder_table()
    from_rclpy = bytes(serialize_message(ENCODER.to_rclpy(table)))
    from_rosbags = bytes(TYPESTORE.serialize_cdr(ENCODER.to_rosbags(table, TYPESTORE), MSGTYPE))
    # Same CDR size (alignment padding bytes may differ in content).
    assert len(from_rclpy) == len(from_rosbags)
    assert np.array_equal(ENCODER.from_msg(TYPESTORE.deserialize_cdr(from_rclpy, MSGTYPE)), table)
    assert np.array_equal(
        ENCODER.from_msg(deserialize_message(from_rosbags, Float64MultiArray)), table
    )


def test_empty_batch_round_trips():
    empty = np.empty((0, 4))
    back = FORCE.from_msg(FORCE.to_rclpy(empty))
    assert back.shape == (0, 4)


def test_nan_value_is_allowed_in_a_flagged_sample():
    table = encoder_table(n=5)
    table[2, 2] = math.nan
    table[2, 3] = float(EncoderFlag.PARITY_ERROR)
    back = ENCODER.from_msg(ENCODER.to_rclpy(table))
    assert math.isnan(back[2, 2])
    assert np.array_equal(np.delete(back, 2, axis=0), np.delete(table, 2, axis=0))


def test_work_loop_round_trips():
    loop = np.column_stack([np.linspace(0.0, 0.02, 50), np.linspace(0.0, 25.0, 50)])
    msg = WORK_LOOP.to_rclpy(loop)
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [
        ("sample", 50, 100),
        ("compression_m,force_n", 2, 2),
    ]
    assert np.array_equal(WORK_LOOP.from_msg(msg), loop)


# -- batches: malformed input is an error that says what is wrong ----------------


def good_msg(n: int = 10) -> Float64MultiArray:
    return ENCODER.to_rclpy(encoder_table(n=n))


def test_flat_array_is_not_reshaped_into_a_batch():
    with pytest.raises(BatchError, match=r"shape \(40,\), expected \(N, 4\)"):
        ENCODER.to_rclpy(encoder_table(n=10).reshape(-1))


def test_table_with_wrong_column_count_is_refused():
    with pytest.raises(BatchError, match=r"shape \(10, 3\)"):
        ENCODER.to_rclpy(encoder_table(n=10)[:, :3])


def test_one_dimension_layout_is_refused():
    msg = good_msg()
    msg.layout.dim = msg.layout.dim[:1]
    with pytest.raises(BatchError, match="1 dimension"):
        ENCODER.from_msg(msg)


def test_wrong_row_label_is_refused():
    msg = good_msg()
    msg.layout.dim[0].label = "rows"
    with pytest.raises(BatchError, match="dim\\[0\\] is labelled 'rows', expected 'sample'"):
        ENCODER.from_msg(msg)


def test_force_batch_on_the_encoder_topic_is_refused_by_its_labels():
    msg = FORCE.to_rclpy(encoder_table(n=10) * [1, 1, 1, 0])
    with pytest.raises(BatchError, match="columns are labelled 'index,stamp_s,force_n,flags'"):
        ENCODER.from_msg(msg)


def test_wrong_column_size_is_refused():
    msg = good_msg()
    msg.layout.dim[1].size = 5
    with pytest.raises(BatchError, match="dim\\[1\\] has size 5"):
        ENCODER.from_msg(msg)


def test_wrong_row_stride_is_refused():
    msg = good_msg(n=10)
    msg.layout.dim[0].stride = 10
    with pytest.raises(BatchError, match="stride 10, expected stride 4 \\* 10 = 40"):
        ENCODER.from_msg(msg)


@pytest.mark.parametrize("extra", [-1, 1, 4])
def test_data_length_not_matching_the_layout_is_refused(extra):
    msg = good_msg(n=10)
    values = list(msg.data)
    msg.data = values[:extra] if extra < 0 else values + [0.0] * extra
    with pytest.raises(
        BatchError, match=f"data holds {40 + extra} values, but the layout says 10 x 4 = 40"
    ):
        ENCODER.from_msg(msg)


def test_rows_that_do_not_match_the_size_are_refused_even_when_length_fits():
    # 40 values, but the layout claims 8 rows: never silently reshaped.
    msg = good_msg(n=10)
    msg.layout.dim[0].size = 8
    msg.layout.dim[0].stride = 32
    with pytest.raises(BatchError, match="data holds 40 values"):
        ENCODER.from_msg(msg)


def test_nonzero_data_offset_is_refused():
    msg = good_msg()
    msg.layout.data_offset = 4
    with pytest.raises(BatchError, match="data_offset is 4"):
        ENCODER.from_msg(msg)


@pytest.mark.parametrize(
    ("col", "value", "pattern"),
    [
        (0, math.nan, "row 3: index is nan, expected a finite number"),
        (0, math.inf, "row 3: index is inf"),
        (1, math.nan, "row 3: stamp_s is nan"),
        (1, -math.inf, "row 3: stamp_s is -inf"),
        (3, math.nan, "row 3: flags is nan"),
        (0, 1003.5, "row 3: index is 1003.5, expected a whole-number sample index"),
        (0, -1.0, "row 3: index is -1.0"),
        (3, 0.5, "row 3: flags is 0.5, expected a whole-number flag field"),
        (3, 128.0, "row 3: flags 128 has bits 0x80 that are not EncoderFlag bits"),
        (2, math.nan, "row 3: position_m is nan in a sample flagged good"),
    ],
)
def test_bad_values_in_a_batch_are_refused_with_row_and_column(col, value, pattern):
    msg = good_msg()
    data = list(msg.data)
    data[3 * 4 + col] = value
    msg.data = data
    with pytest.raises(BatchError, match=pattern.replace("(", r"\(").replace(")", r"\)")):
        ENCODER.from_msg(msg)


def test_bad_values_are_refused_when_publishing_too():
    table = encoder_table(n=10)
    table[4, 1] = math.nan
    with pytest.raises(BatchError, match="row 4: stamp_s is nan"):
        ENCODER.to_rclpy(table)
    with pytest.raises(BatchError, match="row 4: stamp_s is nan"):
        ENCODER.to_rosbags(table, TYPESTORE)


def test_force_flags_outside_the_force_bits_are_refused():
    table = encoder_table(n=4)
    table[:, 3] = 0.0
    table[1, 3] = float(EncoderFlag.LATE)  # an encoder bit, not a force bit
    with pytest.raises(BatchError, match="not ForceFlag bits"):
        FORCE.to_rclpy(table)


def test_work_loop_with_non_finite_value_is_refused():
    loop = np.ones((5, 2))
    loop[2, 1] = math.nan
    with pytest.raises(BatchError, match="row 2: force_n is nan"):
        WORK_LOOP.to_rclpy(loop)


def test_message_of_another_type_is_refused():
    with pytest.raises(BatchError, match="not a Float64MultiArray"):
        ENCODER.from_msg(MultiArrayDimension())


# -- condition ----------------------------------------------------------------------

GOOD = {
    "setup": "hydraulic_1214H",
    "orifice": "2",
    "drop": "free",
    "height_m": 0.14,
    "mass_kg": 0.408,
}


def test_condition_parses_and_round_trips():
    condition = parse_condition(json.dumps(GOOD))
    assert condition == Condition(
        setup="hydraulic_1214H", orifice="2", drop="free", height_m=0.14, mass_kg=0.408
    )
    assert parse_condition(condition.to_json()) == condition
    assert json.loads(condition.to_json()) == GOOD


def test_slow_drop_needs_no_height_and_no_orifice():
    condition = parse_condition('{"setup": "spring_only", "drop": "slow", "mass_kg": 0.408}')
    assert condition.height_m is None
    assert condition.orifice is None


def test_numeric_orifice_is_kept_as_text():
    assert parse_condition(json.dumps({**GOOD, "orifice": 3})).orifice == "3"


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("setup=spring_only", "not valid JSON"),
        ("", "not valid JSON"),
        ('["spring_only"]', "must be a JSON object, got list"),
        (json.dumps({k: v for k, v in GOOD.items() if k != "setup"}), "misses key.*'setup'"),
        (json.dumps({k: v for k, v in GOOD.items() if k != "mass_kg"}), "misses key.*'mass_kg'"),
        (json.dumps({**GOOD, "height": 0.14}), "unknown key.*'height'"),
        (json.dumps({**GOOD, "drop": "fast"}), "drop must be one of 'free', 'slow', got 'fast'"),
        (json.dumps({**GOOD, "setup": ""}), "setup must be a non-empty string"),
        (json.dumps({**GOOD, "setup": 3}), "setup must be a non-empty string"),
        (json.dumps({**GOOD, "mass_kg": 0}), "mass_kg must be > 0"),
        (json.dumps({**GOOD, "mass_kg": "0.4"}), "mass_kg must be a number"),
        (json.dumps({**GOOD, "mass_kg": True}), "mass_kg must be a number"),
        (
            '{"setup": "a", "drop": "free", "height_m": NaN, "mass_kg": 1}',
            "height_m must be finite",
        ),
        (json.dumps({**GOOD, "height_m": -0.01}), "height_m must be >= 0"),
        (
            json.dumps({k: v for k, v in GOOD.items() if k != "height_m"}),
            "a free drop needs height_m",
        ),
        (json.dumps({**GOOD, "orifice": [1]}), "orifice must be a string, a number or null"),
    ],
)
def test_bad_condition_is_refused_with_a_reason(text, pattern):
    with pytest.raises(ConditionError, match=pattern):
        parse_condition(text)


@pytest.mark.parametrize(
    ("column", "value", "why"),
    [
        (contract.INDEX, -1.0, "negative index"),
        (contract.INDEX, 2.5, "fractional index"),
        (contract.INDEX, 2.0**53, "index past float64's integers"),
        (contract.INDEX, math.nan, "NaN index"),
        (contract.STAMP, math.inf, "infinite stamp"),
        (contract.FLAGS, 0.5, "fractional flags"),
        (contract.FLAGS, -1.0, "negative flags"),
        (contract.FLAGS, float(1 << 20), "unknown flag bit"),
        (contract.FLAGS, math.nan, "NaN flags"),
        (contract.VALUE, math.nan, "NaN value in an unflagged sample"),
    ],
)
@pytest.mark.parametrize("row", [0, 37, 79])
def test_a_batch_with_one_bad_field_anywhere_is_refused(column, value, why, row):
    # each defect by the rules of BatchStream, in any row of a full-size batch
    table = encoder_table(n=80)
    table[row, contract.FLAGS] = 0.0  # an unflagged sample, then its defect
    table[row, column] = value
    with pytest.raises(BatchError):
        ENCODER.check(table)


def test_a_batch_at_the_edges_of_the_rules_is_taken():
    table = encoder_table(n=80)
    table[-1, contract.INDEX] = 2.0**53 - 1  # the largest exact index
    table[5, contract.FLAGS] = float(int(EncoderFlag.PARITY_ERROR) | int(EncoderFlag.LATE))
    table[5, contract.VALUE] = math.nan  # allowed: the sample is flagged
    assert ENCODER.check(table) is not None


def test_stamp_parts_keep_the_nanoseconds_within_their_range():
    stamp_parts = contract.stamp_parts
    assert stamp_parts(3.25) == (3, 250_000_000)
    assert stamp_parts(12.999_999_999_9) == (12, 999_999_999)
    sec, nanosec = stamp_parts(1_797_539_714.350355)
    assert sec == 1_797_539_714 and abs(nanosec - 350_355_000) < 300  # the float's spacing
