"""The three MaMuJoCo tasks of the paper: Ant 2x4, HalfCheetah 2x3, Walker2d 2x3.

Each is a :class:`envs.mamujoco.env.MaMuJoCoEnv` with a :class:`TaskSpec` holding the
Gymnasium v5 constants (``ant_v5.py``, ``half_cheetah_v5.py``, ``walker2d_v5.py``) and the
``gymnasium_robotics.mamujoco_v1`` partition (``obsk.get_parts_and_edges``):

========================  ===================================  ===================================
task                      agent_0                              agent_1
========================  ===================================  ===================================
``mamujoco/ant_2x4``      hip_1, ankle_1, hip_2, ankle_2       hip_3, ankle_3, hip_4, ankle_4
``mamujoco/halfcheetah``  bthigh, bshin, bfoot                 fthigh, fshin, ffoot
``mamujoco/walker2d``     foot_joint, leg_joint, thigh_joint   foot_left_joint, leg_left_joint,
                                                               thigh_left_joint
========================  ===================================  ===================================

Note on the Ant: the MAFIS authors' wrapper gave agent 0 the first four actuators in XML
order (hip_4, ankle_4, hip_1, ankle_1); we follow gymnasium_robotics (front legs vs back
legs), which is what the reference's observations are built for. The Walker2d's action order
within an agent is the reference's (foot, leg, thigh), not the XML's.
"""

from __future__ import annotations

from envs.mamujoco.env import MaMuJoCoEnv, TaskSpec
from envs.mamujoco.model import SolverProfile

__all__ = ["Ant2x4", "HalfCheetah2x3", "Walker2d2x3", "ANT_2X4", "HALFCHEETAH_2X3", "WALKER2D_2X3"]

_ANT_LEGS = {1: "front_left_leg", 2: "front_right_leg", 3: "back_leg", 4: "right_back_leg"}

ANT_2X4 = TaskSpec(
    name="mamujoco/ant_2x4",
    xml_file="ant.xml",
    agent_joints=(
        ("hip_1", "ankle_1", "hip_2", "ankle_2"),
        ("hip_3", "ankle_3", "hip_4", "ankle_4"),
    ),
    # The reference's body table (obsk.py): hip_i sees the torso and leg i's upper body,
    # ankle_i the leg's three bodies.
    body_obs={
        **{f"hip_{i}": ("torso", leg) for i, leg in _ANT_LEGS.items()},
        **{f"ankle_{i}": (leg, f"aux_{i}", f"@ankle_{i}") for i, leg in _ANT_LEGS.items()},
    },
    local_categories=(("qpos", "qvel", "cfrc_ext"), ("qpos",)),
    skipped_qpos=2,
    state_cfrc_ext=True,
    frame_skip=5,
    forward_reward_weight=1.0,
    ctrl_cost_weight=0.5,
    contact_cost_weight=5e-4,
    healthy_reward=1.0,
    main_body="torso",
    health="ant",
    healthy_z_range=(0.2, 1.0),
    reset_noise_scale=0.1,
    qvel_noise="normal",
    # Measured (20 episodes per policy, experiments/results/bench_envs_mamujoco_fidelity.json,
    # and a MuJoCo C screen of the same settings): semi-implicit Euler at half the XML's
    # timestep (0.005 s x 10 substeps, dt 0.05 s unchanged) with 4/4 Newton iterations. With
    # 1 iteration per substep (brax's ant setting) Euler let the robot bounce off its soft
    # contacts and leave the health range within ~5-10 steps (returns -99%; 2 iterations:
    # -63% / -32% in C); RK4 got away with 1 iteration because it solves 4 times a substep.
    # Euler at the XML's 0.01 s with 4 iterations keeps the two policies' returns too, but
    # under uniform random actions its episodes end after 62 steps against C's 149
    # (0.005 s: 126), so the half step is kept for exploration-heavy training.
    fast_profile=SolverProfile(
        name="fast",
        integrator="euler",
        substeps_per_frame=2,
        iterations=4,
        ls_iterations=4,
        contact_geoms=(
            "torso_geom",
            "left_ankle_geom",
            "right_ankle_geom",
            "third_ankle_geom",
            "fourth_ankle_geom",
        ),
    ),
)

HALFCHEETAH_2X3 = TaskSpec(
    name="mamujoco/halfcheetah_2x3",
    xml_file="half_cheetah.xml",
    agent_joints=(("bthigh", "bshin", "bfoot"), ("fthigh", "fshin", "ffoot")),
    skipped_qpos=1,
    frame_skip=5,
    forward_reward_weight=1.0,
    ctrl_cost_weight=0.1,
    reset_noise_scale=0.1,
    qvel_noise="normal",
    fast_profile=SolverProfile(  # the XML's integrator is already Euler
        name="fast",
        iterations=4,
        ls_iterations=6,
        contact_geoms=("torso", "head", "bshin", "bfoot", "fshin", "ffoot"),
    ),
)

WALKER2D_2X3 = TaskSpec(
    name="mamujoco/walker2d_2x3",
    xml_file="walker2d_v5.xml",
    agent_joints=(
        ("foot_joint", "leg_joint", "thigh_joint"),
        ("foot_left_joint", "leg_left_joint", "thigh_left_joint"),
    ),
    skipped_qpos=1,
    state_qvel="qvel_clipped",
    frame_skip=4,
    forward_reward_weight=1.0,
    ctrl_cost_weight=1e-3,
    healthy_reward=1.0,
    health="walker",
    healthy_z_range=(0.8, 2.0),
    healthy_angle_range=(-1.0, 1.0),
    reset_noise_scale=5e-3,
    qvel_noise="uniform",
    # Semi-implicit Euler at the XML's 0.002 s (4 forward passes per step instead of RK4's
    # 16): returns of both policies within 2% of MuJoCo C, and random-action episodes as
    # long as C's (measured; see the Ant's note).
    fast_profile=SolverProfile(
        name="fast",
        integrator="euler",
        iterations=2,
        ls_iterations=4,
        contact_geoms=("foot_geom", "foot_left_geom", "leg_geom", "leg_left_geom"),
    ),
)


class Ant2x4(MaMuJoCoEnv):
    """``mamujoco/ant_2x4``: obs 63 per agent (agent_obsk=1), state 105, actions 4 each."""

    spec = ANT_2X4


class HalfCheetah2x3(MaMuJoCoEnv):
    """``mamujoco/halfcheetah_2x3``: obs 12 per agent (agent_obsk=1), state 17, actions 3 each."""

    spec = HALFCHEETAH_2X3


class Walker2d2x3(MaMuJoCoEnv):
    """``mamujoco/walker2d_2x3``: obs 12 per agent (agent_obsk=1), state 17, actions 3 each."""

    spec = WALKER2D_2X3
