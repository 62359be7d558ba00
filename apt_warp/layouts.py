"""Named-slice layouts of every flat vector the pipeline passes around.

One home for each dimension: the motion dataset, the TVAE, the env observations and the action
all import their layout from here. A layout is an ordered list of (name, size) fields.
"""

from __future__ import annotations

from dataclasses import dataclass

from kernels.sensor_layout import NUM_HEIGHT_SAMPLES, LidarConfig  # the sensor geometry lives there
from robots import NUM_JOINTS, NUM_LEGS


@dataclass(frozen=True)
class Layout:
    name: str
    fields: tuple[tuple[str, int], ...]

    @property
    def dim(self) -> int:
        return sum(size for _, size in self.fields)

    @property
    def slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for field, size in self.fields:
            out[field] = slice(start, start + size)
            start += size
        return out

    def __getitem__(self, field: str) -> slice:
        try:
            return self.slices[field]
        except KeyError:
            raise KeyError(f"{self.name} has no field {field!r}; fields: {[f for f, _ in self.fields]}") from None

    def names(self) -> list[str]:
        return [f for f, _ in self.fields]


# The 69-d state of the motion dataset and the TVAE encoder input (SPEC section 4, the first 11 rows
# of table S1). Velocities are in the base (body) frame; joint positions are absolute angles [rad].
MOTION_STATE = Layout(
    "motion_state",
    (
        ("base_lin_vel_b", 3),  # [m/s]
        ("base_ang_vel_b", 3),  # [rad/s]
        ("base_height", 1),  # [m] above the ground under the base
        ("foot_height", NUM_LEGS),  # [m] foot sphere bottom above ground
        ("foot_contact", NUM_LEGS),  # 0/1 (dataset) or probability (estimator)
        ("command_vel", 3),  # (vx [m/s], vy [m/s], yaw rate [rad/s])
        ("projected_gravity", 3),  # unit gravity in the base frame
        ("joint_pos", NUM_JOINTS),  # [rad]
        ("joint_vel", NUM_JOINTS),  # [rad/s]
        ("joint_pos_hist2", NUM_JOINTS),  # q two policy steps ago [rad]
        ("joint_vel_hist2", NUM_JOINTS),  # qd two policy steps ago [rad/s]
    ),
)
assert MOTION_STATE.dim == 69

# The 12-d torque the decoders output, in the project joint order [N m].
TORQUE_DIM = NUM_JOINTS

# The 29-d policy action (SPEC section 3, 7).
ACTION = Layout("action", (("latent", 16), ("aux", NUM_JOINTS), ("gait_logit", 1)))
assert ACTION.dim == 29
LATENT_DIM = ACTION.fields[0][1]
ACTION_CLIP = 10.0  # the env clamps every action entry to +-this (NaN -> 0) before using it; the ONNX graph does not

# Gait ids used by the dataset, the decoders and the env. The RL action head selects between the
# first two (a_gait < 0.5 -> trot, >= 0.5 -> bound); the others exist for the paper's gait study.
GAITS: tuple[str, ...] = ("trot", "bound", "pace", "gallop", "pronk")
GAIT_ID = {name: i for i, name in enumerate(GAITS)}
DECODER_GAITS: tuple[str, ...] = GAITS[:2]


# ---------------------------------------------------------------------------------------------
# Environment observations (table S1). The env returns a TensorDict with these groups.
# In POLICY the four estimated quantities are zero placeholders: the actor's concurrent estimator
# writes its estimates there (the policy never sees the truths); ESTIMATOR_TARGET holds the truths
# the estimator regresses, and CRITIC carries the truths in the same slots.
PROPRIO = Layout(
    "proprio",
    (
        ("base_lin_vel_b", 3),  # estimated [m/s]
        ("base_ang_vel_b", 3),  # [rad/s]
        ("base_height", 1),  # estimated [m] above the terrain under the base
        ("foot_height", NUM_LEGS),  # estimated [m]
        ("foot_contact", NUM_LEGS),  # estimated contact probability
        ("command_vel", 3),  # (vx [m/s], vy [m/s], yaw rate [rad/s])
        ("projected_gravity", 3),
        ("joint_pos", NUM_JOINTS),  # q - q_default [rad]
        ("joint_vel", NUM_JOINTS),  # [rad/s]
        ("joint_pos_hist2", NUM_JOINTS),
        ("joint_vel_hist2", NUM_JOINTS),
        ("joint_torque", NUM_JOINTS),  # applied torque [N m]
        ("joint_torque_hist2", NUM_JOINTS),
        ("aux_action", NUM_JOINTS),
        ("aux_action_hist2", NUM_JOINTS),
    ),
)
assert PROPRIO.dim == 117

GAIT_HISTORY = 10  # entries at the 2 Hz switch instants (5 s)
GAIT_OBS = Layout(
    "gait_obs",
    (
        ("selected_gait_history", GAIT_HISTORY),  # psi at the last 10 switch instants (0 trot, 1 bound), oldest first
        ("gait_output_history", GAIT_HISTORY),  # a_gait at the last 10 switch instants, oldest first
        ("latent_action", LATENT_DIM),
        ("latent_action_hist2", LATENT_DIM),
        ("is_gait_selected", 1),  # 1 on the steps whose gait logit the env reads (2 Hz, from step 0)
        ("gait_output", 1),  # a_gait of the previous action (0 at an episode's start)
    ),
)
assert GAIT_OBS.dim == 54

POLICY = Layout("policy", PROPRIO.fields + GAIT_OBS.fields)
assert POLICY.dim == 171
ESTIMATED_FIELDS: tuple[str, ...] = ("base_lin_vel_b", "base_height", "foot_height", "foot_contact")
ESTIMATOR_TARGET = Layout("estimator_target", tuple((f, POLICY[f].stop - POLICY[f].start) for f in ESTIMATED_FIELDS))
assert ESTIMATOR_TARGET.dim == 12

NUM_LIDAR_BINS = LidarConfig.num_bins  # 45 bins, 0.6 .. 5.0 m
EXTERO = Layout("extero", (("height_samples", NUM_HEIGHT_SAMPLES), ("lidar", NUM_LIDAR_BINS)))
assert EXTERO.dim == 255
EXTERO_LATENT_DIM = 32  # teacher extero encoder output; policy input 171 + 32 = 203 (S1)
DEPTH_OBS_HW = (58, 87)  # the student's depth images as its CNN sees them (rendered 106 x 60; paper, S5) [px]
DEPTH_FRAMES = 10  # depth images stacked for the student's CNN (paper: a history of 10 steps)

PRIVILEGED = Layout(
    "privileged",
    (
        ("friction", 1),  # foot-ground friction coefficient
        ("added_mass", 1),  # trunk mass randomisation [kg]
        ("foot_force_z", NUM_LEGS),  # vertical contact force [N] / body weight
    ),
)
CRITIC = Layout("critic", POLICY.fields + EXTERO.fields + PRIVILEGED.fields)
