"""Open-loop replay of a dataset gait cycle through the frozen decoders, and the numbers of a rollout.

``bench/decoder_probe.py`` asks whether the replay walks; behaviour cloning (:mod:`apt_warp.rl.bc`)
copies it onto the teacher actor. A cycle is the dataset trajectory of one gait nearest a speed
(:func:`cycle_of`); its latents are the TVAE encoder's mu of every 3-frame window (:func:`encode_cycle`),
its aux action moves the PD target onto the cycle's joint angles (:func:`cycle_aux`), and
:func:`start_from_cycle` puts worlds in dataset frames.
"""

from __future__ import annotations

import numpy as np


class RewardTally:
    """The env seen by :func:`apt_warp.eval.rollout.rollout`, summing each world's reward and
    weighted S3 terms (``terms`` [N, K], order of ``REWARD_TERMS``, per policy step as the env adds
    them) while it is alive (the rollout freezes a world at its first done); ``ret`` is its return:
    the reward of every step it lived, the terminating step and its penalty included. ``recomposed``
    [N, len(temperatures_per_s)] sums, over the same steps as ``terms``, the reward that the 'exp'
    composition would give those terms at each temperature T [1/s] (:func:`apt_warp.env.rewards.compose_reward`),
    each weighted term first multiplied by its ``term_scales`` entry (a term's weight times the scale; 1 for the
    terms not named). ``keep_steps`` also keeps each step's unscaled weighted terms of the living worlds on the
    CPU (``steps()`` [S, N, K], zero once a world is frozen), so that :func:`recompose_steps` can price the same
    steps under any scales and temperatures later without another rollout."""

    def __init__(self, env, temperatures_per_s: tuple[float, ...] = (), term_scales: dict[str, float] | None = None,
                 keep_steps: bool = False):
        import torch

        from apt_warp.env.rewards import compose_reward
        from kernels.rewards import NUM_REWARD_TERMS

        self._env = env
        self.alive = torch.ones(env.num_envs, dtype=torch.bool, device=env.device)
        self.reward = torch.zeros(env.num_envs, device=env.device)
        self.ret = torch.zeros(env.num_envs, device=env.device)
        self.terms = torch.zeros(env.num_envs, NUM_REWARD_TERMS, device=env.device)
        self._compose = compose_reward
        self.temperatures_per_s = tuple(float(t) for t in temperatures_per_s)
        self.recomposed = torch.zeros(env.num_envs, len(self.temperatures_per_s), device=env.device)
        self.term_scales = dict(term_scales or {})
        self._scale = term_scale_vector(self.term_scales, device=env.device)
        self._kept: list | None = [] if keep_steps else None  # on the env's device: no copy in the step loop

    def steps(self):
        """The kept steps' weighted terms [S, N, K] on the CPU (``keep_steps=True``)."""
        import torch

        if self._kept is None:
            raise ValueError("RewardTally(keep_steps=True) keeps the steps")
        return torch.stack(self._kept).cpu() if self._kept else torch.zeros(0, *self.terms.shape)

    def __getattr__(self, name):
        return getattr(self._env, name)

    @property
    def lin_vel(self):
        from kernels.rewards import TERM_INDEX

        return self.terms[:, TERM_INDEX["lin_vel_tracking"]]

    def step(self, actions):
        env = self._env
        before = env.b.episode_sums.clone()
        obs, rew, done, extras = env.step(actions)
        # a done world's sums were reset in step(): its last terms are lost, and it is frozen anyway
        ok = (self.alive & ~done).float()
        weighted = env.b.episode_sums - before
        live = weighted * ok.view(-1, 1)
        self.terms += live
        if self._kept is not None:
            self._kept.append(live)
        scaled = weighted * self._scale if self.term_scales else weighted
        for j, t in enumerate(self.temperatures_per_s):
            self.recomposed[:, j] += self._compose(scaled, env.composed_terms, "exp", t, env.cfg.policy_dt_s) * ok
        self.reward += rew * ok
        self.ret += rew * self.alive.float()
        self.alive &= ~done
        return obs, rew, done, extras


def term_scale_vector(term_scales: dict[str, float], terms: list[str] | None = None, device="cpu"):
    """[K] in the order of ``terms`` (default: ``REWARD_TERMS``'): each named term's scale, 1 for the others;
    ValueError for a name that is not among them."""
    import torch

    from kernels.rewards import REWARD_TERMS

    names = [t for t, _w in REWARD_TERMS] if terms is None else list(terms)
    unknown = set(term_scales) - set(names)
    if unknown:
        raise ValueError(f"term_scales: no reward term {sorted(unknown)}; the terms: {names}")
    scale = torch.ones(len(names), device=device)
    for name, k in term_scales.items():
        scale[names.index(name)] = float(k)
    return scale


def recompose_steps(steps, composed, temperature_per_s: float, policy_dt_s: float, scale=None):
    """Each world's return [N] under the 'exp' composition at ``temperature_per_s`` [1/s] of the kept weighted
    terms ``steps`` [S, N, K] (:meth:`RewardTally.steps`), each term first multiplied by ``scale`` [K] (None: 1);
    ``composed`` [K] as in :func:`apt_warp.env.rewards.compose_reward`. A frozen world's zero rows add nothing."""
    from apt_warp.env.rewards import compose_reward

    w = steps if scale is None else steps * scale
    return compose_reward(w, composed, "exp", temperature_per_s, policy_dt_s).sum(dim=0)


def cycle_of(ds, gait: str, speed: float) -> dict:
    """The trajectory of ``gait`` nearest to ``speed``: raw states [L, 69], torques [L, 12], speed."""
    from apt_warp.layouts import GAIT_ID

    idx = np.nonzero(ds.gait == GAIT_ID[gait])[0]
    i = idx[np.argmin(np.abs(ds.speed[idx] - speed))]
    s, n = int(ds.start[i]), int(ds.length[i])
    return {"states": ds.states[s:s + n], "torques": ds.torques[s:s + n], "speed": float(ds.speed[i]), "length": n}


def encode_cycle(encoder, decoders, cyc: dict, gait: str) -> tuple[np.ndarray, float]:
    """mu of every (wrapped) 3-frame window of the cycle [L, 16], and the decoders' torque RMSE on it [N m]."""
    import torch

    from apt_warp.layouts import GAIT_ID

    n = cyc["length"]
    rows = (np.arange(n)[:, None] + np.arange(3)[None, :]) % n
    with torch.no_grad():
        mu, _ = encoder(torch.as_tensor(cyc["states"][rows]))
        tau = decoders(mu, torch.full((n,), GAIT_ID[gait], dtype=torch.long))
    rmse = float(torch.sqrt(((tau - torch.as_tensor(cyc["torques"])) ** 2).mean()))
    return mu.numpy(), rmse


def start_from_cycle(env, frame: np.ndarray) -> None:
    """Put the worlds in the state of dataset frames (69-d, MOTION_STATE; one frame [69] for all worlds or
    one per world [N, 69]), as the env's reference-frame reset does: body height above the flat eval
    ground (z = 0), pitch from the projected gravity, roll and yaw 0, body-frame velocities rotated to
    the world, joint angles and rates."""
    import torch

    from apt_warp.env.reference import ReferenceFrames

    n = env.num_envs
    frames = np.broadcast_to(np.asarray(frame, dtype=np.float32), (n, frame.shape[-1]))
    ref = ReferenceFrames.from_states(frames, np.zeros(n))
    origins = env.sim.joint_q[:, :3].clone()
    origins[:, 2] = 0.0
    q, qd = ref.sim_state(torch.arange(n), torch.zeros(n), origins)
    env.sim.reset_worlds(torch.ones(n, dtype=torch.bool, device=env.device), q, qd)


def cycle_aux(cyc: dict, env) -> np.ndarray:
    """The aux action [L, 12] that moves the PD target onto the cycle's joint angles."""
    from apt_warp.layouts import MOTION_STATE

    q_ref = cyc["states"][:, MOTION_STATE["joint_pos"]]
    return (q_ref - env.sim.spec.q_default_rad[None, :]) / env.sim.cfg.a_scale_rad


def rollout_row(env, tally, out: dict) -> dict:
    """Share alive, time alive, forward speed, reward and linear-velocity tracking per second of a rollout."""
    alive_s = np.maximum(out["time_survived_s"], env.cfg.policy_dt_s)
    return {"survived": float(out["survived"].mean()), "time_survived_s": float(out["time_survived_s"].mean()),
            "forward_speed_m_s": float(np.mean(out["distance_m"] / alive_s)),
            "reward_per_s": float(np.mean(tally.reward.numpy() / alive_s)),
            "lin_vel_tracking_per_s": float(np.mean(tally.lin_vel.numpy() / alive_s))}
