"""The animation and ``wmr-control animate``."""

from __future__ import annotations

import os
import sys

import matplotlib
import numpy as np
import pytest
from PIL import Image

matplotlib.use("Agg")

from wmr_control.cli.main import main  # noqa: E402
from wmr_control.loop.simulate import run_scenario  # noqa: E402
from wmr_control.output import animate as animate_module  # noqa: E402
from wmr_control.output.animate import animate, check_output_path  # noqa: E402


@pytest.fixture(scope="module")
def runs():
    return {c: run_scenario("sim1", c, t_final=1.0, dt=0.02) for c in ("oasmc", "asmc")}


def test_gif_frames_follow_the_robots(runs, tmp_path):
    path = tmp_path / "a.gif"
    anim = animate(runs, path, fps=5, trail=None)
    np.testing.assert_allclose(anim.frame_times, np.linspace(0, 1, 6))
    with Image.open(path) as im:
        assert im.format == "GIF" and im.n_frames == 6
        frames = []
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB"), dtype=int))
    assert np.abs(frames[0] - frames[-1]).sum() > 0  # the robots moved
    assert [p.name for p in tmp_path.iterdir()] == ["a.gif"]  # no temporary file left
    mask = os.umask(0)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask  # not mkstemp's 0o600


@pytest.mark.filterwarnings("ignore:Animation was deleted")
def test_robot_drawn_to_scale_at_each_frame(runs):
    anim = animate(runs["oasmc"], fps=5)
    fig = anim._fig
    ax = fig.axes[0]
    body, wheel_r, wheel_l, heading = ax.patches[:4]
    res = runs["oasmc"]
    anim._func(5)  # the last frame, t = 1 s
    x, y = res["x"][-1], res["y"][-1]
    centre_r = wheel_r.get_xy()[:4].mean(axis=0)
    centre_l = wheel_l.get_xy()[:4].mean(axis=0)
    assert np.linalg.norm(centre_r - centre_l) == pytest.approx(2 * 0.145)
    np.testing.assert_allclose((centre_r + centre_l) / 2, [x, y], atol=1e-9)
    length = np.linalg.norm(wheel_r.get_xy()[1] - wheel_r.get_xy()[0])
    assert length == pytest.approx(2 * 0.08)
    assert ax.get_title(loc="left") == "Simulation I, OASMC    t =  1.00 s"
    trail = [line for line in ax.get_lines() if line.get_color() == "tab:blue"][0]
    assert trail.get_xdata()[-1] == pytest.approx(x)


@pytest.mark.filterwarnings("ignore:Animation was deleted")
def test_to_jshtml_for_notebooks(runs):
    html = animate(runs["asmc"], fps=2).to_jshtml()
    assert "<img" in html and "anim" in html.lower()


def test_bad_paths_refused_before_anything(tmp_path):
    with pytest.raises(ValueError, match="use .gif or .mp4"):
        check_output_path(tmp_path / "a.png")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        check_output_path(tmp_path / "no" / "a.gif")
    with pytest.raises(IsADirectoryError):
        (tmp_path / "d.gif").mkdir()
        check_output_path(tmp_path / "d.gif")


def test_mp4_needs_ffmpeg(tmp_path, monkeypatch):
    from matplotlib import animation

    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    with pytest.raises(ValueError, match="needs ffmpeg"):
        check_output_path(tmp_path / "a.mp4")


def test_cli_checks_the_output_before_simulating(tmp_path, capsys, monkeypatch):
    def no_simulation(*args, **kwargs):
        raise AssertionError("simulated before checking the output path")

    monkeypatch.setattr(sys.modules["wmr_control.loop.simulate"], "run_scenario", no_simulation)
    status = main(
        ["animate", "--scenario", "sim1", "--out", str(tmp_path / "missing" / "sim1.gif")]
    )
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "does not exist" in err
    gif = str(tmp_path / "a.gif")
    bad = {
        "--controller": ["--controller", "oasmc,pid"],
        "--scenario": ["--scenario", "sim9"],
        ".gif or .mp4": ["--out", str(tmp_path / "a.txt")],
        "--fps 0": ["--fps", "0", "--out", gif],
        "at most 50": ["--fps", "51", "--out", gif],
        "memory budget": ["--fps", "50", "--speed", "0.5", "--out", gif],
        "--speed": ["--speed", "nan", "--out", gif],
        "--t-final": ["--t-final", "-1", "--out", gif],
        "twice": ["--controller", "asmc,asmc", "--out", gif],
    }
    for needle, argv in bad.items():
        assert main(["animate", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and needle in err, (argv, err)
    assert list(tmp_path.iterdir()) == []


def test_cli_old_positional_scenario_is_one_clear_line(tmp_path, capsys, monkeypatch):
    def no_simulation(*args, **kwargs):
        raise AssertionError("simulated")

    monkeypatch.setattr(sys.modules["wmr_control.loop.simulate"], "run_scenario", no_simulation)
    assert main(["animate", "sim1", "--out", str(tmp_path / "a.gif")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--scenario sim1" in err


@pytest.mark.filterwarnings("ignore:Animation was deleted")
def test_frame_limits(runs):
    from wmr_control.output.animate import MAX_FPS, MEMORY_BUDGET, check_frames, frame_count

    assert MAX_FPS[".gif"] == 50  # 2 cs: the shortest delay GIF viewers play
    check_frames(frame_count(20.0, 50), 50, ".gif")  # 1001 frames of 1 MiB: within 1 GiB
    with pytest.raises(ValueError, match="at most 50"):
        check_frames(11, 51, ".gif")
    check_frames(11, 60, ".mp4")
    most = MEMORY_BUDGET // (4 * 512 * 512)
    check_frames(most, 10, None)
    with pytest.raises(ValueError, match=f"memory budget of 1 GiB \\({most} frames\\)"):
        check_frames(most + 1, 10, None)
    # animate() itself refuses before drawing: a bigger frame, fewer frames
    with pytest.raises(ValueError, match="memory budget"):
        animate(runs, fps=50, speed=0.01, dpi=80)
    with pytest.raises(ValueError, match="at most 50"):
        animate(runs, "x.gif", fps=60)


def test_writing_shows_progress_over_frames(runs, tmp_path, capsys):
    animate(runs["oasmc"], tmp_path / "p.gif", fps=5)
    err = capsys.readouterr().err
    assert "rendering 6 frames into" in err and "done in" in err
    animate(runs["oasmc"], tmp_path / "q.gif", fps=5, progress=False)
    assert "rendering" not in capsys.readouterr().err


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_cli_unwritable_folder(tmp_path, capsys):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        assert main(["animate", "--scenario", "sim1", "--out", str(folder / "a.gif")]) == 2
        assert "not writable" in capsys.readouterr().err
    finally:
        folder.chmod(0o700)


def test_cli_writes_a_gif(tmp_path, capsys):
    out = tmp_path / "both.gif"
    status = main(
        ["animate", "--scenario", "sim2", "--controller", "oasmc,asmc", "--out", str(out)]
        + ["--t-final", "0.5", "--fps", "4"]
    )
    assert status == 0
    assert "animation written to" in capsys.readouterr().out
    with Image.open(out) as im:
        assert im.n_frames == 3


@pytest.mark.filterwarnings("ignore:Animation was deleted")
def test_options_validated(runs):
    with pytest.raises(ValueError, match="fps"):
        animate(runs, fps=0)
    with pytest.raises(ValueError, match="t_final"):
        animate(runs, t_final=0.0)
    assert len(animate(runs, fps=10, t_final=0.5).frame_times) == 6
    assert animate_module.WRITERS[".gif"] == "pillow"


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"fps": True}, r"fps = True is invalid: must be a real number, not a bool"),
        ({"fps": False}, r"fps = False is invalid"),
        ({"fps": -3}, r"fps = -3 is invalid"),
        ({"fps": 2.5}, r"fps = 2.5 is invalid"),
        ({"fps": float("inf")}, r"fps = inf is invalid"),
        ({"speed": True}, r"speed = True is invalid"),
        ({"speed": -1.0}, r"speed = -1.0 is invalid: must be a finite number > 0"),
        ({"fps": 0}, r"fps = 0 is invalid: must be a positive int"),
        ({"speed": float("nan")}, r"speed = nan is invalid"),
        ({"speed": "2"}, r"speed = '2' is invalid"),
        ({"t_final": True}, r"t_final = True is invalid"),
        ({"t_final": float("inf")}, r"t_final = inf is invalid"),
    ],
)
def test_bools_and_non_finite_options_are_refused_by_name(runs, kwargs, match):
    with pytest.raises(ValueError, match=match):
        animate(runs, **kwargs)
    with pytest.raises(ValueError, match=r"fps = True is invalid"):
        animate_module.check_frames(10, True, ".gif")
