"""Sim-to-sim: an exported graph driving the robot in plain MuJoCo on the CPU, through the deploy kit only
(:mod:`apt_warp.deploy`). :mod:`~apt_warp.sim2sim.world` builds and reads the MuJoCo robots,
:mod:`~apt_warp.sim2sim.course` puts the eval's terrain lanes in as a heightfield,
:mod:`~apt_warp.sim2sim.rollout` runs one command and measures it as ``--task eval`` does,
:mod:`~apt_warp.sim2sim.usd` writes a run as a USD stage."""
