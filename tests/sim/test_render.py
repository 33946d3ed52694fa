import numpy as np

from admemo.sim.geometry import Intersection
from admemo.schema.images import decode_image, encode_png
from admemo.sim.render import Box, CameraRenderer, make_intrinsics


def test_render_shapes_and_occlusion():
    inter = Intersection()
    r = CameraRenderer(make_intrinsics(128, 64), inter)
    ego = np.array([inter.lane_width_m / 2, -30.0])
    yaw = np.pi / 2
    empty = r.render(ego, yaw, [])
    assert empty.shape == (64, 128, 3) and empty.dtype == np.uint8
    red = Box(np.array([ego[0], -15.0, 0.8]), np.pi / 2, np.array([4.5, 1.9, 1.6]), np.array([220, 0, 0], np.uint8))
    blue = Box(np.array([ego[0], -10.0, 0.8]), np.pi / 2, np.array([4.5, 1.9, 3.0]), np.array([0, 0, 220], np.uint8))
    img = r.render(ego, yaw, [blue, red])  # order of the list must not matter
    img2 = r.render(ego, yaw, [red, blue])
    np.testing.assert_array_equal(img, img2)
    centre = img[20:40, 60:68].reshape(-1, 3)
    assert (centre[:, 0] > 150).sum() > 10  # the nearer red car hides the blue one behind it
    only_blue = r.render(ego, yaw, [blue])
    assert (only_blue[20:40, 60:68, 2] > 150).sum() > 10
    assert not np.array_equal(img, empty)


def test_png_roundtrip():
    img = np.random.default_rng(0).integers(0, 255, (8, 16, 3), dtype=np.uint8)
    np.testing.assert_array_equal(decode_image(encode_png(img)), img)
