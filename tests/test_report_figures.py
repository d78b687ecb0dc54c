"""ground_station.report: figures rendered in parallel processes, the same PNGs as in one."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ground_station.report import Report, save_figures  # noqa: E402


def _figures(n: int) -> list:
    figs = []
    for i in range(n):
        fig, ax = plt.subplots()
        t = np.linspace(0, 1, 200)
        ax.plot(t, np.sin(2 * np.pi * (i + 1) * t))
        ax.set_title(f"figure {i}")
        figs.append(fig)
    return figs


def test_parallel_rendering_writes_the_same_pngs_as_one_process(tmp_path: Path) -> None:
    figs = _figures(5)
    (tmp_path / "par").mkdir()
    (tmp_path / "one").mkdir()
    save_figures([(f, tmp_path / "par" / f"{i}.png") for i, f in enumerate(figs)], workers=3)
    save_figures([(f, tmp_path / "one" / f"{i}.png") for i, f in enumerate(figs)], workers=1)
    for i in range(5):
        par = (tmp_path / "par" / f"{i}.png").read_bytes()
        assert par[:8] == b"\x89PNG\r\n\x1a\n"
        assert par == (tmp_path / "one" / f"{i}.png").read_bytes()


def test_a_report_saves_its_figures_when_written(tmp_path: Path) -> None:
    rep = Report("t", tmp_path / "out")
    paths = [rep.figure(f, f"f{i}", f"caption {i}") for i, f in enumerate(_figures(3))]
    assert not any(p.exists() for p in paths)  # rendered by write(), all together
    md = rep.write()
    assert all(p.exists() for p in paths) and rep.figures == paths
    assert "![caption 2](f2.png)" in md.read_text()


def test_a_figure_that_cannot_be_written_is_an_error(tmp_path: Path) -> None:
    """Wherever it was rendered (a child here), a failed save is not lost."""
    figs = _figures(2)
    with pytest.raises(OSError):
        save_figures([(figs[0], tmp_path / "a.png"),
                      (figs[1], tmp_path / "no-such-dir" / "b.png")], workers=2)
    assert (tmp_path / "a.png").exists()
