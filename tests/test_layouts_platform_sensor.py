"""The platform and sensor layouts reproduce the offsets the kernels indexed with before them.

The expected numbers are the literal values the constants had when they were written by
hand: a layout edit that moves any of them breaks every array built or read elsewhere.
"""

from __future__ import annotations

import pytest

from sdhs.layout import Layout
from sdhs.platform import geometry
from sdhs.platform import kinematics
from sdhs.platform import leg_commands
from sdhs.platform import limits as LM
from sdhs.platform import servo
from sdhs.sensor import ft_sensor

OLD_VALUES = {
    geometry: {
        "GEO_BASE": 0,
        "GEO_PLATE": 18,
        "GEO_BASE_AXIS": 36,
        "GEO_PLATE_AXIS": 54,
        "GEO_CHAR_LENGTH": 72,
        "NGEO": 73,
    },
    kinematics: {
        "NWS": 160,
        "FKO_MAX_ITERATIONS": 0,
        "FKO_TOL_LENGTH": 1,
        "FKO_TOL_STEP": 2,
        "FKO_MAX_STEP_POSITION": 3,
        "FKO_MAX_STEP_ROTATION": 4,
        "NFKO": 5,
        "FKI_ITERATIONS": 0,
        "FKI_RESIDUAL": 1,
        "FKI_STEP": 2,
        "NFKI": 3,
        # fk_solve's scratch: ws[0:36], [36:78], [78:84], [84:90], [90:96], [96:99], [99:108], [108:117], [117:123]
        "FKW_JACOBIAN": 0,
        "FKW_ELIMINATION": 36,
        "FKW_RESIDUAL": 78,
        "FKW_STEP": 84,
        "FKW_LENGTHS": 90,
        "FKW_TRIAL_POSITION": 96,
        "FKW_TRIAL_ROTATION": 99,
        "FKW_STEP_ROTATION": 108,
        "FKW_TRIAL_RESIDUAL": 117,
        # jacobian_inverse_condition's scratch: ws[0:36]
        "ICW_GRAM": 0,
    },
    LM: {
        "LIM_LENGTH_MIN": 0,
        "LIM_LENGTH_MAX": 1,
        "LIM_SPEED_MAX": 2,
        "LIM_ACCEL_MAX": 3,
        "LIM_BASE_JOINT_MAX": 4,
        "LIM_PLATE_JOINT_MAX": 5,
        "LIM_INV_COND_MIN": 6,
        "LIM_DT": 7,
        "LIM_STROKE_MARGIN": 8,
        "NLIM": 9,
        "PV_LENGTH": 0,
        "PV_BASE_ANGLE": 6,
        "PV_PLATE_ANGLE": 12,
        "PV_INV_COND": 18,
        "NPV": 19,
        "LS_Y": 0,
        "LS_V": 6,
        "LS_CMD": 12,
        "NLS": 18,
        "REP_OFFSET": 0,
        "REP_FLAGS": 6,
        "NREP": 12,
        # pose_check's scratch: ws[40:76], ws[76:82]
        "PCW_JACOBIAN": 40,
        "PCW_LENGTHS": 76,
    },
    leg_commands: {
        # the leg commands' scratch: ws[0:6], ws[6:15], documented as >= 16
        "LCW_LENGTHS": 0,
        "LCW_R_GP": 6,
        "NLCW": 16,
    },
    servo: {
        "SP_SUBSTEPS": 0,
        "SP_H": 1,
        "SP_DELAY_SUBSTEPS": 2,
        "SP_NBUF": 3,
        "SP_PHI": 4,
        "SP_SPEED_MAX": 8,
        "SP_END_MIN": 9,
        "SP_END_MAX": 10,
        "SP_WN": 11,
        "SP_ZETA": 12,
        "SP_DT": 13,
        "NSP": 14,
        "SS_STEP": 0,
        "SS_X": 1,
        "SS_V": 7,
        "SS_BUF": 13,
    },
    ft_sensor: {
        "NAXES": 6,
        "SP_BIAS": 0,
        "SP_NOISE_STD": 6,
        "SP_SAT": 12,
        "SP_COUNTS": 18,
        "SP_B0": 24,
        "SP_A1": 27,
        "SP_DELAY": 29,
        "SP_NOISE_ON": 30,
        "NSP": 31,
        "SS_FILT": 0,
        "SS_HEAD": 12,
        "SS_RING": 16,
    },
}

# (module, layout attribute, expected size)
LAYOUT_SIZES = [
    (geometry, "GEO", 73),
    (kinematics, "FKO", 5),
    (kinematics, "FKI", 3),
    (kinematics, "FK_WS", 160),
    (kinematics, "INVERSE_CONDITION_WS", 160),
    (LM, "LIM", 9),
    (LM, "POSE_VALUES", 19),
    (LM, "LIMITER_STATE", 18),
    (LM, "LIMITER_REPORT", 12),
    (LM, "POSE_CHECK_WS", 160),
    (leg_commands, "LEG_COMMANDS_WS", 16),
    (servo, "SERVO_PARAMS", 14),
    (servo, "SERVO_STATE", 13),
    (ft_sensor, "SENSOR_PARAMS", 31),
    (ft_sensor, "SENSOR_STATE", 16),
]


@pytest.mark.parametrize("module", list(OLD_VALUES), ids=lambda m: m.__name__)
def test_constants_keep_their_values(module):
    for name, value in OLD_VALUES[module].items():
        got = getattr(module, name)
        assert type(got) is int, f"{module.__name__}.{name} is {type(got).__name__}, numba needs a plain int"
        assert got == value, f"{module.__name__}.{name}: {got} != {value}"


@pytest.mark.parametrize("module, attr, size", LAYOUT_SIZES, ids=[a for _m, a, _s in LAYOUT_SIZES])
def test_layout_sizes(module, attr, size):
    layout = getattr(module, attr)
    assert isinstance(layout, Layout)
    assert layout.size == size
    assert layout.used <= layout.size


def test_sizes_match_the_array_constants():
    assert geometry.GEO.size == geometry.NGEO
    assert kinematics.FKO.size == kinematics.NFKO
    assert kinematics.FKI.size == kinematics.NFKI
    assert kinematics.FK_WS.size == kinematics.INVERSE_CONDITION_WS.size == LM.POSE_CHECK_WS.size == kinematics.NWS
    assert LM.LIM.size == LM.NLIM
    assert LM.POSE_VALUES.size == LM.NPV
    assert LM.LIMITER_STATE.size == LM.NLS
    assert LM.LIMITER_REPORT.size == LM.NREP
    assert leg_commands.LEG_COMMANDS_WS.size == leg_commands.NLCW
    assert servo.SERVO_PARAMS.size == servo.NSP
    assert servo.SERVO_STATE.size == servo.SS_BUF
    assert ft_sensor.SENSOR_PARAMS.size == ft_sensor.NSP
    assert ft_sensor.SENSOR_STATE.size == ft_sensor.SS_RING


def test_pose_check_scratch_leaves_the_inverse_condition_region_alone():
    """pose_check keeps its Jacobian in ws while jacobian_inverse_condition works in the same ws."""
    used = kinematics.INVERSE_CONDITION_WS.used
    assert LM.PCW_JACOBIAN >= used and LM.PCW_LENGTHS >= used


def test_every_block_documented():
    for module, attr, _size in LAYOUT_SIZES:
        layout = getattr(module, attr)
        for block in layout.blocks:
            assert block.doc, f"{layout.name}: block {block.name} has no description"
            assert block.frame in ("", "G", "P", "S"), f"{layout.name}: block {block.name} frame {block.frame!r}"
