"""The ML-ready frame and the JPEG repair for UVC MJPEG frames."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tactile_data.frames import crop_square, ensure_huffman_tables, preprocess
from tactile_data.opencv import cv2


def jpeg_segments(jpeg: bytes) -> list[int]:
    markers, pos = [], 2
    while jpeg[pos] == 0xFF and jpeg[pos + 1] != 0xDA:
        markers.append(jpeg[pos + 1])
        pos += 2 + int.from_bytes(jpeg[pos + 2 : pos + 4], "big")
    return markers


def strip_huffman_tables(jpeg: bytes) -> bytes:
    out, pos = bytearray(jpeg[:2]), 2
    while jpeg[pos + 1] != 0xDA:
        length = int.from_bytes(jpeg[pos + 2 : pos + 4], "big")
        if jpeg[pos + 1] != 0xC4:
            out += jpeg[pos : pos + 2 + length]
        pos += 2 + length
    return bytes(out + jpeg[pos:])


def test_a_uvc_frame_without_huffman_tables_gets_the_standard_ones():
    image = cv2.GaussianBlur(np.random.default_rng(0).integers(0, 255, (72, 96, 3), dtype=np.uint8), (7, 7), 2)
    jpeg = cv2.imencode(".jpg", image)[1].tobytes()  # libjpeg writes the standard tables
    bare = strip_huffman_tables(jpeg)
    assert 0xC4 not in jpeg_segments(bare)
    fixed = ensure_huffman_tables(bare)
    assert jpeg_segments(fixed).count(0xC4) == 4
    decoded = cv2.imdecode(np.frombuffer(fixed, np.uint8), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(decoded, cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR))


def test_a_complete_jpeg_and_non_jpeg_bytes_are_left_alone():
    jpeg = cv2.imencode(".jpg", np.zeros((8, 8), np.uint8))[1].tobytes()
    assert ensure_huffman_tables(jpeg) == jpeg
    assert ensure_huffman_tables(b"not a jpeg") == b"not a jpeg"


def test_crop_is_the_centred_square_of_the_paper():
    frame = np.zeros((720, 1280), np.uint8)
    square = crop_square(frame)
    assert square.shape == (680, 680)
    frame[20:700, 300:980] = 1
    assert crop_square(frame).min() == 1


@settings(deadline=None)
@given(height=st.integers(40, 900), aspect=st.floats(1.0, 2.5), size=st.sampled_from([32, 64, 256]),
       colour=st.booleans())
def test_preprocess_gives_size_square_grayscale(height, aspect, size, colour):
    shape = (height, int(height * aspect)) + ((3,) if colour else ())
    image = np.full(shape, 200, np.uint8)
    out = preprocess(image, size)
    assert out.shape == (size, size) and out.dtype == np.uint8
    assert np.all(np.abs(out.astype(int) - 200) <= 1)  # a flat image stays flat


def test_preprocess_matches_a_single_area_resize():
    rng = np.random.default_rng(3)
    frame = cv2.GaussianBlur(rng.integers(0, 255, (720, 1280, 3), dtype=np.uint8), (0, 0), 3)
    reference = cv2.resize(cv2.cvtColor(crop_square(frame), cv2.COLOR_BGR2GRAY), (256, 256),
                           interpolation=cv2.INTER_AREA)
    assert np.abs(preprocess(frame).astype(float) - reference).mean() < 0.5


@pytest.mark.parametrize("size", [256, 128])
def test_preprocess_keeps_detail_where_it_is(size):
    frame = np.zeros((720, 1280), np.uint8)
    frame[340:380, 620:660] = 255  # a bright pin at the centre
    out = preprocess(frame, size)
    centre = out[size // 2 - 2 : size // 2 + 2, size // 2 - 2 : size // 2 + 2]
    assert centre.min() > 200 and out[:10].max() == 0
