"""Drawing helpers: the values they draw are the model's (Eq. 3, Eq. 5), frames are RGB."""

import matplotlib.pyplot as plt
import numpy as np

from mtsearch import EnvConfig
from mtsearch.env import viewer


def _orange(frame):
    r, g, b = frame[..., 0], frame[..., 1], frame[..., 2]
    return (r > 200) & (g > 120) & (g < 190) & (b < 60)


def test_odor_grid_rings():
    xs, ys, values = viewer.odor_grid(EnvConfig(), half_width=25.0, n=51)  # 1-unit grid
    row = values[25]  # y = 0: distance = |x|
    by_x = dict(zip(xs.round(6), row, strict=True))
    assert by_x[0.0] == 0.0 and by_x[14.0] == 0.0
    assert by_x[15.0] == 3.0 and by_x[16.0] == 3.0
    assert by_x[17.0] == 2.0 and by_x[19.0] == 1.0 and by_x[20.0] == 1.0
    assert by_x[21.0] == 0.0


def test_avoidance_field_values():
    gx, gy, fx, fy = viewer.avoidance_field(EnvConfig(), n=7)  # step 1 on [-3, 3]
    k = 1.0 * 0.8 * 1.0
    i, j = 3, 5  # (x, y) = (2, 0): push k·2/4 along +x
    assert (gx[i, j], gy[i, j]) == (2.0, 0.0)
    assert fx[i, j] == k * 2.0 / 4.0 and fy[i, j] == 0.0
    assert fx[3, 3] == 0.0 and fy[3, 3] == 0.0  # d = 0: no push
    assert fx[3, 6] == 0.0  # d = 3 = D_a: outside
    assert np.isfinite(fx).all() and np.isfinite(fy).all()


def test_render_frame_marks_found_targets_orange():
    cfg = EnvConfig(n_targets=2)
    agents = np.array([[10.0, 10.0], [50.0, 50.0], [90.0, 90.0]])
    targets = np.array([[30.0, 70.0], [70.0, 30.0]])
    none = viewer.render_frame(cfg, agents, targets, np.array([False, False]))
    one = viewer.render_frame(cfg, agents, targets, np.array([True, False]))
    assert none.dtype == np.uint8 and none.shape[2] == 3
    assert _orange(none).sum() == 0 and _orange(one).sum() > 10


def test_random_episode_and_plots(tmp_path):
    cfg = EnvConfig(max_steps=30)
    ep = viewer.random_episode(cfg, seed=2)
    assert ep["positions"].shape == (31, 3, 2)
    assert ep["found"].shape == (15,) and ep["target_pos"].shape == (15, 2)
    fig, ax = plt.subplots()
    viewer.plot_trajectory(ax, cfg, ep)
    path = viewer.save_figure(fig, tmp_path / "figs", "trajectory")
    assert path.stat().st_size > 1000
    plt.close("all")
