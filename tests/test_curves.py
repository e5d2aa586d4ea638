"""Live training curves: TensorBoard scalars read with tensorboard's reader, charted in the page."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.panels.curves import CHARTS, CurvesPanel, chart_data, read_scalars, tensorboard_dirs


def _write(tb_dir, tag_values: dict[str, list[tuple[int, float]]]) -> None:
    from torch.utils.tensorboard import SummaryWriter

    with SummaryWriter(str(tb_dir)) as w:
        for tag, points in tag_values.items():
            for step, value in points:
                w.add_scalar(tag, value, step)


def test_scalars_are_found_read_and_aligned(tmp_path):
    _write(tmp_path / "policy" / "tb", {"train/loss": [(0, 1.0), (50, 0.5), (100, 0.25)], "val/loss": [(100, 0.3)]})
    _write(tmp_path / "critic-uncertainty" / "tb", {"critic/loss": [(0, 2.0)]})
    (tmp_path / "baselines" / "oracle-bc" / "pick" / "policy" / "tb").mkdir(parents=True)  # no events: not listed
    dirs = tensorboard_dirs(tmp_path)
    assert set(dirs) == {"policy", "critic-uncertainty"}
    scalars = read_scalars(dirs["policy"])
    assert np.allclose(scalars["train/loss"][1], [1.0, 0.5, 0.25])
    (xs, loss, val), tags = chart_data(scalars, CHARTS["policy loss"])
    assert tags == ("train/loss", "val/loss") and list(xs) == [0, 50, 100]
    assert np.isnan(val[:2]).all() and val[2] == pytest.approx(0.3)
    assert chart_data(scalars, CHARTS["critic loss"]) is None


def test_panel_charts_a_training_and_follows_it(tmp_path):
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        panel = CurvesPanel(server.gui, tmp_path)
        panel.refresh()
        assert "no training logs" in panel.info.content
        _write(tmp_path / "policy" / "tb", {"train/loss": [(0, 1.0), (10, 0.8)], "train/samples_per_s": [(10, 500.0)]})
        panel.refresh()
        assert panel.source.value == "policy" and "step 10" in panel.info.content
        assert set(panel._plots) == {"policy loss", "policy samples/s"}
        assert len(panel._plots["policy loss"].data[0]) == 2
        _write(tmp_path / "policy" / "tb", {"train/loss": [(20, 0.6)]})  # the job goes on: a new event file
        panel.refresh()
        assert len(panel._plots["policy loss"].data[0]) == 3 and "step 20" in panel.info.content
    finally:
        server.stop()
