"""Designed gain defaults for the default airframe: generated, do not edit.

Regenerate with ``python -m sitl.params_design`` after changing the controller
design or the default airframe (tests/test_params_table.py fails while stale).
"""

DESIGNED_DEFAULTS: dict[str, float] = {
    "MC_ROLLRATE_P": 0.7248913049697876,
    "MC_ROLLRATE_I": 5.096892356872559,
    "MC_ROLLRATE_D": 0.018212242051959038,
    "MC_ROLL_P": 4.5,
    "MC_PITCHRATE_P": 0.7255638241767883,
    "MC_PITCHRATE_I": 5.101620674133301,
    "MC_PITCHRATE_D": 0.018229138106107712,
    "MC_PITCH_P": 4.5,
    "MC_YAWRATE_P": 2.35620379447937,
    "MC_YAWRATE_I": 7.539852142333984,
    "MC_YAWRATE_D": 1.734723475976807e-17,
    "MC_YAW_P": 2.0,
    "SIM_XY_KP": 1.9924379587173462,
    "SIM_XY_KI": 0.3000563979148865,
    "SIM_XY_KD": 2.3310000896453857,
    "SIM_Z_KP": 16.07040023803711,
    "SIM_Z_KI": 6.9984002113342285,
    "SIM_Z_KD": 6.300000190734863,
}
# The rate loop's structure (not parameters): setpoint weights b, D filter [s].
DESIGNED_RATE_SETPOINT_WEIGHT: tuple[float, float, float] = (
    0.3906249999999999,
    0.390625,
    0.39999999999999997,
)
DESIGNED_RATE_D_FILTER_TAU_S: float = 0.01
