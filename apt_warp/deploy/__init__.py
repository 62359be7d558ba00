"""The deployment kit: what a robot (or another simulator) needs to run the exported graphs.

numpy and onnxruntime only (no torch, Warp or Newton): :class:`Readings` (one step's raw sensor
readings), :class:`ObservationBuilder` (every history, flag and clock of the 171-d observation, the
LiDAR binning, the depth stack), :class:`Controller` (the graph at 100 Hz, the 2 Hz gait hold, the
GRU state, the 400 Hz torque law), :mod:`~apt_warp.deploy.sensors` (the sensor conventions).
docs/deploy.md is the user guide.
"""

from apt_warp.deploy.controller import Controller, onnx_session
from apt_warp.deploy.gait import GaitSchedule
from apt_warp.deploy.motor import pd_torque, speed_limited_torque
from apt_warp.deploy.observation import ObservationBuilder, Readings
from apt_warp.deploy.spec import PolicySpec

__all__ = ["Controller", "GaitSchedule", "ObservationBuilder", "PolicySpec", "Readings", "onnx_session", "pd_torque",
           "speed_limited_torque"]
