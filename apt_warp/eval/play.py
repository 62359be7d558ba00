"""Watching a policy (``train.py --task play``): the eval env stepped in a loop and shown in a viewer, under
a command that the command line sets and the keyboard changes.

:class:`PlayCommand` is the command (vx, vy [m/s] in the base frame; a heading [rad] in the world frame or a
yaw rate [rad/s]; standing; the gait mode of :class:`~apt_warp.eval.rollout.GaitOverride`) and how keys
change it (:data:`KEYS`). The views show the env's Newton state: :class:`GlView` Newton's OpenGL
``ViewerGL`` (a window, keyboard, optional camera that follows robot 0), :class:`UsdView` the repo's USD
rollout writer (:class:`~apt_warp.export.rollout_usd.RolloutUsdWriter`: per-link prims, the trunk
coloured by gait), :class:`NullView` Newton's ``ViewerNull`` (nothing shown: a headless smoke run).
:func:`play` steps the env, holds the command after every step (as the eval's
:func:`~apt_warp.eval.rollout.hold_commands` does) and prints :func:`status_line` once per simulated
second.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import torch

from apt_warp.eval.rollout import GAIT_MODES, EvalCase, GaitOverride, hold_commands

VX_STEP_M_S, VY_STEP_M_S, YAW_STEP_RAD_S = 0.5, 0.25, 0.5
# Newton's own keys: WASD/QE and the arrows move the camera, space pauses, '.' steps, H hides the UI, F frames, Esc quits
KEYS = {
    "i": f"vx + {VX_STEP_M_S:g} m/s", "k": f"vx - {VX_STEP_M_S:g} m/s",
    "j": f"vy + {VY_STEP_M_S:g} m/s (left)", "l": f"vy - {VY_STEP_M_S:g} m/s",
    "u": f"yaw rate + {YAW_STEP_RAD_S:g} rad/s (left)", "o": f"yaw rate - {YAW_STEP_RAD_S:g} rad/s",
    "b": "standing on / off", "g": "gait mode: " + " -> ".join((*GAIT_MODES, GAIT_MODES[0])),
    "c": "camera follows robot 0 on / off", "z": "zero the command (vx, vy, yaw rate)",
}
"""Play keys of the GL viewer, as in Newton's own policy examples (i/k, j/l, u/o)."""


@dataclass
class PlayCommand:
    """The command every robot gets. ``yaw_rate_rad_s`` None: turn toward ``heading_rad`` (the env's heading
    tracking, as in training); a number: that yaw rate, by keeping the heading target ``rate / heading_kp``
    ahead of each robot's yaw. ``standing``: the env's standing mode (zero velocity) whatever vx, vy say.
    ``vx_range_m_s`` / ``vy_range_m_s`` / ``max_yaw_rate_rad_s`` bound what the keys reach (the trained ranges)."""

    vx_m_s: float = 1.0
    vy_m_s: float = 0.0
    heading_rad: float = 0.0
    yaw_rate_rad_s: float | None = None
    standing: bool = False
    gait: str = "auto"
    vx_range_m_s: tuple[float, float] = (-1.0, 7.0)
    vy_range_m_s: tuple[float, float] = (-1.0, 1.0)
    max_yaw_rate_rad_s: float = 1.5

    def press(self, key: str) -> bool:
        """Apply one key of :data:`KEYS` (not ``c``, which is the view's); True if the command changed."""
        clamp = lambda x, lo, hi: round(min(max(x, lo), hi), 6)  # noqa: E731
        rate = self.yaw_rate_rad_s or 0.0
        if key in ("i", "k"):
            self.vx_m_s = clamp(self.vx_m_s + (VX_STEP_M_S if key == "i" else -VX_STEP_M_S), *self.vx_range_m_s)
        elif key in ("j", "l"):
            self.vy_m_s = clamp(self.vy_m_s + (VY_STEP_M_S if key == "j" else -VY_STEP_M_S), *self.vy_range_m_s)
        elif key in ("u", "o"):
            top = self.max_yaw_rate_rad_s
            self.yaw_rate_rad_s = clamp(rate + (YAW_STEP_RAD_S if key == "u" else -YAW_STEP_RAD_S), -top, top)
        elif key == "b":
            self.standing = not self.standing
        elif key == "g":
            self.gait = GAIT_MODES[(GAIT_MODES.index(self.gait) + 1) % len(GAIT_MODES)]
        elif key == "z":
            self.vx_m_s, self.vy_m_s, self.yaw_rate_rad_s = 0.0, 0.0, 0.0
        else:
            return False
        return True

    @property
    def case(self) -> EvalCase:
        """The eval case of this command (heading mode; zero speed while standing)."""
        v = (0.0, 0.0) if self.standing else (self.vx_m_s, self.vy_m_s)
        return EvalCase(vx_m_s=v[0], vy_m_s=v[1], heading_rad=self.heading_rad, tau_dec_scale=1.0, gait=self.gait)

    def hold(self, env) -> None:
        """Write the command into the env's sampler (after every step, i.e. after its resets)."""
        case = self.case
        hold_commands(env, case)
        if self.yaw_rate_rad_s is not None and not self.standing:
            c = env.commands
            c.heading.copy_(env.b.yaw + self.yaw_rate_rad_s / env.cfg.commands.heading_kp)
            c.standing.fill_(case.speed_m_s == 0.0 and self.yaw_rate_rad_s == 0.0)

    def describe(self) -> str:
        turn = f"heading {self.heading_rad:+.2f} rad" if self.yaw_rate_rad_s is None else \
            f"yaw rate {self.yaw_rate_rad_s:+.2f} rad/s"
        return ("standing" if self.standing else f"vx {self.vx_m_s:+.2f} vy {self.vy_m_s:+.2f} m/s, {turn}") + \
            f", gait {self.gait}"


class NullView:
    """Newton's ``ViewerNull``: the state is logged, nothing is drawn (a headless smoke run)."""

    keyboard = False

    def __init__(self, env, num_frames: int) -> None:
        import newton.viewer

        self.viewer = newton.viewer.ViewerNull(num_frames=num_frames)
        self.viewer.set_model(env.sim.model)

    def running(self) -> bool:
        return self.viewer.is_running()

    def paused(self) -> bool:
        return False

    def pressed(self) -> list[str]:
        return []

    def show(self, env, t_s: float) -> None:
        self.viewer.begin_frame(t_s)
        self.viewer.log_state(env.sim.state_0)
        self.viewer.end_frame()

    def close(self) -> str:
        self.viewer.close()
        return "nothing written (--viewer null)"


class GlView(NullView):
    """Newton's OpenGL ``ViewerGL``: a window (needs a display and pyglet), the play keys polled every frame,
    real-time pacing; robots on the flat plane (all at the origin) are shown ``spacing_m`` apart along y.
    ``headless`` (pyglet's EGL context, no window, no keys; set ``pyglet.options["headless"]`` before Newton
    imports pyglet) renders ``num_frames`` frames offscreen: the test of this path on a machine without a display."""

    keyboard = True
    FOLLOW_OFFSET_M = (-2.5, -2.5, 1.5)  # camera position from robot 0 while following [m]

    def __init__(self, env, spacing_m: float, headless: bool = False, num_frames: int | None = None) -> None:
        import newton.viewer

        # raises where there is no display or no pyglet
        self.viewer = newton.viewer.ViewerGL(headless=headless, num_frames=num_frames)
        self.viewer.set_model(env.sim.model)
        self.viewer.set_world_offsets((0.0, spacing_m if env.terrain is None else 0.0, 0.0))
        self.follow, self._down = True, {k: False for k in KEYS}
        self._offsets = self.viewer.world_offsets.numpy() if self.viewer.world_offsets is not None else None

    def running(self) -> bool:
        return self.viewer.is_running()

    def paused(self) -> bool:
        return not self.viewer.should_step()

    def pressed(self) -> list[str]:
        """Keys that went down since the last call (edge-triggered)."""
        out = []
        for k in self._down:
            down = bool(self.viewer.is_key_down(k))
            if down and not self._down[k]:
                out.append(k)
            self._down[k] = down
        if "c" in out:
            self.follow = not self.follow
        return [k for k in out if k != "c"]

    def show(self, env, t_s: float) -> None:
        if self.follow:
            p = env.sim.base_pos_w[0].detach().cpu().numpy() + (0.0 if self._offsets is None else self._offsets[0])
            dx, dy, dz = self.FOLLOW_OFFSET_M
            yaw_deg = math.degrees(math.atan2(-dy, -dx))
            pitch_deg = -math.degrees(math.atan2(dz, math.hypot(dx, dy)))
            self.viewer.set_camera((float(p[0] + dx), float(p[1] + dy), float(p[2] + dz)), pitch_deg, yaw_deg)
        super().show(env, t_s)

    def close(self) -> str:
        self.viewer.close()
        return "window closed"


class UsdView:
    """The repo's USD rollout writer: one time code per policy step, written on :meth:`close`."""

    keyboard = False

    def __init__(self, env, path, num_frames: int) -> None:
        from apt_warp.export.rollout_usd import RolloutUsdWriter, auto_terrain_stride

        stride = 1 if env.terrain is None else auto_terrain_stride(env.terrain)
        self.writer = RolloutUsdWriter(path, env.sim.model, env.num_envs, 1.0 / env.cfg.policy_dt_s,
                                       terrain=env.terrain, terrain_stride=stride)
        self.num_frames = num_frames

    def running(self) -> bool:
        return self.writer.num_frames < self.num_frames

    def paused(self) -> bool:
        return False

    def pressed(self) -> list[str]:
        return []

    def show(self, env, t_s: float) -> None:
        self.writer.add_frame(env.sim.state_0.body_q.numpy(), env.b.psi.detach().cpu().numpy())

    def close(self) -> str:
        path = self.writer.close()
        return f"wrote {path} ({self.writer.num_frames} frames, {path.stat().st_size / 1e6:.2f} MB)"


def status_line(t_s: float, command: PlayCommand, vel_b: np.ndarray, bound: float, resets: int) -> str:
    """One line: time, command, measured base velocity (vx, vy [m/s], yaw rate [rad/s]; mean over the
    robots and the last second), the share of bound steps, resets so far (falls and time-outs)."""
    return (f"[play] t {t_s:6.1f} s | cmd {command.describe()} | measured vx {vel_b[0]:+.2f} vy {vel_b[1]:+.2f} m/s "
            f"yaw {vel_b[2]:+.2f} rad/s | bound {100 * bound:3.0f} % | resets {resets}")


def play(env, policy, command: PlayCommand, view, *, duration_s: float | None, realtime: bool = False,
         seed: int = 0, log=print) -> dict:
    """Step ``env`` under ``policy`` and ``command`` until ``view`` stops or ``duration_s`` (None: no limit)
    of simulated time; the keys the view reports change the command. Prints a status line every simulated
    second; ``realtime`` sleeps so that the simulation runs no faster than the wall clock. Returns a
    summary: steps, resets (falls and time-outs: such a robot restarts at the spawn), start and end base
    positions [N, 3], the last status' measured velocity, what the view wrote."""
    dev, n, dt = env.device, env.num_envs, env.cfg.policy_dt_s
    per_second = max(1, int(round(1.0 / dt)))
    gen = torch.Generator(device=dev).manual_seed(seed)
    override = GaitOverride(command.gait, n, dev, gen)
    vel_sum, bound_sum = torch.zeros(3, device=dev), torch.zeros((), device=dev)
    steps, resets, window, measured = 0, 0, 0, np.zeros(3)
    start_pos = env.sim.base_pos_w.detach().cpu().numpy().copy()
    command.hold(env)
    obs = env.get_observations()
    view.show(env, 0.0)
    t0 = time.perf_counter()
    while view.running() and (duration_s is None or steps * dt < duration_s - 1e-9):
        for key in view.pressed():
            if command.press(key):
                if command.gait != override.mode:
                    override = GaitOverride(command.gait, n, dev, gen)
                log(f"[play] key {key}: {command.describe()}")
        if view.paused():
            view.show(env, steps * dt)
            continue
        with torch.no_grad():
            actions = policy(obs)
        obs, _, done, _ = env.step(override(actions, env))
        if hasattr(policy, "reset"):
            policy.reset(done)
        command.hold(env)
        steps += 1
        window += 1
        resets += int(done.sum())  # a sync per step; the play loop is not a benchmark
        vel_sum += torch.cat([env.b.lin_vel_b[:, :2], env.b.ang_vel_b[:, 2:3]], dim=1).mean(dim=0)
        bound_sum += env.b.psi.float().mean()
        view.show(env, steps * dt)
        if steps % per_second == 0:
            measured = (vel_sum / window).cpu().numpy()
            log(status_line(steps * dt, command, measured, float(bound_sum) / window, resets))
            vel_sum.zero_(), bound_sum.zero_()
            window = 0
        if realtime:
            ahead = steps * dt - (time.perf_counter() - t0)
            if ahead > 0:
                time.sleep(ahead)
    if window and not steps % per_second == 0:
        measured = (vel_sum / window).cpu().numpy()
    return {"steps": steps, "sim_s": steps * dt, "resets": resets, "start_pos_m": start_pos,
            "end_pos_m": env.sim.base_pos_w.detach().cpu().numpy().copy(), "measured_vel_b": measured,
            "wrote": view.close()}
