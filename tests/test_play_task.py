"""``train.py --task play``: the shipped teacher walks with the command it is given, into a USD or a null
viewer; the keys change the command within the trained ranges; a bad option is a clear error; the OpenGL
viewer renders offscreen where pyglet is installed (skipped otherwise)."""

import re

import pytest
import torch

from apt_warp.cli import main
from apt_warp.usage import UsageError
from apt_warp.eval.play import KEYS, PlayCommand

torch.set_num_threads(1)

STATUS = re.compile(r"measured vx ([+-][\d.]+) vy ([+-][\d.]+) m/s yaw ([+-][\d.]+) rad/s")


def test_keys_change_the_command_within_the_trained_ranges():
    c = PlayCommand(vx_m_s=1.0, vx_range_m_s=(-1.0, 2.0), vy_range_m_s=(-0.5, 0.5), max_yaw_rate_rad_s=1.0)
    for key in "iii":
        c.press(key)
    assert c.vx_m_s == 2.0  # 1 + 0.5 + 0.5, then held at the top of the range
    c.press("k")
    assert c.vx_m_s == 1.5
    for key in "jjj":
        c.press(key)
    assert c.vy_m_s == 0.5
    assert c.yaw_rate_rad_s is None  # heading mode until a yaw key
    for key in "ooo":
        c.press(key)
    assert c.yaw_rate_rad_s == -1.0 and "yaw rate -1.00" in c.describe()
    assert [c.press("g") and c.gait for _ in range(4)] == ["trot", "bound", "random", "auto"]
    c.press("b")
    assert c.standing and c.case.speed_m_s == 0.0 and c.describe().startswith("standing")
    c.press("b")
    assert c.case.vx_m_s == 1.5
    c.press("z")
    assert (c.vx_m_s, c.vy_m_s, c.yaw_rate_rad_s) == (0.0, 0.0, 0.0)
    assert not c.press("x") and set(KEYS) >= {"i", "k", "j", "l", "u", "o", "b", "g"}


@pytest.mark.parametrize("argv, message", [
    (["--heading", "0.5", "--yaw-rate", "1"], "--heading and --yaw-rate exclude each other"),
    (["--levels", "3"], "--levels needs --terrain TYPE"),
    (["--terrain", "lava"], "--terrain / --levels: terrain must be one of"),
    (["--terrain", "stairs", "--levels", "11"], "levels 1..10"),
    (["--viewer", "usd", "--out", "x.txt"], "a USD file ends in"),
    (["--viewer", "null", "--out", "x.usdc"], "--viewer null writes nothing"),
    (["--duration", "0"], "--duration must be positive"),
    (["--vx", "nan"], "--vx must be a finite number"),
    (["--checkpoint", "no/such/teacher.pt"], "Train a teacher"),
])
def test_bad_options_are_usage_errors_that_name_them(argv, message, capsys):
    assert main(["--task", "play", *argv]) == 2
    assert message in capsys.readouterr().err


def test_an_unknown_viewer_is_refused_with_the_choices(capsys):
    with pytest.raises(SystemExit):
        main(["--task", "play", "--viewer", "vr"])
    assert "choose from 'auto', 'gl', 'usd', 'null'" in capsys.readouterr().err


def test_gl_viewer_without_a_display_says_what_to_use_instead(monkeypatch):
    from apt_warp.tasks import play

    monkeypatch.setattr(play, "_has_display", lambda: False)
    with pytest.raises(UsageError, match="no display.*--viewer usd --out PATH"):
        play.open_view("gl", None, None, None)


def test_usd_play_writes_the_stage_and_the_robots_walk_forward(tmp_path, capsys):
    from pxr import Usd, UsdGeom

    out = tmp_path / "play.usda"
    assert main(["--task", "play", "--viewer", "usd", "--out", str(out), "--num-envs", "2", "--duration", "1.5"]) == 0
    printed = capsys.readouterr().out
    assert "pretrained/teacher_gpu/teacher_policy.pt" in printed and f"wrote {out}" in printed
    status = [line for line in printed.splitlines() if line.startswith("[play] t ")]
    assert len(status) == 1 and "cmd vx +1.00" in status[0]  # one line per simulated second
    vx, vy, _ = map(float, STATUS.search(status[0]).groups())
    assert vx > 0.5 and abs(vy) < 0.3

    stage = Usd.Stage.Open(str(out))
    assert stage.GetEndTimeCode() == 150  # frame 0 + 1.5 s at 100 Hz
    for env in ("env_000", "env_001"):
        base = UsdGeom.Xformable(stage.GetPrimAtPath(f"/World/robots/{env}/base"))
        start, end = (base.ComputeLocalToWorldTransform(t).ExtractTranslation() for t in (0, 150))
        assert end[0] - start[0] > 0.5 and abs(end[1] - start[1]) < 0.4  # forward along x, the commanded heading


def test_a_yaw_rate_command_turns_the_robots_in_place(capsys):
    assert main(["--task", "play", "--viewer", "null", "--num-envs", "2", "--duration", "2", "--vx", "0",
                 "--yaw-rate", "1.0"]) == 0
    last = [line for line in capsys.readouterr().out.splitlines() if line.startswith("[play] t ")][-1]
    vx, _, yaw = map(float, STATUS.search(last).groups())
    assert "yaw rate +1.00 rad/s" in last and yaw > 0.6 and abs(vx) < 0.3


def test_the_opengl_viewer_renders_the_robots_offscreen():
    pyglet = pytest.importorskip("pyglet")
    pyglet.options["headless"] = True  # EGL, no window; before Newton's viewer imports pyglet's window
    import argparse

    from apt_warp.eval.play import GlView, play
    from apt_warp.tasks.all import SHIPPED_TEACHER
    from apt_warp.tasks.eval import case_env
    from apt_warp.tasks.teacher import match_checkpoint_file_decoders
    from apt_warp.tvae.source import load_decoders

    dec_args = argparse.Namespace(decoders=None, stub_decoders=False, seed=0)
    match_checkpoint_file_decoders(dec_args, SHIPPED_TEACHER)
    command = PlayCommand()
    env, (policy, _, _) = case_env(command.case, load_decoders(dec_args, "cpu"), SHIPPED_TEACHER, num_envs=2,
                                   duration_s=5.0, device="cpu", seed=0, tag="play")
    try:
        view = GlView(env, 1.0, headless=True, num_frames=20)
    except Exception as e:  # no EGL on this machine
        pytest.skip(f"no offscreen OpenGL: {e}")
    pressed = iter([[], ["i"], ["g"]])
    view.pressed = lambda: next(pressed, [])
    summary = play(env, policy, command, view, duration_s=None, log=lambda *_: None)
    image = view.viewer.get_frame().numpy()
    assert summary["steps"] == 19 and command.vx_m_s == 1.5 and command.gait == "trot"
    assert image.std() > 5  # robots and ground, not a blank frame
