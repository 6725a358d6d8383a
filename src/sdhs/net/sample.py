"""The rig's sample frame (ST01, source 3): what the docking simulator sends the DCU each tick.

A telemetry frame (docs/protocols/links.md) whose values are the exact float64 sample (not int32
counts, so that the distributed lockstep run equals the in-process one) and the plate's actual
state, in the layout :data:`SAMPLE`.
"""

from __future__ import annotations

from sdhs.layout import Block, Layout, scalar
from sdhs.net import packets

SOURCE_DCU = 1
SOURCE_SCU = 2
SOURCE_RIG = 3

SAMPLE = Layout("net.sample", [
    scalar("k", "-", "the rig's tick"),
    scalar("code", "-", "the rig's end code of the tick (0: go on)"),
    scalar("sensor_flags", "-", "the sensor model's saturation flags"),
    scalar("state", "-", "the platform state (sdhs.net.packets.PlatformState)"),
    scalar("fault_bits", "-", "the platform's latched faults (sdhs.net.packets.FaultBits)"),
    Block("w_meas", 6, "N, N m", "S", "the sensor sample (F_S_S, M_S_S)"),
    Block("rig_p", 3, "m", "G", "the actual plate position p_GP_G"),
    Block("rig_R", 9, "-", "G", "the actual plate orientation R_GP (row-major)"),
    Block("rel", 12, "-", "G", "B relative to G: p_GB_G, v_GB_G, w_GB_G, R_GB p_BP_B"),
    scalar("scu_stopping", "-", "1 from the first command saying the SCU is stopping safely (it follows the DCU no more)"),
])
SAMPLE_COLUMNS = SAMPLE.columns()
NSAMPLE = SAMPLE.size
SAMPLE_SCHEMA = packets.schema_id_of(SAMPLE_COLUMNS)
SM_K = SAMPLE.at("k")
SM_CODE = SAMPLE.at("code")
SM_SENSOR = SAMPLE.at("sensor_flags")
SM_STATE = SAMPLE.at("state")
SM_FAULTS = SAMPLE.at("fault_bits")
SM_W = SAMPLE.at("w_meas")
SM_P = SAMPLE.at("rig_p")
SM_R = SAMPLE.at("rig_R")
SM_REL = SAMPLE.at("rel")
SM_SCU_STOPPING = SAMPLE.at("scu_stopping")
