"""Property-based tests at the input boundaries: whatever comes in is taken or refused in one line.

Hypothesis generates what a user or a damaged file could give: command
lines, condition JSON, batch tables and their serialised bytes, bag files
cut or overwritten anywhere. Each boundary either takes the input (and then
it is within the contract) or refuses it with its own error and a message;
no other exception comes out. (The node parameters are in
test_node_parameters.py, the serial bytes in test_force_parser_fuzz.py.)
"""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from rclpy.serialization import serialize_message

from legdrop_analysis.analyze import build_parser as analyze_parser
from legdrop_daq.bag.play import parse_args as play_args
from legdrop_daq.bag.record import parse_args as record_args
from legdrop_daq.bag.salvage import SalvagedBag, SalvageError
from legdrop_daq.contract import (
    DROP_MODES,
    ENCODER,
    FORCE,
    BatchError,
    Condition,
    ConditionError,
    parse_condition,
)

# -- command lines -------------------------------------------------------------

TOKENS = st.sampled_from(
    ["--duration", "--rate", "--delay", "--nice", "--storage", "--trials", "--height",
     "--start", "--preset", "--encoder-span", "--mass-kg", "--force-lag-s", "--mode",
     "-5", "0", "1", "1e11", "nan", "inf", "-inf", "abc", "", "mcap", "free", "study",
     "0.14", "--", "-x", "bag"]
)  # fmt: skip
ARGV = st.lists(st.one_of(TOKENS, st.text(max_size=6)), max_size=8)
FIXTURES = [HealthCheck.function_scoped_fixture]


def _one_line_exit_2(parse, argv, capsys):
    """parse(argv) either returns, or exits 2 with one line on stderr."""
    try:
        parse(argv)
    except SystemExit as exc:
        assert exc.code in (0, 2)  # 0: --help
        if exc.code == 2:
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and "error:" in err[0], err
        return False
    return True


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(argv=ARGV)
def test_legdrop_record_and_play_take_or_refuse_any_command_line(capsys, argv):
    if _one_line_exit_2(lambda a: record_args(["legdrop-record", *a]), argv, capsys):
        options = record_args(["legdrop-record", *argv])
        assert math.isfinite(options.duration) and options.duration >= 0
        assert -20 <= options.nice <= 19
    if _one_line_exit_2(lambda a: play_args(["legdrop-play", *a]), argv, capsys):
        options = play_args(["legdrop-play", *argv])
        assert math.isfinite(options.rate) and options.rate > 0
        assert math.isfinite(options.delay) and options.delay >= 0


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(argv=ARGV)
def test_legdrop_analyze_takes_or_refuses_any_command_line(capsys, argv):
    parser = analyze_parser()
    if _one_line_exit_2(parser.parse_args, argv, capsys):
        options = parser.parse_args(argv)
        assert options.mode in ("", *DROP_MODES)
        assert options.encoder_span is None or options.encoder_span >= 1
        assert options.mass_kg is None or (math.isfinite(options.mass_kg) and options.mass_kg > 0)
        assert math.isfinite(options.force_lag_s)


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(argv=ARGV)
def test_legdrop_sim_bag_takes_or_refuses_any_command_line(capsys, argv, tmp_path):
    from legdrop_sim.cli import UsageError, _parser

    try:
        options = _parser().parse_args(["bag", str(tmp_path / "b"), *argv])
    except UsageError as exc:
        assert str(exc)
        return
    except SystemExit as exc:  # --help
        assert exc.code == 0
        return
    if options.start is not None:
        assert 0 <= options.start <= 9.2e9  # nanoseconds fit rosbag2's time
    assert options.trials is None or options.trials >= 1


# -- condition JSON ----------------------------------------------------------

SCALARS = st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=10)
JSON = st.recursive(
    SCALARS,
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=8,
)
NUMBERS = st.one_of(st.floats(), st.integers(), JSON)
CONDITION_LIKE = st.fixed_dictionaries(
    {
        "setup": st.one_of(st.text(max_size=10), JSON),
        "drop": st.one_of(st.sampled_from(DROP_MODES), JSON),
        "mass_kg": NUMBERS,
    },
    optional={"height_m": st.one_of(NUMBERS, st.none()), "orifice": st.one_of(SCALARS, JSON)},
)


@settings(max_examples=400, deadline=None)
@given(value=st.one_of(JSON, CONDITION_LIKE), raw=st.booleans())
def test_a_condition_is_valid_or_refused_with_a_reason(value, raw):
    text = json.dumps(value) if not raw else str(value)
    try:
        condition = parse_condition(text)
    except ConditionError as exc:
        assert str(exc).startswith("condition")
        return
    assert condition.setup.strip() == condition.setup and condition.setup
    assert condition.drop in DROP_MODES
    assert math.isfinite(condition.mass_kg) and condition.mass_kg > 0
    if condition.drop == "free":
        assert condition.height_m is not None
    assert parse_condition(condition.to_json()) == condition  # it reads back as itself


@settings(max_examples=200, deadline=None)
@given(
    setup=st.text(min_size=1, max_size=12).filter(lambda s: s.strip() == s and s),
    drop=st.sampled_from(DROP_MODES),
    mass=st.floats(1e-3, 100.0),
    height=st.one_of(st.none(), st.floats(0.0, 2.0)),
)
def test_a_condition_reads_back_from_its_json(setup, drop, mass, height):
    try:
        condition = Condition(setup=setup, drop=drop, mass_kg=mass, height_m=height)
    except ConditionError:
        assert drop == "free" and height is None
        return
    assert parse_condition(condition.to_json()) == condition


# -- batches -----------------------------------------------------------------

TABLES = hnp.arrays(
    np.float64,
    st.tuples(st.integers(0, 12), st.integers(1, 6)),
    elements=st.floats(allow_nan=True, allow_infinity=True, width=64),
)


@settings(max_examples=300, deadline=None)
@given(table=TABLES, stream=st.sampled_from([ENCODER, FORCE]))
def test_a_batch_is_within_the_contract_or_refused_with_a_batch_error(table, stream):
    try:
        checked = stream.check(table)
    except BatchError as exc:
        assert stream.where in str(exc)
        return
    assert checked.shape[1] == 4
    index, flags, value = checked[:, 0], checked[:, 3], checked[:, 2]
    assert np.all(index == np.floor(index)) and np.all(index >= 0)
    assert np.all(flags == np.floor(flags)) and np.all(flags >= 0)
    assert np.all(np.isfinite(value) | (flags != 0))
    # what goes out on the wire comes back the same, from the message and from its bytes
    msg = stream.to_rclpy(checked)
    assert np.array_equal(stream.from_msg(msg), checked, equal_nan=True)
    assert np.array_equal(stream.from_cdr(serialize_message(msg)), checked, equal_nan=True)


@settings(max_examples=400, deadline=None)
@given(
    data=st.binary(max_size=200),
    cut=st.integers(0, 2700),
    flips=st.lists(st.integers(0, 2700), max_size=4),
)
def test_serialised_batch_bytes_give_a_table_or_a_batch_error(data, cut, flips):
    table = np.zeros((80, 4))
    table[:, 0] = np.arange(80)
    good = bytearray(serialize_message(ENCODER.to_rclpy(table)))
    for f in flips:
        if f < len(good):
            good[f] ^= 0xFF
    for candidate in (data, bytes(good[:cut]), bytes(good)):
        try:
            out = ENCODER.from_cdr(candidate)
        except BatchError:
            continue
        assert out.ndim == 2 and out.shape[1] == 4


# -- bags --------------------------------------------------------------------


@pytest.fixture(scope="module", params=["mcap", "sqlite3"])
def small_bag(request, tmp_path_factory):
    from legdrop_daq.bag.files import BagWriter, typestore

    path = tmp_path_factory.mktemp("bag") / "bag"
    ts = typestore()
    with BagWriter(path, request.param) as bag:
        for k in range(40):
            table = np.zeros((80, 4))
            table[:, 0] = np.arange(80 * k, 80 * (k + 1))
            bag.write(ENCODER.topic, 1_000_000_000 + k * 10_000_000, ENCODER.to_rosbags(table, ts))
    (data,) = [p for p in path.iterdir() if p.suffix in (".mcap", ".db3")]
    return path, data.name, data.read_bytes()


@settings(max_examples=120, deadline=None, suppress_health_check=list(HealthCheck))
@given(cut=st.floats(0.0, 1.0), garbage=st.binary(max_size=64), at=st.floats(0.0, 1.0))
def test_a_bag_cut_or_overwritten_anywhere_is_read_as_far_as_it_goes(
    small_bag, tmp_path, cut, garbage, at
):
    _, name, data = small_bag
    damaged = bytearray(data[: int(len(data) * cut)])
    pos = int(len(damaged) * at)
    damaged[pos : pos + len(garbage)] = garbage
    folder = tmp_path / "damaged"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir()
    (folder / name).write_bytes(bytes(damaged))
    try:
        bag = SalvagedBag(folder)
    except SalvageError:
        return
    messages = list(bag.messages())
    assert len(messages) == bag.message_count <= 40
    for _, stamp, raw in messages:
        assert stamp >= 1_000_000_000 or bag.damage  # stamps as written unless damaged
        try:
            ENCODER.from_cdr(raw)
        except BatchError:
            assert bag.damage is not None or garbage  # only damage makes a batch unreadable
    assert isinstance(bag.report(), str) and "\n" not in bag.report()
