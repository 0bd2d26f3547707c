"""msgpack-numpy codec, observation mappings and resize-with-pad (no sockets)."""
import msgpack
import numpy as np
import pytest

from deva_bench.errors import DevaError, UsageError
from deva_bench.policy.remote import codec
from deva_bench.policy.remote.errors import FrameError, RemotePolicyError
from deva_bench.policy.remote.image import resize_with_pad
from deva_bench.policy.remote.mapping import ObservationMapping, resolve_mapping


def test_roundtrip_keeps_dtype_shape_and_values():
    rng = np.random.default_rng(0)
    msg = {"img": rng.integers(0, 256, (4, 5, 3), dtype=np.uint8), "state": rng.standard_normal(8),
           "f32": np.arange(6, dtype=np.float32).reshape(2, 3).T,  # non-contiguous
           "scalar": np.float32(1.5), "b": np.array([True, False]), "nested": {"x": [np.int64(3), "s"]},
           "prompt": "pick up", "empty": np.zeros((0, 7), np.float32)}
    out = codec.unpackb(codec.packb(msg))
    for k in ("img", "state", "f32", "b", "empty"):
        assert out[k].dtype == msg[k].dtype and out[k].shape == msg[k].shape
        np.testing.assert_array_equal(out[k], msg[k])
    assert out["scalar"] == np.float32(1.5) and out["scalar"].dtype == np.float32
    assert out["nested"]["x"][0] == 3 and out["nested"]["x"][1] == "s" and out["prompt"] == "pick up"


def test_array_layout_is_openpis():
    raw = msgpack.unpackb(codec.packb({"a": np.arange(3, dtype="<f4")}))
    entry = raw["a"]
    assert entry[b"__ndarray__"] is True and entry[b"dtype"] == "<f4" and entry[b"shape"] == [3]
    assert entry[b"data"] == np.arange(3, dtype="<f4").tobytes()


def test_str_keys_are_accepted_too():
    frame = msgpack.packb({"__ndarray__": True, "data": b"\x01\x02", "dtype": "|u1", "shape": [2]})
    np.testing.assert_array_equal(codec.unpackb(frame), [1, 2])


@pytest.mark.parametrize("frame, words", [
    (b"\xc1\xc1\xc1", "not msgpack"),
    ("text", "binary"),
    (msgpack.packb({b"__ndarray__": True, b"data": b"", b"dtype": "|O", b"shape": [0]}), "unsupported dtype"),
    (msgpack.packb({b"__ndarray__": True, b"data": b"", b"dtype": "[('a','<f4')]", b"shape": [0]}), "dtype"),
    (msgpack.packb({b"__ndarray__": True, b"data": b"x" * 10, b"dtype": "|u1", b"shape": [3, 3]}), "needs 9 bytes"),
    (msgpack.packb({b"__ndarray__": True, b"data": b"x", b"dtype": "|u1", b"shape": [-1]}), "shape"),
    (msgpack.packb({b"__ndarray__": True, b"data": b"x", b"dtype": "nope", b"shape": [1]}), "unknown dtype"),
    (msgpack.packb({b"__ndarray__": True, b"dtype": "|u1", b"shape": [1]}), "without 'data'"),
])
def test_bad_frames_are_frame_errors(frame, words):
    with pytest.raises(FrameError, match=words):
        codec.unpackb(frame)


def test_encoding_refuses_object_arrays_and_unknown_types():
    with pytest.raises(TypeError, match="dtype object"):
        codec.packb({"a": np.array([object()])})
    with pytest.raises(TypeError, match="set"):
        codec.packb({"a": {1, 2}})


def test_errors_are_deva_errors():
    assert issubclass(RemotePolicyError, DevaError) and issubclass(FrameError, RemotePolicyError)


def test_resize_with_pad_shapes_and_padding():
    rng = np.random.default_rng(1)
    square = rng.integers(0, 256, (256, 256, 3), dtype=np.uint8)
    out = resize_with_pad(square, 224, 224)
    assert out.shape == (224, 224, 3) and out.dtype == np.uint8
    wide = rng.integers(1, 256, (100, 200, 3), dtype=np.uint8)
    out = resize_with_pad(wide, 224, 224)  # scaled to 112x224, centered: 56 black rows above and below
    assert out.shape == (224, 224, 3)
    assert not out[:56].any() and not out[-56:].any() and out[56:168].all()
    assert resize_with_pad(out, 224, 224) is out  # already the right size
    batch = resize_with_pad(np.stack([square, square]), 64, 64)
    assert batch.shape == (2, 64, 64, 3)
    np.testing.assert_array_equal(batch[0], resize_with_pad(square, 64, 64))


OPENPI_LIBERO = {"observation/image": {"from": "images.agentview", "resize_with_pad": [224, 224]},
                 "observation/wrist_image": {"from": "images.robot0_eye_in_hand", "resize_with_pad": [224, 224]},
                 "observation/state": {"from": "state"}, "prompt": "instruction"}


def _obs():
    rng = np.random.default_rng(2)
    return {"images": {"agentview": rng.integers(0, 256, (256, 256, 3), dtype=np.uint8),
                       "robot0_eye_in_hand": rng.integers(0, 256, (256, 256, 3), dtype=np.uint8)},
            "state": rng.standard_normal(8), "instruction": "put the bowl on the plate"}


def test_openpi_libero_mapping_from_the_policy_file_matches_the_inline_one():
    m = resolve_mapping("openpi_libero")
    wire = m.encode(_obs())
    assert sorted(wire) == sorted(OPENPI_LIBERO)
    assert wire["observation/image"].shape == (224, 224, 3) and wire["observation/image"].dtype == np.uint8
    assert wire["prompt"] == "put the bowl on the plate" and wire["observation/state"].shape == (8,)
    inline = ObservationMapping.from_decl(OPENPI_LIBERO).encode(_obs())
    for k in OPENPI_LIBERO:
        np.testing.assert_array_equal(np.asarray(wire[k]), np.asarray(inline[k]))
    assert m.cameras() == ("agentview", "robot0_eye_in_hand")


def test_mapping_decodes_back_to_a_deva_observation():
    m = resolve_mapping("openpi_libero")
    back = m.decode(m.encode(_obs()))
    assert sorted(back) == ["images", "instruction", "state"]
    assert back["images"]["agentview"].shape == (224, 224, 3)
    with pytest.raises(RemotePolicyError, match="observation/state"):
        m.decode({"observation/image": 1, "observation/wrist_image": 2, "prompt": "x"})


def test_mapping_errors():
    with pytest.raises(RemotePolicyError, match="images.front"):
        ObservationMapping.from_decl({"img": "images.front"}).encode(_obs())
    with pytest.raises(UsageError, match="Valid: deva, .*openpi_libero"):
        resolve_mapping("openpi_libro")
    with pytest.raises(UsageError, match="unknown option"):
        ObservationMapping.from_decl({"img": {"from": "images.a", "resize": [1, 2]}})
    with pytest.raises(UsageError, match="resize_with_pad"):
        ObservationMapping.from_decl({"img": {"from": "images.a", "resize_with_pad": [224]}})
    assert resolve_mapping("deva").encode({"a": 1}) == {"a": 1}
    dt = ObservationMapping.from_decl({"s": {"from": "state", "dtype": "float32"}}).encode(_obs())
    assert dt["s"].dtype == np.float32


def test_limits_refuse_each_oversized_part_from_its_header():
    import struct
    from deva_bench.policy.base import PolicySpec
    from deva_bench.policy.remote.errors import FrameTooBig
    limits = codec.FrameLimits(max_bytes=2**20, max_bin_len=1000, max_str_len=100, max_array_len=10,
                               max_map_len=5, max_items=50)
    for frame, words in [
        (b"\xdd\xff\xff\xff\xff", "exceeds max_array_len"),  # 4 G entries claimed, 5 bytes sent
        (b"\xdf\xff\xff\xff\xff", "exceeds max_map_len"),
        (b"\xdb" + struct.pack(">I", 101) + b"x" * 101, "exceeds max_str_len"),
        (b"\xc6" + struct.pack(">I", 1001) + b"x" * 1001, "exceeds max_bin_len"),
        (msgpack.packb([[0] * 10] * 6), "more than 50 map/array entries"),
        (b"x" * (2**20 + 1), "exceeds this server's limit"),
    ]:
        with pytest.raises(FrameTooBig, match=words):
            codec.unpackb(frame, limits)
    with pytest.raises(FrameError, match="extension type"):
        codec.unpackb(msgpack.packb(msgpack.ExtType(3, b"")), limits)
    spec = PolicySpec(action_dim=7, cameras=("a", "b"), state_dim=5000)
    sized = codec.FrameLimits.for_spec(spec, 10 * 2**20, wire_keys=4)
    assert sized.max_bytes == sized.max_bin_len == 10 * 2**20 and sized.max_array_len == 5000
    assert sized.max_map_len == 256 + 2 + 4
    real = codec.packb(_obs())  # an honest observation passes the default limits
    assert sorted(codec.unpackb(real, codec.FrameLimits())) == ["images", "instruction", "state"]


def test_random_and_truncated_frames_only_ever_raise_frame_errors():
    rng = np.random.default_rng(3)
    real = codec.packb({**_obs(), "n": [1.5, float("nan"), {"k": None}]})
    limits = codec.FrameLimits()
    for i in range(3000):
        frame = (rng.integers(0, 256, int(rng.integers(1, 64)), dtype=np.uint8).tobytes() if i % 2
                 else real[:int(rng.integers(1, len(real)))])
        try:
            codec.unpackb(frame, limits)
        except FrameError:
            pass
