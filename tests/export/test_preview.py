"""The PNG preview is a real image of the expected size, and it draws the ball's path."""

from __future__ import annotations

import matplotlib.image as mpimg
import numpy as np

from tests.rally.synthetic import make_rally


def test_preview_png(tmp_path):
    path = make_rally(num_frames=30).preview(tmp_path / "r.png")
    img = mpimg.imread(path)
    assert img.shape[0] >= 400 and img.shape[1] >= 1000 and img.shape[2] in (3, 4)
    # the ball path uses the 'autumn' colours (red to yellow): some pure-red-ish pixels exist
    rgb = img[..., :3]
    assert ((rgb[..., 0] > 0.9) & (rgb[..., 2] < 0.2)).sum() > 50
    assert np.unique(rgb.reshape(-1, 3), axis=0).shape[0] > 20
