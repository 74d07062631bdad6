"""Show preview: plotly animation of a generated show and plan, matplotlib stills, bad input."""

from __future__ import annotations

import matplotlib.image
import numpy as np
import pytest

from gcs.cli import main
from planner.errors import InputError
from planner.preview import PreviewError, frame_indices, load_preview_source, preview_figure
from planner.show import ShowPlan, save_show, show_id_of


def _show_dir(tmp_path, steps=301, n=6):
    """A small generated SHOWDIR: drones rise from a line to 10 m; lights go from red to blue halfway."""
    t = np.arange(steps)[:, None] / (steps - 1)
    positions = np.zeros((steps, n, 3))
    positions[:, :, 0] = np.arange(n)[None, :] * 3.0
    positions[:, :, 2] = 10.0 * t
    colors = np.zeros((steps, n, 3), dtype=np.uint8)
    colors[: steps // 2, :, 0] = 255
    colors[steps // 2:, :, 2] = 255
    show = tmp_path / "show"
    save_show(show, ShowPlan(name="rise", show_id=show_id_of(positions, colors, positions[0]), dt=0.04, positions=positions, colors=colors, takeoff=positions[0],
                             origin=(47.4, 8.5, 400.0), heading_deg=0.0, phases=[("rise", 0.0, 12.0)], policy={}))
    return show, positions, colors


def test_frames_are_subsampled_evenly_with_both_ends():
    idx = frame_indices(1001, 100)
    assert len(idx) <= 100 and idx[0] == 0 and idx[-1] == 1000
    assert np.ptp(np.diff(idx)) <= 1
    assert list(frame_indices(5, 100)) == [0, 1, 2, 3, 4]


def test_figure_frames_carry_positions_and_lights(tmp_path):
    show, positions, colors = _show_dir(tmp_path)
    source = load_preview_source(show)
    assert source.name == "rise"
    figure = preview_figure(source, max_frames=31)
    assert len(figure.frames) == 31
    slider = [step["label"] for step in figure.layout.sliders[0].steps]
    assert slider[0] == "0.0" and slider[-1] == "12.0"  # 300 steps of 0.04 s
    last = figure.frames[-1].data[0]
    assert np.allclose(np.asarray(last.z), 10.0) and np.allclose(np.asarray(last.x), positions[-1, :, 0])
    assert list(figure.frames[0].data[0].marker.color) == ["#ff0000"] * 6
    assert list(last.marker.color) == ["#0000ff"] * 6


def test_cli_writes_html_and_still_frames(tmp_path, capsys):
    show, _, _ = _show_dir(tmp_path)
    html, stills = tmp_path / "preview.html", tmp_path / "stills"
    assert main(["preview", str(show), "-o", str(html), "--png", str(stills), "--frames", "20", "--stills", "3"]) == 0
    text = html.read_text()
    assert "Plotly.newPlot" in text and text.count('"name":"') >= 20
    pngs = sorted(stills.glob("*.png"))
    assert len(pngs) == 3
    first, last = matplotlib.image.imread(pngs[0]), matplotlib.image.imread(pngs[-1])
    red = (first[..., 0] > 0.8) & (first[..., 1] < 0.2) & (first[..., 2] < 0.2)
    blue = (last[..., 2] > 0.8) & (last[..., 0] < 0.2) & (last[..., 1] < 0.2)
    assert red.sum() > 20 and blue.sum() > 20  # the lights are drawn in their colours
    assert "3 still frames" in capsys.readouterr().out


def test_a_plan_without_lights_previews_in_white(tmp_path):
    plan = tmp_path / "plan.npz"
    np.savez(plan, positions=np.random.default_rng(0).uniform(0, 20, (50, 4, 3)), dt=np.float64(0.04),
             assignment=np.arange(4))
    source = load_preview_source(plan)
    assert source.name == "plan" and source.colors.shape == (50, 4, 3)
    assert set(preview_figure(source).frames[0].data[0].marker.color) == {"#ebebeb"}


def test_a_directory_that_is_no_showdir_is_an_input_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="empty"):
        load_preview_source(tmp_path / "empty")
    assert main(["preview", str(tmp_path / "empty"), "-o", str(tmp_path / "x.html")]) == 2


@pytest.mark.parametrize(
    "content, message",
    [
        (None, "no such file"),
        ({"dt": 0.04}, "missing key 'positions'"),
        ({"positions": np.zeros((3, 2)), "dt": 0.04}, "must be (steps, n, 3)"),
        ({"positions": np.zeros((3, 2, 3)), "dt": 0.0}, "dt must be > 0"),
        ({"positions": np.full((3, 2, 3), np.nan), "dt": 0.04}, "NaN or inf"),
    ],
)
def test_bad_input_is_one_line_naming_the_file(tmp_path, content, message, capsys):
    path = tmp_path / "bad.npz"
    if content is not None:
        np.savez(path, **content)
    with pytest.raises(PreviewError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_preview_source(path)
    assert main(["preview", str(path), "-o", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and len(err.strip().splitlines()) == 1
