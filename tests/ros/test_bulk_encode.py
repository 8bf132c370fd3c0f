"""Bulk serialisation gives exactly the bytes rosbags gives, message by message."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tactile_data.ros.bulk_encode import float_image_template, joint_state_template, taxel_array_template
from tactile_data.ros.typestore import typestore

names = st.text(st.characters(codec="utf-8", exclude_characters="\0"), max_size=12)
times = st.lists(st.integers(0, 2**31 * 10**9 - 1), min_size=1, max_size=4)  # int32 seconds, as ROS 2


def header(t_ns: int, frame_id: str):  # noqa: ANN201
    types = typestore().types
    stamp = types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)


@settings(deadline=None)
@given(frame_id=names, joints=st.lists(names, max_size=9), t_ns=times, seed=st.integers(0, 2**31))
def test_joint_states(frame_id, joints, t_ns, seed):
    rng = np.random.default_rng(seed)
    shape = (len(t_ns), len(joints))
    arrays = {f: rng.normal(size=shape) for f in ("position", "velocity", "effort")}
    arrays["velocity"][rng.random(shape) < 0.3] = np.nan
    bulk = joint_state_template(frame_id, joints).fill(np.array(t_ns), arrays)
    store = typestore()
    for i, t in enumerate(t_ns):
        msg = store.types["sensor_msgs/msg/JointState"](
            header=header(t, frame_id), name=joints, **{f: a[i] for f, a in arrays.items()})
        assert bulk[i] == bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


@settings(deadline=None)
@given(frame_id=names, pads=st.lists(st.tuples(names, st.integers(0, 9), st.integers(0, 9), st.integers(0, 30)),
                                     max_size=5), t_ns=times, seed=st.integers(0, 2**31))
def test_taxel_arrays(frame_id, pads, t_ns, seed):
    rng = np.random.default_rng(seed)
    values = [rng.normal(size=(len(t_ns), n)).astype(np.float32) for *_, n in pads]
    bulk = taxel_array_template(frame_id, pads).fill(np.array(t_ns), {f"values{k}": v for k, v in enumerate(values)})
    store = typestore()
    types = store.types
    for i, t in enumerate(t_ns):
        msg = types["tactile_msgs/msg/TaxelArray"](header=header(t, frame_id), pads=[
            types["tactile_msgs/msg/TaxelPad"](name=n, rows=r, cols=c, values=values[k][i])
            for k, (n, r, c, _) in enumerate(pads)])
        assert bulk[i] == bytes(store.serialize_cdr(msg, "tactile_msgs/msg/TaxelArray"))


@settings(deadline=None)
@given(frame_id=names, rows=st.integers(0, 9), cols=st.integers(0, 9), t_ns=times, seed=st.integers(0, 2**31))
def test_float_images(frame_id, rows, cols, t_ns, seed):
    pixels = np.random.default_rng(seed).normal(size=(len(t_ns), rows * cols)).astype(np.float32)
    pixels[:, ::3] = np.nan  # cells a pad lacks
    bulk = float_image_template(frame_id, rows, cols).fill(np.array(t_ns), {"pixels": pixels})
    store = typestore()
    for i, t in enumerate(t_ns):
        msg = store.types["sensor_msgs/msg/Image"](
            header=header(t, frame_id), height=rows, width=cols, encoding="32FC1", is_bigendian=0, step=4 * cols,
            data=pixels[i].view(np.uint8))
        assert bulk[i] == bytes(store.serialize_cdr(msg, "sensor_msgs/msg/Image"))
