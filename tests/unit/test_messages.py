"""The message codec: every message round-trips; garbage raises only MessageError."""

from __future__ import annotations

import contextlib
import math
import random

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bench._examples import typical
from shared import messages as M
from shared.messages import REGISTRY, SCHEMA_VERSION, MessageError, decode_any


def strategy_for(conv) -> st.SearchStrategy:
    """A hypothesis strategy of valid values for one field converter of the codec."""
    if isinstance(conv, M._Float):
        return st.floats(min_value=conv.lo, max_value=conv.hi, allow_nan=False, allow_infinity=False)
    if isinstance(conv, M._Int):
        return st.integers(min_value=max(conv.lo, -(2**63)), max_value=min(conv.hi, 2**63 - 1))
    if isinstance(conv, M._Bool):
        return st.booleans()
    if isinstance(conv, M._Str):
        if conv.choices:
            return st.sampled_from(conv.choices)
        return st.text(max_size=min(conv.maxlen, 40))
    if isinstance(conv, M._Bytes):
        return st.binary(max_size=64)
    if isinstance(conv, M._Optional):
        return st.none() | strategy_for(conv.inner)
    if isinstance(conv, M._Tuple):
        if conv.variable:
            return st.lists(strategy_for(conv.items[0]), max_size=5).map(tuple)
        return st.tuples(*(strategy_for(c) for c in conv.items))
    if isinstance(conv, M._Record):
        return message_strategy(conv.cls)
    raise TypeError(conv)


def message_strategy(cls) -> st.SearchStrategy:
    return st.builds(cls, **{name: strategy_for(conv) for name, conv in cls._spec})


ALL = sorted(REGISTRY.items())


@pytest.mark.parametrize("kind,cls", ALL, ids=[k for k, _ in ALL])
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_every_message_round_trips(kind, cls, data):
    msg = data.draw(message_strategy(cls))
    payload = msg.encode()
    assert cls.decode(payload) == msg
    assert decode_any(payload) == msg


def test_required_message_types_exist():
    for name in ("Telemetry", "Command", "Pose", "Status", "Detection", "DetectionAck", "Task", "MapUpdate",
                 "MapSnapshot", "PathMsg"):
        assert hasattr(M, name)


def _mutate(rng: random.Random, payload: bytes) -> bytes:
    b = bytearray(payload)
    for _ in range(rng.randint(1, 4)):
        op = rng.random()
        if op < 0.4 and b:
            b[rng.randrange(len(b))] = rng.randrange(256)
        elif op < 0.6 and b:
            del b[rng.randrange(len(b))]
        elif op < 0.8:
            b.insert(rng.randrange(len(b) + 1), rng.randrange(256))
        else:
            b = b[: rng.randrange(len(b) + 1)]
    return bytes(b)


def _structured_garbage(rng: random.Random, cls) -> bytes:
    """Well-formed msgpack of the right shape with one field replaced by a wrong type or value."""
    valid = msgpack.unpackb(cls.decode(_example(cls).encode()).encode())
    fields = valid[2]
    if fields:
        i = rng.randrange(len(fields))
        fields[i] = rng.choice([None, "x", -1, 2**64 - 1, math.nan, math.inf, [], {}, b"\x00", True, 1e300, [1, "a"]])
    if rng.random() < 0.1:
        valid[0] = rng.choice([0, 2, "1", None])
    if rng.random() < 0.1:
        valid[1] = rng.choice(["nope", 1, None])
    return msgpack.packb(valid)


def _example(cls, rng: random.Random | None = None):
    return typical(cls, rng)


def test_ten_thousand_garbage_payloads_raise_only_message_error():
    rng = random.Random(1234)
    examples = {cls: [_example(cls, rng).encode() for _ in range(5)] for _, cls in ALL}
    classes = [cls for _, cls in ALL]
    raised = 0
    for n in range(10_000):
        cls = classes[n % len(classes)]
        r = rng.random()
        if r < 0.3:
            payload = bytes(rng.randrange(256) for _ in range(rng.randint(0, 80)))
        elif r < 0.7:
            payload = _mutate(rng, rng.choice(examples[cls]))
        else:
            payload = _structured_garbage(rng, cls)
        try:
            cls.decode(payload)
        except MessageError as e:
            raised += 1
            assert str(e).startswith(cls.__name__)
        with contextlib.suppress(MessageError):
            decode_any(payload)
    assert raised > 5000  # most garbage is refused (some mutations stay valid by chance)


def _outcome(decode, payload):
    try:
        return "ok", decode(payload)
    except MessageError as e:
        return "error", str(e)


def test_the_compiled_codec_decides_as_the_converters_do():
    """shared/messages.py compiles each message's codec (`_fast_codec`); on valid messages and 10,000 garbage
    payloads its decoding gives what the per-field converters give (the same message, or the same error), and
    its encoding the same bytes."""
    rng = random.Random(99)
    classes = [cls for _, cls in ALL]

    examples = {cls: [_example(cls, rng) for _ in range(5)] for cls in classes}
    agreed = fast = 0
    for n in range(10_000):
        cls = classes[n % len(classes)]
        msg = rng.choice(examples[cls])
        assert msg.encode() == msgpack.packb([SCHEMA_VERSION, cls.KIND, M._slow_to_wire(msg)], use_bin_type=True)
        r = rng.random()
        if r < 0.2:
            payload = msg.encode()
        elif r < 0.7:
            payload = _mutate(rng, msg.encode())
        else:
            payload = _structured_garbage(rng, cls)
        try:
            obj = msgpack.unpackb(payload, raw=False, strict_map_key=True, use_list=True)
        except Exception:
            continue
        if not (isinstance(obj, list) and len(obj) == 3 and obj[0] == SCHEMA_VERSION and obj[1] == cls.KIND):
            continue
        values = obj[2]
        got = _outcome(cls.decode, payload)
        want = _outcome(lambda _p, cls=cls, values=values: M._slow_from_wire(cls, values, cls.__name__), payload)
        assert got == want, (cls.__name__, values)
        agreed += 1
        fast += type(values) is list and len(values) == len(cls._spec) and got[0] == "ok"
    assert agreed > 3000 and fast > 1000


def test_error_names_message_field_and_problem():
    payload = msgpack.packb([SCHEMA_VERSION, "command", ["r1", 3, math.nan, 0.0]])
    with pytest.raises(MessageError) as e:
        M.Command.decode(payload)
    assert e.value.message == "Command" and e.value.field == "u_mps" and "finite" in e.value.problem
    with pytest.raises(MessageError, match="unknown schema version"):
        M.Command.decode(msgpack.packb([99, "command", ["r1", 3, 0.0, 0.0]]))
    with pytest.raises(MessageError, match="unknown value 'flying'"):
        M.Status.decode(msgpack.packb([SCHEMA_VERSION, "status", ["r1", 0.0, "flying", "", "none", 0.0, True, 0, 0, ""]]))
    with pytest.raises(MessageError, match="out of range"):
        M.Command.decode(msgpack.packb([SCHEMA_VERSION, "command", ["r1", 3, 1e9, 0.0]]))
