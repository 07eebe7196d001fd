import numpy as np
import pytest
from PIL import Image

from sim.render import draw_snapshot, save_animation, save_snapshot
from sim.world import World


def _world(model="gaussian"):
    w = World({"plume": {"model": model}, "arena": {"obstacles": [[[12, 10], [14, 10], [14, 13], [12, 13]]]}}, seed=1)
    w.random_release([f"r{i}" for i in range(5)], region=(8, 14, 15, 25))
    for _ in range(30):
        w.step({})
    return w


def test_snapshot_png(tmp_path):
    w = _world("filament")
    p = save_snapshot(tmp_path / "snap.png", w, links=[(0, 1), ("r2", "r3")])
    with Image.open(p) as im:
        assert im.format == "PNG" and im.size[0] > 300
        pixels = np.asarray(im.convert("RGB"))
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50  # a plume image, not a blank frame


def test_draw_on_given_axes_adds_robots_and_links():
    import matplotlib.pyplot as plt

    w = _world()
    fig, ax = plt.subplots()
    draw_snapshot(ax, w, links=[(0, 1), (1, 2)])
    assert len(ax.images) == 1  # the log-scale plume
    assert len(ax.collections) >= 4  # polygon, links, discs, headings
    draw_snapshot(ax, w, show_plume=False)
    plt.close(fig)


def test_animation_gif(tmp_path):
    w = _world()
    frames = []
    for k in range(4):
        w.step({})
        frames.append({"t": w.t, "poses": np.array(list(w.poses().values())), "links": [(0, 1)],
                       "detecting": [k % 2 == 0] * 5})
    p = save_animation(tmp_path / "run.gif", frames, w, fps=5)
    with Image.open(p) as im:
        assert im.format == "GIF" and im.n_frames == 4
    with pytest.raises(ValueError):
        save_animation(tmp_path / "none.gif", [], w)
