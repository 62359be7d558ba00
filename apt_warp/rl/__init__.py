"""Teacher RL on rsl-rl 5.5 (SPEC 7): the APT action head, the perceptive actor with its concurrent
estimator, PPO with the paper's extra loss terms, and a runner with exact-resume checkpoints.

Submodules import torch and rsl-rl; importing this package does not.

* :mod:`apt_warp.rl.distribution` -- :class:`AptGaussianDistribution` (per-component log-std; its
  ``entropy`` carries the weighted entropy and the paper's regularisers, see ``docs/teacher.md``)
* :mod:`apt_warp.rl.models` -- :class:`AptActor` (extero encoder + concurrent estimator + MLP)
* :mod:`apt_warp.rl.ppo` -- :class:`AptPPO` (trains the estimator from the rollout storage, logs terms)
* :mod:`apt_warp.rl.runner` -- :class:`AptRunner` (reward-schedule iteration, staged curriculum,
  checkpoints with env state and RNG, exact ``--resume``)
* :mod:`apt_warp.rl.config` -- :class:`TeacherConfig` (table S4) and its presets
* :mod:`apt_warp.rl.fake_env` -- a small VecEnv with the real observation layout, for tests
"""
