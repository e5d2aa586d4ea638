"""The return map: per-step targets from the critic's decision-time returns, one colour scale over
every planning iteration, one-line errors naming the missing step, headless export of every format."""

from __future__ import annotations

import numpy as np
import pytest
from test_ui_browser import make_tiny_run


def test_step_values_hold_each_decision_target_until_the_next():
    from workbench.reporting.return_map import step_values

    v = step_values(np.array([8, 0, 4]), np.array([0.8, 0.0, 0.4]), 11)
    np.testing.assert_allclose(v, [0, 0, 0, 0, 0.4, 0.4, 0.4, 0.4, 0.8, 0.8, 0.8])
    assert np.isnan(step_values(np.array([2]), np.array([1.0]), 3)[:2]).all()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return make_tiny_run(tmp_path_factory.mktemp("rmap") / "runs" / "tiny")


def test_map_spans_every_iteration_on_one_scale_and_filters_by_label(tiny):
    from workbench.models.train_critic import read_returns, returns_path
    from workbench.reporting.return_map import build_return_map

    rmap = build_return_map(tiny, "uncertainty", layout_seed=0)
    assert rmap.iterations == [0, 1, 2] and len(rmap.paths) == 6
    values = np.concatenate([v for it in rmap.iterations for v in rmap.values[it].values()])
    assert rmap.vmin == pytest.approx(np.nanmin(values)) and rmap.vmax == pytest.approx(np.nanmax(values))
    _, eps = read_returns(returns_path(tiny / "critic-uncertainty", 2))
    p = rmap.paths[0]
    er = eps[p.episode_id]
    assert rmap.values[2][p.episode_id][int(er.t[0])] == pytest.approx(float(er.returns[0]))
    assert rmap.colors(0, p.episode_id).shape == (len(p.base), 3)
    linear = build_return_map(tiny, "uncertainty", layout_seed=0, scale="linear")
    assert any(not np.array_equal(linear.colors(0, q.episode_id), linear.colors(2, q.episode_id)) for q in rmap.paths)
    assert rmap.scale == "log" and not np.allclose(linear.colors(2, p.episode_id), rmap.colors(2, p.episode_id))
    from workbench.panels.returns import MAP_COLOR_SCALES
    from workbench.reporting.return_map import COLOR_SCALES

    assert MAP_COLOR_SCALES == COLOR_SCALES
    picks = build_return_map(tiny, "uncertainty", layout_seed=0, label="pick")
    assert {q.label for q in picks.paths} == {"pick"} and len(picks.paths) < len(rmap.paths)
    with pytest.raises(FileNotFoundError, match="no demo of the run matches"):
        build_return_map(tiny, "uncertainty", layout_seed=7)
    poses = tiny / "demos" / "world_poses" / "layout_0.npz"
    poses.rename(poses.with_suffix(".away"))
    try:
        with pytest.raises(FileNotFoundError, match="workbench data world-poses"):
            build_return_map(tiny, "uncertainty", layout_seed=0)
    finally:
        poses.with_suffix(".away").rename(poses)
    with pytest.raises(FileNotFoundError, match="train-critic"):
        build_return_map(tiny, "softmax")


def test_export_cli_writes_every_format(tiny, capsys):
    from workbench import cli

    cli.main(["export", "--run-dir", str(tiny), "--what", "return-map", "--iteration", "1", "--name", "rm"])
    out = tiny / "exports"
    assert (out / "rm.pdf").read_bytes()[:4] == b"%PDF" and (out / "rm.png").read_bytes()[:4] == b"\x89PNG"
    assert b"<svg" in (out / "rm.svg").read_bytes()[:3000]
    html = (out / "rm.html").read_text()
    assert html.count("<svg") == 2 and 'max="1"' in html  # iterations 0 and 1 behind one slider
    assert "wrote" in capsys.readouterr().out
