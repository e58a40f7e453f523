"""The parameters the emulator knows, as PX4's build generates them (``px4_parameters.hpp`` from every
module's ``module.yaml`` / ``*_params.c``): name, MAV_PARAM_TYPE and PX4's default, grouped by the
module that declares them. The order is the parameter index of the param protocol.

Defaults are PX4 v1.15's with three exceptions: MPC_THR_HOVER and THR_MDL_FAC are overwritten from the
scenario by :class:`plant_emulator.px4.Px4`; COM_OBL_RC_ACT defaults to 5 (Hold) here - PX4's default is 0
(Position, which without sticks only stops and waits); a companion-only setup sets 5 (see docs/px4-facts.md);
and COM_RC_IN_MODE is 1 (joystick over MAVLink only), the default PX4 SITL's ``init.d-posix/rcS`` sets
(``param set-default COM_RC_IN_MODE 1``; the firmware's own default is 3).
The simulated vehicle may add its own (the SIH twin's SIH_*, MC_*RATE_*, IMU_*, CA_*), registered at
start-up by :class:`plant_emulator.px4.Px4`.
"""

from __future__ import annotations

from .mavlink_main import COMPID, INT32, REAL32, SYSID, mavlink

__all__ = ["PX4_PARAMS", "ParamDef"]

ParamDef = tuple[str, int, float]

#: commander (Commander.cpp, failsafe framework) and navigator's data-link / RC loss actions
COMMANDER_PARAMS: tuple[ParamDef, ...] = (
    ("COM_OF_LOSS_T", REAL32, 1.0),
    ("COM_OBL_RC_ACT", INT32, 5),
    ("COM_FAIL_ACT_T", REAL32, 5.0),
    ("COM_DISARM_LAND", REAL32, 2.0),
    ("COM_DISARM_PRFLT", REAL32, 10.0),
    ("COM_RC_IN_MODE", INT32, 1),
    ("NAV_DLL_ACT", INT32, 0),
    ("NAV_RCL_ACT", INT32, 2),
    # manual control (commander_params.c, read by manual_control and the failsafe state machine)
    ("COM_RC_LOSS_T", REAL32, 0.5),
    ("COM_RCL_EXCEPT", INT32, 0),
    ("COM_RC_OVERRIDE", INT32, 1),
    ("COM_RC_STICK_OV", REAL32, 30.0),
    ("COM_RC_ARM_HYST", INT32, 1000),
    ("COM_DISARM_MAN", INT32, 1),
    ("COM_POSCTL_NAVL", INT32, 0),
    ("COM_SPOOLUP_TIME", REAL32, 1.0),
    ("MAN_ARM_GESTURE", INT32, 1),
)

#: mavlink (mavlink_main.cpp, mavlink_receiver.cpp) and the system's identity
MAVLINK_PARAMS: tuple[ParamDef, ...] = (
    ("MAV_FWDEXTSP", INT32, 1),
    ("MAV_TYPE", INT32, mavlink.MAV_TYPE_QUADROTOR),
    ("MAV_SYS_ID", INT32, SYSID),
    ("MAV_COMP_ID", INT32, COMPID),
    ("SYS_AUTOSTART", INT32, 10040),
)

#: mc_pos_control (MulticopterPositionControl, its flight tasks), navigator's MIS_TAKEOFF_ALT,
#: the control allocator's THR_MDL_FAC and mc_att_control's gains and rate limits
CONTROL_PARAMS: tuple[ParamDef, ...] = (
    ("MPC_THR_HOVER", REAL32, 0.5),
    ("THR_MDL_FAC", REAL32, 0.0),
    ("MPC_THR_MIN", REAL32, 0.12),
    ("MPC_THR_MAX", REAL32, 1.0),
    ("MPC_MANTHR_MIN", REAL32, 0.08),
    ("MPC_TILTMAX_AIR", REAL32, 45.0),
    ("MPC_XY_P", REAL32, 0.95),
    ("MPC_Z_P", REAL32, 1.0),
    ("MPC_XY_VEL_P_ACC", REAL32, 1.8),
    ("MPC_XY_VEL_I_ACC", REAL32, 0.4),
    ("MPC_XY_VEL_D_ACC", REAL32, 0.2),
    ("MPC_Z_VEL_P_ACC", REAL32, 4.0),
    ("MPC_Z_VEL_I_ACC", REAL32, 2.0),
    ("MPC_Z_VEL_D_ACC", REAL32, 0.0),
    ("MPC_XY_VEL_MAX", REAL32, 12.0),
    ("MPC_XY_CRUISE", REAL32, 5.0),
    ("MPC_Z_VEL_MAX_UP", REAL32, 3.0),
    ("MPC_Z_VEL_MAX_DN", REAL32, 1.5),
    ("MPC_Z_V_AUTO_DN", REAL32, 1.5),
    ("MPC_LAND_SPEED", REAL32, 0.7),
    ("MPC_LAND_ALT1", REAL32, 10.0),
    ("MPC_LAND_ALT2", REAL32, 5.0),
    ("MPC_TKO_SPEED", REAL32, 1.5),
    ("MPC_TKO_RAMP_T", REAL32, 3.0),
    ("MPC_TILTMAX_LND", REAL32, 12.0),
    # manual modes (multicopter_position_mode_params.c, multicopter_altitude_mode_params.c,
    # multicopter_stabilized_mode_params.c, mc_att_control_params.c)
    ("MPC_POS_MODE", INT32, 4),
    ("MPC_VEL_MANUAL", REAL32, 10.0),
    ("MPC_VEL_MAN_SIDE", REAL32, -1.0),
    ("MPC_VEL_MAN_BACK", REAL32, -1.0),
    ("MPC_ACC_HOR", REAL32, 3.0),
    ("MPC_JERK_MAX", REAL32, 8.0),
    ("MPC_ACC_UP_MAX", REAL32, 4.0),
    ("MPC_ACC_DOWN_MAX", REAL32, 3.0),
    ("MPC_HOLD_DZ", REAL32, 0.1),
    ("MPC_XY_MAN_EXPO", REAL32, 0.6),
    ("MPC_Z_MAN_EXPO", REAL32, 0.6),
    ("MPC_YAW_EXPO", REAL32, 0.6),
    ("MPC_HOLD_MAX_XY", REAL32, 0.8),
    ("MPC_HOLD_MAX_Z", REAL32, 0.6),
    ("MPC_MAN_Y_MAX", REAL32, 150.0),
    ("MPC_MAN_Y_TAU", REAL32, 0.08),
    ("MPC_MAN_TILT_MAX", REAL32, 35.0),
    ("MC_MAN_TILT_TAU", REAL32, 0.0),
    ("MPC_THR_CURVE", INT32, 0),
    ("MIS_TAKEOFF_ALT", REAL32, 2.5),
    ("MC_ROLL_P", REAL32, 6.5),
    ("MC_PITCH_P", REAL32, 6.5),
    ("MC_YAW_P", REAL32, 2.8),
    ("MC_ROLLRATE_MAX", REAL32, 220.0),
    ("MC_PITCHRATE_MAX", REAL32, 220.0),
    ("MC_YAWRATE_MAX", REAL32, 200.0),
    ("MPC_USE_HTE", INT32, 1),
)

#: land_detector (MulticopterLandDetector)
LAND_DETECTOR_PARAMS: tuple[ParamDef, ...] = (
    ("LNDMC_TRIG_TIME", REAL32, 1.0),
    ("LNDMC_Z_VEL_MAX", REAL32, 0.25),
    ("LNDMC_XY_VEL_MAX", REAL32, 1.5),
    ("LNDMC_ROT_MAX", REAL32, 20.0),
)

#: Every parameter, in index order.
PX4_PARAMS: tuple[ParamDef, ...] = COMMANDER_PARAMS + MAVLINK_PARAMS + CONTROL_PARAMS + LAND_DETECTOR_PARAMS
