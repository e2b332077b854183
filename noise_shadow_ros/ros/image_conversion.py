"""``sensor_msgs/msg/Image`` <-> numpy, without cv_bridge.

Reading (:func:`image_to_numpy`) returns a zero-copy view of ``msg.data`` whenever the layout allows it (any
``step`` padding, and a byte order equal to the host's); a message in the other byte order is byte-swapped into
a native array (one copy), so what comes back always has a native dtype that OpenCV and numpy read correctly.
Writing (:func:`numpy_to_image`) costs one buffer copy (``array.array('B').frombytes(...)``, assigned to
``msg.data``), never a per-element assignment (assigning a numpy array to ``msg.data`` takes 96-437 ms).

The helpers :func:`image_to_rgb` and :func:`rgb_to_image` give the functional core what it works on: an
``(H, W, 3)`` array in RGB order (``(H, W)`` for monochrome), in the camera's DN and the message's own dtype,
and take such an array back to any supported encoding (re-mosaicing for Bayer encodings).

Encodings are spelled as in ROS's ``sensor_msgs/image_encodings.hpp``: ``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``,
``rgb16``, ``bgr16``, ``rgba16``, ``bgra16``, ``mono8``, ``mono16``, ``bayer_{rggb,bggr,gbrg,grbg}{8,16}``,
``yuv422`` / ``uyvy`` (bytes U Y0 V Y1), ``yuv422_yuy2`` / ``yuyv`` (bytes Y0 U Y1 V), and the generic
``{8U,8S,16U,16S,32S,32F,64F}C{1,2,3,4}`` (e.g. ``"8UC3"``, ``"32FC1"``). Packed YUV 4:2:2 comes back as
``(H, W, 2)`` uint8: channel 0 of each pixel pair is (U, V) for ``uyvy`` and Y for ``yuyv``.

This module needs no ROS for reading: any object with the ``Image`` fields works (rclpy messages, rosbags' and
mcap-ros2's decoded messages, whose ``data`` is an ``array.array``, a numpy array or ``bytes``). Writing builds a
real ``sensor_msgs.msg.Image``.
"""
from __future__ import annotations

import array
import re
import sys
from typing import Any, NamedTuple

import numpy as np


class ImageError(ValueError):
    """An Image message (or array) that cannot be converted; ``cause`` is the skip cause a node counts it
    under (``bad_image``: its size, step, data or values are wrong)."""

    cause = "bad_image"


class EncodingError(ImageError):
    """An encoding that has no RGB form here (empty, unknown, two-channel, disagreeing): ``unsupported_encoding``."""

    cause = "unsupported_encoding"


def skip_cause(exc: BaseException) -> str:
    """The skip cause of an exception a frame raised, from the exception itself (never from its text):
    its ``cause`` attribute (:class:`ImageError`, ``FrameSkipped``), else ``bad_image`` for another
    ``ValueError`` (the detector refusing the frame), else ``internal_error``.

    >>> skip_cause(EncodingError("x")), skip_cause(ValueError("encoding")), skip_cause(KeyError("k"))
    ('unsupported_encoding', 'bad_image', 'internal_error')
    """
    cause = getattr(exc, "cause", None)
    if isinstance(cause, str) and cause:
        return cause
    return "bad_image" if isinstance(exc, ValueError) else "internal_error"

__all__ = [
    "ImageError",
    "EncodingError",
    "skip_cause",
    "EncodingInfo",
    "SUPPORTED_ENCODINGS",
    "BAYER_PATTERNS",
    "encoding_info",
    "image_to_numpy",
    "numpy_to_image",
    "image_to_rgb",
    "rgb_to_image",
    "COMPRESSED_FORMATS",
    "compressed_format",
    "compressed_to_rgb",
    "rgb_to_compressed",
]

HOST_IS_BIGENDIAN = sys.byteorder == "big"


class EncodingInfo(NamedTuple):
    """What an encoding means for the array that holds it.

    Attributes
    ----------
    channels : int
        Values per pixel (the last axis; 1 means the array is ``(H, W)``).
    dtype : numpy.dtype
        Element type, in native byte order.
    kind : str
        The channel layout: ``"rgb"``, ``"bgr"``, ``"rgba"``, ``"bgra"``, ``"mono"``, ``"bayer_rggb"``,
        ``"bayer_bggr"``, ``"bayer_gbrg"``, ``"bayer_grbg"``, ``"uyvy"``, ``"yuyv"`` or ``"generic"``
        (the ``8UC3``-style encodings, whose channel order the encoding does not say).
    """

    channels: int
    dtype: np.dtype
    kind: str


def _build_encodings() -> dict[str, EncodingInfo]:
    table: dict[str, EncodingInfo] = {}
    for bits, dtype in ((8, np.dtype(np.uint8)), (16, np.dtype(np.uint16))):
        for kind, channels in (("rgb", 3), ("bgr", 3), ("rgba", 4), ("bgra", 4), ("mono", 1)):
            table[f"{kind}{bits}"] = EncodingInfo(channels, dtype, kind)
        for pattern in ("rggb", "bggr", "gbrg", "grbg"):
            table[f"bayer_{pattern}{bits}"] = EncodingInfo(1, dtype, f"bayer_{pattern}")
    for name in ("yuv422", "uyvy"):
        table[name] = EncodingInfo(2, np.dtype(np.uint8), "uyvy")
    for name in ("yuv422_yuy2", "yuyv"):
        table[name] = EncodingInfo(2, np.dtype(np.uint8), "yuyv")
    generic = {"8U": np.uint8, "8S": np.int8, "16U": np.uint16, "16S": np.int16, "32S": np.int32,
               "32F": np.float32, "64F": np.float64}
    for depth, dtype in generic.items():
        for channels in (1, 2, 3, 4):
            table[f"{depth}C{channels}"] = EncodingInfo(channels, np.dtype(dtype), "generic")
    return table


_ENCODINGS = _build_encodings()

#: Every encoding this module reads and writes, spelled as in ``sensor_msgs/image_encodings.hpp``.
SUPPORTED_ENCODINGS: tuple[str, ...] = tuple(_ENCODINGS)

#: Colour of each site of the 2x2 Bayer tile, row by row: ``"rggb"`` is R G / G B.
BAYER_PATTERNS: tuple[str, ...] = ("rggb", "bggr", "gbrg", "grbg")


def encoding_info(encoding: str) -> EncodingInfo:
    """Channels, dtype and channel layout of a ROS image encoding.

    Parameters
    ----------
    encoding : str
        A name from :data:`SUPPORTED_ENCODINGS`, e.g. ``"bgr8"``, ``"bayer_rggb16"``, ``"32FC1"``.

    Returns
    -------
    EncodingInfo

    Raises
    ------
    ValueError
        For an empty or unknown encoding (the message lists the supported ones).

    Examples
    --------
    >>> encoding_info("bgr8")
    EncodingInfo(channels=3, dtype=dtype('uint8'), kind='bgr')
    >>> encoding_info("16SC2").dtype
    dtype('int16')
    """
    try:
        return _ENCODINGS[encoding]
    except (KeyError, TypeError):
        pass
    if not encoding:
        raise EncodingError("Image.encoding is empty; expected one of: " + ", ".join(SUPPORTED_ENCODINGS))
    hint = ""
    if isinstance(encoding, str):
        lower = {name.lower(): name for name in SUPPORTED_ENCODINGS}
        if encoding.lower() in lower:
            hint = f" (did you mean {lower[encoding.lower()]!r}? encodings are case-sensitive)"
        elif re.fullmatch(r"(8U|8S|16U|16S|32S|32F|64F)C\d+", encoding):
            hint = " (generic encodings have 1 to 4 channels)"
    raise EncodingError(f"Image.encoding {encoding!r} is not supported{hint}; supported: "
                     + ", ".join(SUPPORTED_ENCODINGS))


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _message_dtype(info: EncodingInfo, is_bigendian: bool) -> np.dtype:
    return info.dtype.newbyteorder(">" if is_bigendian else "<")


def image_to_numpy(msg: Any, *, native_byte_order: bool = True) -> np.ndarray:
    """The pixels of a ``sensor_msgs/msg/Image`` as a numpy array, a view of ``msg.data`` where possible.

    Parameters
    ----------
    msg : sensor_msgs.msg.Image or any object with its fields
        ``height``, ``width``, ``encoding``, ``is_bigendian``, ``step`` and ``data`` (``array.array``,
        ``bytes``, ``bytearray`` or a uint8 numpy array).
    native_byte_order : bool, default True
        When the message's byte order (``is_bigendian``) differs from the host's, byte-swap into a native
        array (one copy). With False, return the zero-copy view with an explicit-byte-order dtype
        (``'>u2'``/``'<u2'``): values are right for numpy, but OpenCV reads such arrays wrongly.

    Returns
    -------
    numpy.ndarray
        ``(H, W)`` for one-channel encodings (mono, Bayer, ``*C1``), else ``(H, W, C)``; dtype per
        :func:`encoding_info`. Row padding (``step`` larger than a row) is skipped through the strides, so
        the array may not be C-contiguous. It shares memory with ``msg.data`` unless byte-swapped; it is
        writeable exactly when ``msg.data`` is (``array.array``: yes, ``bytes``: no).

    Raises
    ------
    ValueError
        For an unknown encoding, a ``step`` smaller than one row, or a ``data`` length other than
        ``step * height`` (ROS requires exactly that; shorter or longer is refused), naming the field and
        the numbers.

    Examples
    --------
    A 1x2 bgr8 image, written byte by byte:

    >>> from types import SimpleNamespace
    >>> msg = SimpleNamespace(height=1, width=2, encoding="bgr8", is_bigendian=0, step=6,
    ...                       data=bytes([30, 20, 10, 3, 2, 1]))
    >>> image_to_numpy(msg).tolist()
    [[[30, 20, 10], [3, 2, 1]]]
    """
    info = encoding_info(msg.encoding)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    itemsize = info.dtype.itemsize
    row_bytes = width * info.channels * itemsize
    if step < row_bytes:
        raise ImageError(
            f"Image.step {step} is smaller than one row: width {width} x {_plural(info.channels, 'channel')} "
            f"x {_plural(itemsize, 'byte')} = {row_bytes} (encoding {msg.encoding!r})")
    data = msg.data
    buffer = memoryview(data).cast("B") if not isinstance(data, memoryview) else data.cast("B")
    needed = step * height
    if buffer.nbytes != needed:
        relation = "shorter" if buffer.nbytes < needed else "longer"
        raise ImageError(
            f"Image.data has {buffer.nbytes} bytes, {relation} than Image.step {step} x Image.height {height} "
            f"= {needed}; a sensor_msgs/Image must hold exactly step * height bytes")
    dtype = _message_dtype(info, bool(msg.is_bigendian))
    shape: tuple[int, ...] = (height, width) if info.channels == 1 else (height, width, info.channels)
    strides: tuple[int, ...] = (step, info.channels * itemsize) if info.channels == 1 else (
        step, info.channels * itemsize, itemsize)
    if height == 0 or width == 0:
        view = np.empty(shape, dtype=dtype)
    else:
        view = np.ndarray(shape, dtype=dtype, buffer=buffer, offset=0, strides=strides)
    if native_byte_order and not dtype.isnative:
        return view.astype(info.dtype)
    return view


def _copy_header(header: Any):
    from std_msgs.msg import Header

    out = Header()
    if header is None:
        return out
    out.frame_id = str(header.frame_id)
    out.stamp.sec = int(header.stamp.sec)
    out.stamp.nanosec = int(header.stamp.nanosec)
    return out


def numpy_to_image(array_: np.ndarray, encoding: str, header: Any = None, *,
                   is_bigendian: bool | None = None, step: int | None = None):
    """A ``sensor_msgs/msg/Image`` holding ``array_`` in ``encoding``, filled with one buffer copy.

    Parameters
    ----------
    array_ : numpy.ndarray
        ``(H, W)`` (or ``(H, W, 1)``) for one-channel encodings, ``(H, W, C)`` otherwise, laid out as the
        encoding says (``bgr8`` wants B, G, R; use :func:`rgb_to_image` to convert from RGB). Its dtype must
        be the encoding's, or one that converts to it without loss (``uint8`` into ``16UC1``).
    encoding : str
        A name from :data:`SUPPORTED_ENCODINGS`.
    header : std_msgs.msg.Header, optional
        Copied (``stamp`` and ``frame_id``) into the message; default an empty header.
    is_bigendian : bool, optional
        Byte order of ``data``; default the host's. Multi-byte values are swapped when it differs.
    step : int, optional
        Bytes per row; default exactly one row. A larger value pads each row with zero bytes.

    Returns
    -------
    sensor_msgs.msg.Image

    Raises
    ------
    ValueError
        For an unknown encoding, an array whose shape or dtype does not fit it, or a ``step`` smaller than
        one row.
    """
    from sensor_msgs.msg import Image

    info = encoding_info(encoding)
    arr = np.asarray(array_)
    if info.channels == 1 and arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    expected = "(H, W)" if info.channels == 1 else f"(H, W, {info.channels})"
    if (info.channels == 1 and arr.ndim != 2) or (
            info.channels > 1 and (arr.ndim != 3 or arr.shape[2] != info.channels)):
        raise ImageError(f"array of shape {arr.shape} does not fit encoding {encoding!r}: expected {expected}")
    if arr.dtype.newbyteorder("=") != info.dtype:
        if not np.can_cast(arr.dtype, info.dtype, casting="safe"):
            raise ImageError(f"array dtype {arr.dtype} does not fit encoding {encoding!r} ({info.dtype}) "
                             "without loss; convert it first (rgb_to_image rounds and clips)")
    height, width = arr.shape[:2]
    bigendian = HOST_IS_BIGENDIAN if is_bigendian is None else bool(is_bigendian)
    target = _message_dtype(info, bigendian)
    if arr.dtype != target:
        arr = arr.astype(target)
    row_bytes = width * info.channels * info.dtype.itemsize
    if step is None:
        step = row_bytes
    step = int(step)
    if step < row_bytes:
        raise ImageError(
            f"Image.step {step} is smaller than one row: width {width} x {_plural(info.channels, 'channel')} "
            f"x {_plural(info.dtype.itemsize, 'byte')} = {row_bytes} (encoding {encoding!r})")
    if step == row_bytes:
        contiguous = np.ascontiguousarray(arr)
    else:
        contiguous = np.zeros((height, step), dtype=np.uint8)
        if row_bytes:
            contiguous[:, :row_bytes] = np.ascontiguousarray(arr).view(np.uint8).reshape(height, row_bytes)
    msg = Image()
    msg.header = _copy_header(header)
    msg.height = int(height)
    msg.width = int(width)
    msg.encoding = encoding
    msg.is_bigendian = int(bigendian)
    msg.step = step
    data = array.array("B")
    if contiguous.nbytes:  # memoryview.cast refuses zero-sized shapes
        data.frombytes(memoryview(contiguous).cast("B"))
    msg.data = data
    return msg


# --------------------------------------------------------------------------------------------------------------
# RGB helpers for the core


def _cv2():
    import cv2

    return cv2


#: OpenCV's pre-5.x Bayer names for each pattern (the 2x2 block starting at the second row and column).
_LEGACY_BAYER_NAMES = {"rggb": "BG", "bggr": "RG", "gbrg": "GR", "grbg": "GB"}


def _demosaic_code(pattern: str) -> int:
    """OpenCV's bilinear demosaic code that turns ``pattern`` data into R, G, B (in that order).

    OpenCV 5 has explicit names (``COLOR_BayerRGGB2RGB``); older releases name the pattern by the 2x2 block
    starting at the second row and column, so RGGB data needs ``COLOR_BayerBG2RGB`` (``COLOR_BayerRG2RGB``
    would give B, G, R).
    """
    cv2 = _cv2()
    explicit = getattr(cv2, f"COLOR_Bayer{pattern.upper()}2RGB", None)
    if explicit is not None:
        return explicit
    return getattr(cv2, f"COLOR_Bayer{_LEGACY_BAYER_NAMES[pattern]}2RGB")


def _bayer_sites(pattern: str) -> dict[str, list[tuple[int, int]]]:
    sites: dict[str, list[tuple[int, int]]] = {"r": [], "g": [], "b": []}
    for index, colour in enumerate(pattern):
        sites[colour].append((index // 2, index % 2))
    return sites


def _resolve(msg_or_array: Any, encoding: str | None) -> tuple[np.ndarray, str]:
    if isinstance(msg_or_array, np.ndarray):
        if encoding is None:
            raise ImageError("image_to_rgb: an array needs its encoding (e.g. encoding='bayer_rggb8')")
        info = encoding_info(encoding)
        arr = msg_or_array
        if info.channels == 1 and arr.ndim == 3 and arr.shape[2] == 1:
            arr = arr[:, :, 0]
        expected = "(H, W)" if info.channels == 1 else f"(H, W, {info.channels})"
        if (info.channels == 1 and arr.ndim != 2) or (
                info.channels > 1 and (arr.ndim != 3 or arr.shape[2] != info.channels)):
            raise ImageError(f"array of shape {arr.shape} does not fit encoding {encoding!r}: expected {expected}")
        return arr, encoding
    if encoding is not None and encoding != msg_or_array.encoding:
        raise EncodingError(f"encoding {encoding!r} disagrees with Image.encoding {msg_or_array.encoding!r}")
    return image_to_numpy(msg_or_array), msg_or_array.encoding


def image_to_rgb(msg_or_array: Any, encoding: str | None = None) -> np.ndarray:
    """An image in RGB order for the core: ``(H, W, 3)``, camera DN, the encoding's own dtype.

    ============================  =========================================================================
    encoding                      result
    ============================  =========================================================================
    ``rgb*``                      the pixels as they are (a view of the message)
    ``bgr*``                      channels reversed (a view with a negative channel stride)
    ``rgba*`` / ``bgra*``         alpha dropped (``bgra`` also reversed; views)
    ``mono*``, ``*C1``            **stays** ``(H, W)``: a monochrome camera has no colour to repeat
    ``bayer_*``                   OpenCV's bilinear demosaic with the right code for the pattern (a copy)
    ``yuv422``/``uyvy``/...       OpenCV's YUV 4:2:2 -> RGB (BT.601, video range; a copy; even width)
    ``*C3`` / ``*C4``             taken as RGB / RGBA (alpha dropped); generic encodings do not say the order
    ``*C2``                       refused (no colour meaning)
    ============================  =========================================================================

    Parameters
    ----------
    msg_or_array : sensor_msgs.msg.Image or numpy.ndarray
        A message, or an array laid out as ``encoding`` says (e.g. a raw ``(H, W)`` Bayer mosaic).
    encoding : str, optional
        Required with an array; with a message it must match ``Image.encoding`` if given.

    Returns
    -------
    numpy.ndarray
        ``(H, W, 3)`` in R, G, B order (``(H, W)`` for one-channel non-Bayer encodings), same dtype as the
        input: integer DN are not rescaled. May be a view of the message's data.

    Raises
    ------
    ValueError
        For an unknown encoding, an array that does not fit it, a 2-channel generic encoding, or a YUV
        image of odd width.
    """
    arr, encoding = _resolve(msg_or_array, encoding)
    kind = encoding_info(encoding).kind
    if kind == "rgb":
        return arr
    if kind == "bgr":
        return arr[..., ::-1]
    if kind == "rgba":
        return arr[..., :3]
    if kind == "bgra":
        return arr[..., 2::-1]
    if kind == "mono":
        return arr
    if kind.startswith("bayer_"):
        if arr.size == 0:
            return np.empty(arr.shape + (3,), dtype=arr.dtype)
        if arr.shape[0] < 2 or arr.shape[1] < 2:
            raise ImageError(f"a Bayer image needs at least 2x2 pixels to demosaic; got {arr.shape[1]}x{arr.shape[0]}")
        return _cv2().cvtColor(np.ascontiguousarray(arr), _demosaic_code(kind[len("bayer_"):]))
    if kind in ("uyvy", "yuyv"):
        if arr.shape[1] % 2:
            raise ImageError(f"Image.width {arr.shape[1]} is odd; packed YUV 4:2:2 ({encoding!r}) holds pixel pairs")
        if arr.size == 0:
            return np.empty(arr.shape[:2] + (3,), dtype=np.uint8)
        cv2 = _cv2()
        code = cv2.COLOR_YUV2RGB_UYVY if kind == "uyvy" else cv2.COLOR_YUV2RGB_YUY2
        return cv2.cvtColor(np.ascontiguousarray(arr), code)
    # generic
    channels = encoding_info(encoding).channels
    if channels == 1:
        return arr
    if channels == 2:
        raise EncodingError(f"encoding {encoding!r} has 2 channels with no colour meaning; it has no RGB form")
    return arr[..., :3]


def _to_dtype(values: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """``values`` in ``dtype``: integers targets are rounded (floats) and clipped to the dtype's range."""
    values = np.asarray(values)
    if values.dtype == dtype:
        return values
    if np.issubdtype(dtype, np.integer):
        limits = np.iinfo(dtype)
        if np.issubdtype(values.dtype, np.floating):
            if not np.all(np.isfinite(values)):
                raise ImageError(f"image has NaN or infinite values; they have no {dtype} representation")
            values = np.rint(values)
        return np.clip(values, limits.min, limits.max).astype(dtype)
    return values.astype(dtype)


def rgb_to_image(rgb: np.ndarray, encoding: str, header: Any = None):
    """The reverse of :func:`image_to_rgb`: an RGB (or monochrome) array as a message in ``encoding``.

    Used e.g. to publish the shadow-free image in the input's encoding. Float input is rounded and clipped
    to the range of an integer encoding (camera DN are not rescaled); alpha channels are filled with the
    dtype's maximum (1.0 for float); Bayer encodings are re-mosaiced (each site keeps its own colour);
    YUV 4:2:2 uses OpenCV's RGB -> YUV (BT.601, video range; chroma of each pixel pair is averaged).

    Parameters
    ----------
    rgb : numpy.ndarray
        ``(H, W, 3)`` in R, G, B order; ``(H, W)`` for ``mono*`` and ``*C1`` encodings.
    encoding : str
        A name from :data:`SUPPORTED_ENCODINGS` except the ``*C2`` ones.
    header : std_msgs.msg.Header, optional
        Copied into the message.

    Returns
    -------
    sensor_msgs.msg.Image

    Raises
    ------
    ValueError
        For an unknown or 2-channel encoding, an array of the wrong shape, NaN into an integer encoding, or
        an odd width for YUV.
    """
    info = encoding_info(encoding)
    kind = info.kind
    arr = np.asarray(rgb)
    one_channel = kind == "mono" or (kind == "generic" and info.channels == 1)
    if one_channel:
        if arr.ndim == 3 and arr.shape[2] == 1:
            arr = arr[:, :, 0]
        if arr.ndim != 2:
            raise ImageError(f"encoding {encoding!r} is one-channel: expected an (H, W) array, got shape {arr.shape}")
        return numpy_to_image(_to_dtype(arr, info.dtype), encoding, header)
    if kind == "generic" and info.channels == 2:
        raise EncodingError(f"encoding {encoding!r} has 2 channels with no colour meaning; it has no RGB form")
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ImageError(f"rgb_to_image expects an (H, W, 3) RGB array for {encoding!r}, got shape {arr.shape}")
    height, width = arr.shape[:2]
    if kind in ("uyvy", "yuyv"):
        if width % 2:
            raise ImageError(f"width {width} is odd; packed YUV 4:2:2 ({encoding!r}) holds pixel pairs")
        rgb8 = np.ascontiguousarray(_to_dtype(arr, np.dtype(np.uint8)))
        if rgb8.size == 0:
            packed = np.empty((height, width, 2), dtype=np.uint8)
        else:
            cv2 = _cv2()
            packed = cv2.cvtColor(rgb8, cv2.COLOR_RGB2YUV_UYVY if kind == "uyvy" else cv2.COLOR_RGB2YUV_YUY2)
        return numpy_to_image(packed, encoding, header)
    values = _to_dtype(arr, info.dtype)
    if kind == "rgb" or kind == "generic" and info.channels == 3:
        out = values
    elif kind == "bgr":
        out = values[..., ::-1]
    elif kind in ("rgba", "bgra") or kind == "generic":  # generic here: 4 channels, RGBA
        opaque = np.iinfo(info.dtype).max if np.issubdtype(info.dtype, np.integer) else 1.0
        out = np.empty((height, width, 4), dtype=info.dtype)
        out[..., :3] = values[..., ::-1] if kind == "bgra" else values
        out[..., 3] = opaque
    elif kind.startswith("bayer_"):
        out = np.empty((height, width), dtype=info.dtype)
        channel = {"r": 0, "g": 1, "b": 2}
        for colour, sites in _bayer_sites(kind[len("bayer_"):]).items():
            for dy, dx in sites:
                out[dy::2, dx::2] = values[dy::2, dx::2, channel[colour]]
    else:  # pragma: no cover - every kind is handled above
        raise AssertionError(kind)
    return numpy_to_image(out, encoding, header)


# ------------------------------------------------------------------------------------------ compressed
#: The codecs a ``sensor_msgs/CompressedImage`` may carry here (its ``format`` field names one).
COMPRESSED_FORMATS = ("jpeg", "png")


def compressed_format(format_field: str) -> tuple[str, str]:
    """``(codec, encoding of the decoded pixels)`` of a ``CompressedImage.format``.

    image_transport's compressed plugin writes ``"<original encoding>; <codec> compressed <pixel encoding>"``
    (``"bgr8; jpeg compressed bgr8"``, ``"rgb16; png compressed bgr16"``); older writers and other tools give just
    the codec (``"jpeg"``, ``"png"``, ``"jpg"``). Raises ``ValueError`` naming the field for another codec.

    >>> compressed_format("bgr8; jpeg compressed bgr8")
    ('jpeg', 'rgb8')
    >>> compressed_format("png")
    ('png', '')
    """
    text = str(format_field).strip().lower()
    head, _, tail = text.partition(";")
    codec_part = tail if tail else head
    words = codec_part.replace("compressed", " ").split()
    codec = words[0] if words else ""
    codec = "jpeg" if codec in ("jpg", "jpeg") else codec
    if codec not in COMPRESSED_FORMATS:
        raise ValueError(f"CompressedImage.format {format_field!r}: codec {codec or '(none)'!r} is not one of "
                         f"{', '.join(COMPRESSED_FORMATS)}")
    pixels = words[1] if len(words) > 1 else ""
    depth = "16" if pixels.endswith("16") else "8" if pixels else ""
    encoding = "" if not depth else ("mono" + depth if pixels.startswith("mono") else "rgb" + depth)
    return codec, encoding


def compressed_to_rgb(msg: Any) -> tuple[np.ndarray, str]:
    """A ``sensor_msgs/CompressedImage`` (JPEG or PNG) decoded with OpenCV: ``(pixels, encoding)`` with the
    pixels ``(H, W, 3)`` RGB (``(H, W)`` for a grey image) in the stored dtype, and their encoding (``rgb8``,
    ``rgb16``, ``mono8``, ``mono16``).

    Raises ``ValueError`` with the cause for a codec other than JPEG / PNG or data that does not decode (a
    corrupt or truncated JPEG): the node skips such a frame and counts it.
    """
    cv2 = _cv2()
    codec, _ = compressed_format(msg.format)
    try:
        data = np.frombuffer(msg.data, np.uint8)
    except TypeError:  # a plain sequence of ints
        data = np.asarray(msg.data, np.uint8)
    if data.size == 0:
        raise ValueError(f"CompressedImage ({codec}): no data")
    # A colour JPEG is decoded straight into RGB order (libjpeg's colour conversion writes R, G, B instead of
    # B, G, R: the same values, one pass over the frame fewer than decoding to BGR and swapping); anything else
    # (a grey JPEG, PNG with its depth and alpha) as it is stored.
    rgb_flag = _imread_rgb_flag() if codec == "jpeg" else None
    direct = rgb_flag is not None and _jpeg_components(data) == 3
    image = cv2.imdecode(data, rgb_flag if direct else cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise ValueError(f"CompressedImage ({codec}, {data.size} bytes): OpenCV cannot decode it (corrupt or "
                         f"truncated {codec.upper()})")
    if codec == "jpeg" and not _jpeg_complete(data):
        raise ValueError(f"CompressedImage (jpeg, {data.size} bytes): truncated JPEG (no end-of-image marker)")
    if direct:
        return image, "rgb8"
    depth = "16" if image.dtype == np.uint16 else "8"
    if image.ndim == 2:
        return image, "mono" + depth
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB), "rgb" + depth
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB), "rgb" + depth


def _imread_rgb_flag() -> int | None:
    """OpenCV's flag that decodes a colour image into RGB order (4.10 and later), or None."""
    flag = getattr(_cv2(), "IMREAD_COLOR_RGB", None)
    return None if flag is None else int(flag)
#: JPEG start-of-frame markers (baseline, extended, progressive, lossless, arithmetic; not DHT C4, JPG C8, DAC CC).
_SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def _jpeg_components(data: np.ndarray) -> int:
    """The number of colour components a JPEG stream's start-of-frame header declares (1 grey, 3 colour, 4 CMYK),
    read by walking the marker segments before it; 0 if there is none (not a JPEG, or corrupt: the decoder then
    says why)."""
    head = data[:65536].tobytes()
    i, n = 2, len(head)
    if head[:2] != b"\xff\xd8":
        return 0
    while i + 9 < n:
        if head[i] != 0xFF:
            return 0
        marker = head[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in _SOF_MARKERS:
            return head[i + 9]
        if marker == 0xD9 or marker == 0xDA:  # end of image or start of scan before any frame header
            return 0
        if 0xD0 <= marker <= 0xD7 or marker == 0x01:  # markers without a length
            i += 2
            continue
        i += 2 + ((head[i + 2] << 8) | head[i + 3])
    return 0


def _jpeg_complete(data: np.ndarray) -> bool:
    """Whether a JPEG stream ends with its end-of-image marker (libjpeg decodes a truncated one with a warning and
    grey rows, which must not pass for a frame)."""
    tail = data[-64:].tobytes()
    return b"\xff\xd9" in tail


def rgb_to_compressed(rgb: np.ndarray, header: Any = None, *, codec: str = "jpeg", quality: int = 95):
    """An RGB (or grey) array as a ``sensor_msgs/CompressedImage`` with image_transport's ``format`` string
    (``"rgb8; jpeg compressed bgr8"``); PNG keeps 16-bit values."""
    from sensor_msgs.msg import CompressedImage

    cv2 = _cv2()
    codec = "jpeg" if codec in ("jpg", "jpeg") else codec
    if codec not in COMPRESSED_FORMATS:
        raise ValueError(f"codec must be one of {', '.join(COMPRESSED_FORMATS)}, got {codec!r}")
    rgb = np.asarray(rgb)
    depth = 16 if rgb.dtype == np.uint16 else 8
    if codec == "jpeg" and depth != 8:
        raise ValueError("JPEG holds 8-bit images only; use PNG for 16-bit")
    grey = rgb.ndim == 2
    pixels = rgb if grey else cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if codec == "jpeg" else []
    ok, buffer = cv2.imencode(".jpg" if codec == "jpeg" else ".png", pixels, params)
    if not ok:
        raise ValueError(f"OpenCV could not encode a {rgb.shape} {rgb.dtype} image as {codec}")
    msg = CompressedImage()
    if header is not None:
        msg.header = _copy_header(header)
    original = ("mono" if grey else "rgb") + str(depth)
    stored = ("mono" if grey else "bgr") + str(depth)
    msg.format = f"{original}; {codec} compressed {stored}"
    msg.data = buffer.tobytes()
    return msg
