"""sensor_msgs/Image <-> numpy without cv_bridge: round trips, hand-built messages, Bayer patterns, errors."""
from __future__ import annotations

import array
import struct
import sys
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sensor_msgs.msg import Image
from std_msgs.msg import Header

from conftest import shared_data_path
from noise_shadow_ros.ros.image_conversion import (
    SUPPORTED_ENCODINGS,
    encoding_info,
    image_to_numpy,
    image_to_rgb,
    numpy_to_image,
    rgb_to_image,
)

HOST_BIG = sys.byteorder == "big"


def hand_message(encoding, height, width, step, data, is_bigendian=0):
    msg = Image()
    msg.height, msg.width, msg.encoding, msg.step, msg.is_bigendian = height, width, encoding, step, is_bigendian
    msg.data = array.array("B", bytes(data))
    return msg


def random_array(rng, dtype, shape):
    """Values over the whole range of an integer dtype; normal values of spread 1000 for floats."""
    if np.issubdtype(dtype, np.integer):
        limits = np.iinfo(dtype)
        return rng.integers(limits.min, limits.max, size=shape, dtype=dtype, endpoint=True)
    return (rng.standard_normal(shape) * 1e3).astype(dtype)


def random_pixels(rng, encoding, height, width):
    info = encoding_info(encoding)
    shape = (height, width) if info.channels == 1 else (height, width, info.channels)
    return random_array(rng, info.dtype, shape)


# ---------------------------------------------------------------------------------------------------------------
# The encoding table


def test_supported_encodings_cover_the_ros_names():
    expected = {"rgb8", "bgr8", "rgba8", "bgra8", "rgb16", "bgr16", "rgba16", "bgra16", "mono8", "mono16",
                "yuv422", "uyvy", "yuv422_yuy2", "yuyv"}
    expected |= {f"bayer_{p}{b}" for p in ("rggb", "bggr", "gbrg", "grbg") for b in (8, 16)}
    expected |= {f"{d}C{c}" for d in ("8U", "8S", "16U", "16S", "32S", "32F", "64F") for c in (1, 2, 3, 4)}
    assert set(SUPPORTED_ENCODINGS) == expected


@pytest.mark.parametrize("encoding, channels, dtype, kind", [
    ("rgb8", 3, np.uint8, "rgb"), ("bgra16", 4, np.uint16, "bgra"), ("mono16", 1, np.uint16, "mono"),
    ("bayer_gbrg8", 1, np.uint8, "bayer_gbrg"), ("yuv422", 2, np.uint8, "uyvy"), ("yuyv", 2, np.uint8, "yuyv"),
    ("8SC2", 2, np.int8, "generic"), ("16SC3", 3, np.int16, "generic"), ("32SC1", 1, np.int32, "generic"),
    ("32FC1", 1, np.float32, "generic"), ("64FC4", 4, np.float64, "generic"),
])
def test_encoding_info(encoding, channels, dtype, kind):
    info = encoding_info(encoding)
    assert (info.channels, info.dtype, info.kind) == (channels, np.dtype(dtype), kind)


# ---------------------------------------------------------------------------------------------------------------
# Hand-built messages with known pixel values


def test_bgr8_2x2_written_by_hand_reads_back_as_rgb():
    # pixels (R, G, B): (10, 20, 30) (40, 50, 60) / (70, 80, 90) (200, 100, 50); bytes in B, G, R order
    data = [30, 20, 10, 60, 50, 40,
            90, 80, 70, 50, 100, 200]
    msg = hand_message("bgr8", 2, 2, 6, data)
    raw = image_to_numpy(msg)
    assert raw.shape == (2, 2, 3) and raw.dtype == np.uint8
    assert raw[1, 1].tolist() == [50, 100, 200]
    assert image_to_rgb(msg).tolist() == [[[10, 20, 30], [40, 50, 60]], [[70, 80, 90], [200, 100, 50]]]


def test_bgra8_and_rgba8_drop_alpha():
    bgra = hand_message("bgra8", 1, 2, 8, [3, 2, 1, 255, 6, 5, 4, 0])
    assert image_to_rgb(bgra).tolist() == [[[1, 2, 3], [4, 5, 6]]]
    rgba = hand_message("rgba8", 1, 2, 8, [1, 2, 3, 255, 4, 5, 6, 0])
    assert image_to_rgb(rgba).tolist() == [[[1, 2, 3], [4, 5, 6]]]


def test_row_padding_is_skipped():
    # 2 rows of 2 rgb8 pixels (6 bytes), step 8: two padding bytes 0xEE per row
    data = [1, 2, 3, 4, 5, 6, 0xEE, 0xEE,
            7, 8, 9, 10, 11, 12, 0xEE, 0xEE]
    arr = image_to_numpy(hand_message("rgb8", 2, 2, 8, data))
    assert arr.tolist() == [[[1, 2, 3], [4, 5, 6]], [[7, 8, 9], [10, 11, 12]]]
    assert arr.strides[0] == 8


@pytest.mark.parametrize("is_bigendian", [0, 1])
def test_mono16_byte_order_written_by_hand(is_bigendian):
    values = [258, 65534, 4095]  # 0x0102, 0xFFFE, 0x0FFF
    fmt = ">" if is_bigendian else "<"
    msg = hand_message("mono16", 1, 3, 6, struct.pack(fmt + "3H", *values), is_bigendian)
    arr = image_to_numpy(msg)
    assert arr.tolist() == [values]
    assert arr.dtype.isnative and arr.dtype == np.uint16


def test_32fc1_and_16sc1_written_by_hand():
    msg = hand_message("32FC1", 1, 2, 8, struct.pack("<2f", 1.5, -2.25))
    assert image_to_numpy(msg).tolist() == [[1.5, -2.25]]
    msg = hand_message("16SC1", 2, 1, 2, struct.pack(">2h", -300, 7), is_bigendian=1)
    assert image_to_numpy(msg).tolist() == [[-300], [7]]


def test_written_message_bytes_are_in_the_requested_byte_order():
    arr = np.array([[258, 4095]], dtype=np.uint16)
    assert bytes(numpy_to_image(arr, "mono16", is_bigendian=True).data) == bytes([1, 2, 0x0F, 0xFF])
    little = numpy_to_image(arr, "mono16", is_bigendian=False)
    assert bytes(little.data) == bytes([2, 1, 0xFF, 0x0F]) and little.is_bigendian == 0
    assert numpy_to_image(arr, "mono16").is_bigendian == int(HOST_BIG)


def test_written_padding_is_zero_and_step_recorded():
    msg = numpy_to_image(np.full((2, 1, 3), 9, np.uint8), "rgb8", step=5)
    assert msg.step == 5 and msg.height == 2 and msg.width == 1
    assert bytes(msg.data) == bytes([9, 9, 9, 0, 0, 9, 9, 9, 0, 0])


def test_header_is_copied():
    header = Header(frame_id="camera_optical")
    header.stamp.sec, header.stamp.nanosec = 12, 345
    msg = numpy_to_image(np.zeros((1, 1), np.uint8), "mono8", header)
    header.frame_id = "changed later"
    assert (msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec) == ("camera_optical", 12, 345)
    assert numpy_to_image(np.zeros((1, 1), np.uint8), "mono8").header.frame_id == ""


def test_yuv422_known_colours():
    # video-range BT.601: Y=235, U=V=128 is white; Y=16 is black
    uyvy = hand_message("yuv422", 1, 2, 4, [128, 235, 128, 16])
    assert image_to_numpy(uyvy).tolist() == [[[128, 235], [128, 16]]]
    assert image_to_rgb(uyvy).tolist() == [[[255, 255, 255], [0, 0, 0]]]
    yuyv = hand_message("yuyv", 1, 2, 4, [16, 128, 235, 128])
    assert image_to_rgb(yuyv).tolist() == [[[0, 0, 0], [255, 255, 255]]]
    # (200, 100, 50) and back through RGB -> YUV 4:2:2 -> RGB, within one DN
    for encoding in ("uyvy", "yuv422_yuy2"):
        msg = rgb_to_image(np.full((2, 4, 3), (200, 100, 50), np.uint8), encoding)
        assert np.abs(image_to_rgb(msg).astype(int) - (200, 100, 50)).max() <= 1


def test_data_as_bytes_or_numpy_like_rosbags_and_mcap_messages():
    payload = bytes(range(12))
    for data in (payload, np.frombuffer(payload, np.uint8).copy(), bytearray(payload)):
        msg = SimpleNamespace(height=2, width=2, encoding="rgb8", is_bigendian=0, step=6, data=data)
        arr = image_to_numpy(msg)
        assert arr.reshape(-1).tolist() == list(range(12))
    ro = image_to_numpy(SimpleNamespace(height=2, width=2, encoding="rgb8", is_bigendian=0, step=6, data=payload))
    assert not ro.flags.writeable


# ---------------------------------------------------------------------------------------------------------------
# Zero copy


def test_reading_is_a_view_of_msg_data():
    msg = numpy_to_image(np.arange(24, dtype=np.uint8).reshape(2, 4, 3), "rgb8", step=16)
    arr = image_to_numpy(msg)
    assert np.shares_memory(arr, np.frombuffer(msg.data, np.uint8))
    arr[0, 0, 0] = 99  # writes through to the message
    assert msg.data[0] == 99
    assert np.shares_memory(image_to_rgb(msg), np.frombuffer(msg.data, np.uint8))


def test_foreign_byte_order_is_swapped_unless_asked_for_the_view():
    foreign = not HOST_BIG
    msg = numpy_to_image(np.array([[1, 2, 3]], np.uint16), "mono16", is_bigendian=foreign)
    swapped = image_to_numpy(msg)
    assert swapped.dtype.isnative and not np.shares_memory(swapped, np.frombuffer(msg.data, np.uint8))
    view = image_to_numpy(msg, native_byte_order=False)
    assert not view.dtype.isnative and np.shares_memory(view, np.frombuffer(msg.data, np.uint8))
    assert view.tolist() == swapped.tolist() == [[1, 2, 3]]


# ---------------------------------------------------------------------------------------------------------------
# Round trips


@pytest.mark.parametrize("encoding", SUPPORTED_ENCODINGS)
def test_round_trip_every_encoding(encoding):
    rng = np.random.default_rng(SUPPORTED_ENCODINGS.index(encoding))
    pixels = random_pixels(rng, encoding, 5, 6)
    for is_bigendian in (False, True):
        msg = numpy_to_image(pixels, encoding, is_bigendian=is_bigendian, step=None)
        assert msg.encoding == encoding and len(msg.data) == msg.step * msg.height
        back = image_to_numpy(msg)
        assert back.dtype == encoding_info(encoding).dtype
        np.testing.assert_array_equal(back, pixels)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(encoding=st.sampled_from(SUPPORTED_ENCODINGS), height=st.integers(0, 13), width=st.integers(0, 17),
       padding=st.integers(0, 9), is_bigendian=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_round_trip_sizes_padding_endianness(encoding, height, width, padding, is_bigendian, seed):
    info = encoding_info(encoding)
    pixels = random_pixels(np.random.default_rng(seed), encoding, height, width)
    step = width * info.channels * info.dtype.itemsize + padding
    msg = numpy_to_image(pixels, encoding, is_bigendian=is_bigendian, step=step)
    assert (msg.height, msg.width, msg.step, len(msg.data)) == (height, width, step, step * height)
    assert msg.is_bigendian == int(is_bigendian)
    np.testing.assert_array_equal(image_to_numpy(msg), pixels)
    np.testing.assert_array_equal(image_to_numpy(msg, native_byte_order=False), pixels)


RGB_ENCODINGS = [e for e in SUPPORTED_ENCODINGS
                 if encoding_info(e).kind in ("rgb", "bgr", "rgba", "bgra") or e[-2:] in ("C3", "C4")]


@settings(max_examples=60, deadline=None)
@given(encoding=st.sampled_from(RGB_ENCODINGS), height=st.integers(1, 13), width=st.integers(1, 17),
       seed=st.integers(0, 2**32 - 1))
def test_rgb_round_trip_through_every_colour_encoding(encoding, height, width, seed):
    info = encoding_info(encoding)
    rgb = random_array(np.random.default_rng(seed), info.dtype, (height, width, 3))
    msg = rgb_to_image(rgb, encoding)
    np.testing.assert_array_equal(image_to_rgb(msg), rgb)
    if info.channels == 4:  # alpha is opaque
        opaque = np.iinfo(info.dtype).max if np.issubdtype(info.dtype, np.integer) else 1.0
        assert np.all(image_to_numpy(msg)[..., 3] == opaque)


def test_bgr_message_bytes_are_reversed_rgb():
    msg = rgb_to_image(np.array([[[1, 2, 3]]], np.uint8), "bgr8")
    assert bytes(msg.data) == bytes([3, 2, 1])
    msg = rgb_to_image(np.array([[[1, 2, 3]]], np.uint8), "bgra8")
    assert bytes(msg.data) == bytes([3, 2, 1, 255])


def test_mono_stays_two_dimensional():
    mono = np.arange(12, dtype=np.uint16).reshape(3, 4) * 300
    msg = rgb_to_image(mono, "mono16")
    assert image_to_rgb(msg).shape == (3, 4)
    np.testing.assert_array_equal(image_to_rgb(msg), mono)


def test_float_input_is_rounded_and_clipped_for_integer_encodings():
    rgb = np.array([[[-5.0, 100.4, 300.0], [0.6, 254.5, 255.49]]])
    back = image_to_rgb(rgb_to_image(rgb, "rgb8"))
    assert back.dtype == np.uint8 and back.tolist() == [[[0, 100, 255], [1, 254, 255]]]  # rint: 254.5 -> 254


# ---------------------------------------------------------------------------------------------------------------
# Bayer: each pattern against a hand-built mosaic

FLAT = (200, 100, 50)


def hand_mosaic(pattern, rgb_planes):
    """Mosaic (H, W, 3) RGB planes by hand: the site at (row % 2, col % 2) keeps pattern[2*row+col]."""
    height, width = rgb_planes.shape[:2]
    out = np.zeros((height, width), rgb_planes.dtype)
    for y in range(height):
        for x in range(width):
            out[y, x] = rgb_planes[y, x, "rgb".index(pattern[2 * (y % 2) + x % 2])]
    return out


@pytest.mark.parametrize("bits", [8, 16])
@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_flat_colour_demosaics_to_the_colour_in_rgb_order(pattern, bits):
    dtype = np.uint8 if bits == 8 else np.uint16
    scale = 1 if bits == 8 else 20  # 16-bit: (4000, 2000, 1000)
    colour = np.array(FLAT) * scale
    planes = np.broadcast_to(colour.astype(dtype), (8, 10, 3))
    mosaic = hand_mosaic(pattern, planes)
    encoding = f"bayer_{pattern}{bits}"
    msg = numpy_to_image(mosaic, encoding)
    rgb = image_to_rgb(msg)
    assert rgb.shape == (8, 10, 3) and rgb.dtype == dtype
    assert np.all(rgb[1:-1, 1:-1] == colour), f"{encoding}: interior {rgb[3, 3]} != {colour}"
    np.testing.assert_array_equal(image_to_rgb(mosaic, encoding), rgb)  # array form agrees
    # the reverse re-mosaics to exactly the hand-built mosaic
    np.testing.assert_array_equal(image_to_numpy(rgb_to_image(planes, encoding)), mosaic)


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_demosaic_is_bilinear_exact_on_linear_ramps(pattern):
    """Bilinear interpolation reproduces a linear function: every interior pixel of every channel is exact."""
    y, x = np.mgrid[0:12, 0:14]
    planes = np.stack([10 + 3 * x + 5 * y, 40 + 7 * x + 2 * y, 200 - 4 * x - 6 * y], axis=-1).astype(np.uint8)
    rgb = image_to_rgb(hand_mosaic(pattern, planes), f"bayer_{pattern}8")
    np.testing.assert_array_equal(rgb[1:-1, 1:-1], planes[1:-1, 1:-1])


def test_legacy_bayer_names_match_opencv5_explicit_names():
    """The fallback for OpenCV < 5 (no COLOR_BayerRGGB2RGB) must pick the same conversion."""
    from noise_shadow_ros.ros.image_conversion import _LEGACY_BAYER_NAMES

    for pattern, legacy in _LEGACY_BAYER_NAMES.items():
        explicit = getattr(cv2, f"COLOR_Bayer{pattern.upper()}2RGB", None)
        if explicit is None:
            pytest.skip(f"OpenCV {cv2.__version__} has no explicit Bayer names")
        assert getattr(cv2, f"COLOR_Bayer{legacy}2RGB") == explicit, pattern


# ---------------------------------------------------------------------------------------------------------------
# Errors name the field and the numbers


def test_step_smaller_than_a_row():
    msg = hand_message("rgb8", 1, 40, 100, bytes(100))
    with pytest.raises(ValueError, match=r"Image\.step 100 is smaller than one row: "
                                         r"width 40 x 3 channels x 1 byte = 120"):
        image_to_numpy(msg)
    with pytest.raises(ValueError, match=r"Image\.step 7 is smaller than one row: width 2 x 2 channels x 2 bytes = 8"):
        numpy_to_image(np.zeros((1, 2, 2), np.uint16), "16UC2", step=7)


@pytest.mark.parametrize("length, word", [(11, "shorter"), (13, "longer")])
def test_data_length_must_be_exactly_step_times_height(length, word):
    msg = hand_message("mono8", 3, 4, 4, bytes(length))
    with pytest.raises(ValueError, match=rf"Image\.data has {length} bytes, {word} than Image\.step 4 x "
                                         r"Image\.height 3 = 12"):
        image_to_numpy(msg)


@pytest.mark.parametrize("encoding, pattern", [
    ("RGB8", r"'RGB8' is not supported \(did you mean 'rgb8'"),
    ("32fc1", r"did you mean '32FC1'"),
    ("8UC5", r"1 to 4 channels"),
    ("nv12", r"Image\.encoding 'nv12' is not supported; supported: rgb8"),
    ("", r"Image\.encoding is empty"),
])
def test_unknown_encoding(encoding, pattern):
    with pytest.raises(ValueError, match=pattern):
        encoding_info(encoding)
    with pytest.raises(ValueError, match=pattern):
        image_to_numpy(hand_message(encoding, 1, 1, 1, b"\0"))


def test_numpy_to_image_refuses_arrays_that_do_not_fit():
    with pytest.raises(ValueError, match=r"shape \(2, 2\) does not fit encoding 'rgb8': expected \(H, W, 3\)"):
        numpy_to_image(np.zeros((2, 2), np.uint8), "rgb8")
    with pytest.raises(ValueError, match=r"shape \(2, 2, 3\) does not fit encoding 'mono8': expected \(H, W\)"):
        numpy_to_image(np.zeros((2, 2, 3), np.uint8), "mono8")
    with pytest.raises(ValueError, match=r"dtype float64 does not fit encoding 'rgb8' \(uint8\)"):
        numpy_to_image(np.zeros((2, 2, 3)), "rgb8")
    with pytest.raises(ValueError, match=r"dtype uint16 does not fit encoding 'mono8'"):
        numpy_to_image(np.zeros((2, 2), np.uint16), "mono8")
    # lossless widening is accepted
    assert image_to_numpy(numpy_to_image(np.full((1, 1), 7, np.uint8), "16UC1")).tolist() == [[7]]


def test_rgb_helpers_errors():
    with pytest.raises(ValueError, match="an array needs its encoding"):
        image_to_rgb(np.zeros((2, 2), np.uint8))
    with pytest.raises(ValueError, match=r"encoding 'bgr8' disagrees with Image\.encoding 'rgb8'"):
        image_to_rgb(hand_message("rgb8", 1, 1, 3, b"abc"), "bgr8")
    with pytest.raises(ValueError, match="2 channels with no colour meaning"):
        image_to_rgb(hand_message("8UC2", 1, 1, 2, b"ab"))
    with pytest.raises(ValueError, match="2 channels with no colour meaning"):
        rgb_to_image(np.zeros((1, 1, 3), np.uint8), "16SC2")
    with pytest.raises(ValueError, match=r"Image\.width 3 is odd"):
        image_to_rgb(hand_message("yuv422", 1, 3, 6, bytes(6)))
    with pytest.raises(ValueError, match=r"width 3 is odd"):
        rgb_to_image(np.zeros((1, 3, 3), np.uint8), "yuyv")
    with pytest.raises(ValueError, match=r"expects an \(H, W, 3\) RGB array for 'rgb8', got shape \(2, 2\)"):
        rgb_to_image(np.zeros((2, 2), np.uint8), "rgb8")
    with pytest.raises(ValueError, match=r"'mono8' is one-channel: expected an \(H, W\) array"):
        rgb_to_image(np.zeros((2, 2, 3), np.uint8), "mono8")
    with pytest.raises(ValueError, match="NaN or infinite"):
        rgb_to_image(np.full((1, 1, 3), np.nan), "rgb8")
    with pytest.raises(ValueError, match="at least 2x2 pixels"):
        image_to_rgb(np.zeros((1, 5), np.uint8), "bayer_rggb8")


# ---------------------------------------------------------------------------------------------------------------
# Real data (skips when ../shared/data is absent)


def test_real_images_survive_the_round_trip():
    jpeg = cv2.imread(str(shared_data_path("cdnet2014", "highway", "input", "in000470.jpg")), cv2.IMREAD_COLOR)
    rgb = cv2.cvtColor(jpeg, cv2.COLOR_BGR2RGB)
    for encoding in ("rgb8", "bgr8", "bgra8"):
        np.testing.assert_array_equal(image_to_rgb(rgb_to_image(rgb, encoding)), rgb)
    # 12-bit data in 16-bit PNG as a big-endian mono16 message, as some industrial drivers send it
    images = shared_data_path("emva1288", "simulation_12bit", "images")
    png = sorted(images.glob("*.png"))[0]
    mono = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    assert mono.dtype == np.uint16 and mono.max() <= 4095
    msg = numpy_to_image(mono, "mono16", is_bigendian=True)
    np.testing.assert_array_equal(image_to_rgb(msg), mono)


@pytest.mark.parametrize("progressive", [0, 1])
def test_colour_jpeg_decodes_straight_to_rgb_with_the_values_of_bgr_decoding(progressive):
    """A colour JPEG is decoded into RGB order in one pass; its values are exactly those of OpenCV's BGR decoding
    reversed (the path before); a grey JPEG stays (H, W) mono8 and its header says 1 component."""
    from noise_shadow_ros.ros.image_conversion import _jpeg_components, compressed_to_rgb

    rng = np.random.default_rng(4)
    rgb = cv2.GaussianBlur(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), (0, 0), 4.0)
    rgb = cv2.normalize(rgb, None, 0, 255, cv2.NORM_MINMAX)  # smooth colours over the whole range
    ok, buffer = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]),
                              [cv2.IMWRITE_JPEG_QUALITY, 80, cv2.IMWRITE_JPEG_PROGRESSIVE, progressive])
    assert ok
    msg = SimpleNamespace(format="rgb8; jpeg compressed bgr8", data=buffer.tobytes())
    assert _jpeg_components(np.frombuffer(msg.data, np.uint8)) == 3
    decoded, encoding = compressed_to_rgb(msg)
    expected = cv2.cvtColor(cv2.imdecode(buffer, cv2.IMREAD_UNCHANGED), cv2.COLOR_BGR2RGB)
    assert encoding == "rgb8" and decoded.shape == (48, 64, 3) and decoded.flags.c_contiguous
    np.testing.assert_array_equal(decoded, expected)
    error = np.abs(decoded.astype(int) - rgb).mean()
    assert error < 4 and error < 0.5 * np.abs(decoded[..., ::-1].astype(int) - rgb).mean()  # RGB, not BGR
    ok, grey = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., 1]))
    assert _jpeg_components(grey) == 1
    decoded, encoding = compressed_to_rgb(SimpleNamespace(format="jpeg", data=grey.tobytes()))
    assert encoding == "mono8" and decoded.shape == (48, 64)
    assert _jpeg_components(np.frombuffer(b"\xff\xd8 not a jpeg", np.uint8)) == 0
