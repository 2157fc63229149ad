"""Per-env Warp kernels of DuetEnv, one module per phase of the step, named here together (``K.`` in env.py):
env_structs (constants, layouts, launch structs), env_actions (actions, pushes), env_state (state extraction,
rewards), env_episode (terminations, resets, timers), env_commands (command resampling, EE targets),
env_observations (observations)."""

from __future__ import annotations

from duetwarp.kernels.env_structs import (ARM, ARM_ACTION_DIM, ARM_JOINT_COUNT, ARM_OBS_DIM, ActionParams, BASE, CMD,
                                          CommandParams, EE, EE_TGT, EnvIndex, EpisodeLog, FOOT_COUNT,
                                          FREE_JOINT_COORDS, FREE_JOINT_DOFS, GRIPPER_JOINT_COUNT, Histories,
                                          JOINT_COUNT, JointDefaults, LEG_ACTION_DIM, LEG_JOINT_COUNT, LOCO,
                                          LOCO_OBS_DIM, PRIV, PRIV_OBS_DIM, ResetParams, RewardParams, SimArrays,
                                          StepState, TERM, WorldParams)
from duetwarp.kernels.env_actions import (apply_actions_kernel, push_kernel, random_push_kernel)
from duetwarp.kernels.env_state import (combine_rewards, post_physics_kernel, write_base_state, write_ee_state,
                                        write_feet, write_joints)
from duetwarp.kernels.env_episode import (advance_kernel, reset_kernel, reverse_pitch_kernel, termination_kernel)
from duetwarp.kernels.env_commands import (command_kernel, set_ee_target, set_ee_target_kernel)
from duetwarp.kernels.env_observations import (observation_kernel)

__all__ = ["ARM", "ARM_ACTION_DIM", "ARM_JOINT_COUNT", "ARM_OBS_DIM", "ActionParams", "BASE", "CMD", "CommandParams", "EE",
           "EE_TGT", "EnvIndex", "EpisodeLog", "FOOT_COUNT", "FREE_JOINT_COORDS", "FREE_JOINT_DOFS", "GRIPPER_JOINT_COUNT",
           "Histories", "JOINT_COUNT", "JointDefaults", "LEG_ACTION_DIM", "LEG_JOINT_COUNT", "LOCO", "LOCO_OBS_DIM", "PRIV",
           "PRIV_OBS_DIM", "ResetParams", "RewardParams", "SimArrays", "StepState", "TERM", "WorldParams", "advance_kernel",
           "apply_actions_kernel", "combine_rewards", "command_kernel", "observation_kernel", "post_physics_kernel",
           "push_kernel", "random_push_kernel", "reset_kernel", "reverse_pitch_kernel", "set_ee_target",
           "set_ee_target_kernel", "termination_kernel", "write_base_state", "write_ee_state", "write_feet", "write_joints"]
