"""The flat arrays' layouts: one registry each, no overlaps, offsets unchanged.

Every offset constant of the state, discrete state, parameter blocks, telemetry row, platform,
sensor and wire layouts is read from its :class:`sdhs.layout.Layout`. Their values are pinned to
those of commit 0ff94c5 (tests/data/layout_offsets_0ff94c5.json, recorded from that commit's
modules), so that telemetry, packets and saved states keep their meaning across the reshape.
"""

import importlib
import json
import pathlib
import pkgutil

import pytest

import sdhs
from sdhs.dynamics import state
from sdhs.layout import Block, Layout

PINS = json.loads((pathlib.Path(__file__).parent / "data" / "layout_offsets_0ff94c5.json").read_text())


def _modules():
    for mi in pkgutil.walk_packages(sdhs.__path__, "sdhs."):
        if mi.name.endswith("__main__"):
            continue
        yield importlib.import_module(mi.name)


def _layouts():
    seen = {}
    for mod in _modules():
        for v in vars(mod).values():
            if isinstance(v, Layout):
                seen[id(v)] = v
    return list(seen.values())


#: 0ff94c5's dynamics model codes (ints then) are the codes of the model markers now
MODEL_CODES = {"EXACT": state.EXACT.code, "PAPER": state.PAPER.code}


#: offsets moved on purpose since 0ff94c5, each with its reason (every other pin stays 0ff94c5's)
MOVED = {
    # the drives' work in is booked in the last NDRIVE accumulators (slots.D_DRIVES on), apart from
    # the dissipative elements' (telemetry W_in_<drive>; the row's column offsets are unchanged)
    "sdhs.mechanism.probe_cone": {"D_LATCH": 10, "D_DRIVE": 11},
}

#: arrays that grew since 0ff94c5 by blocks appended at their end (every pinned offset unchanged):
#: their new sizes. The platform limits: stroke_margin (the soft stroke) after dt. The HIL row:
#: the passivity controller's E_pc, alpha_pc, P_pc, F_pc_S_x..z after sensor_flags.
GROWN = {"sdhs.platform.limits": {"NLIM": 9}, "sdhs.loops.hil": {"NHIL": 41, "NCOL_HIL": 137}}


@pytest.mark.parametrize("module", sorted(PINS))
def test_offsets_equal_those_of_0ff94c5(module):
    mod = importlib.import_module(module)
    got = {k: MODEL_CODES[k] if k in MODEL_CODES else getattr(mod, k, None) for k in PINS[module]}
    assert got == {**PINS[module], **MOVED.get(module, {}), **GROWN.get(module, {})}


def test_every_layout_is_consistent():
    lays = _layouts()
    names = [lay.name for lay in lays]
    assert len(lays) > 25 and len(names) == len(set(names))  # one registry per array, named once
    for lay in lays:
        ends = 0
        for b in lay.blocks:
            assert lay.at(b.name) == ends, (lay.name, b.name)  # consecutive, no overlap
            ends += b.size
        assert lay.used == ends <= lay.size
        cols = lay.columns()
        assert len(cols) == lay.used and len(set(cols)) == len(cols), lay.name


def test_layout_rejects_overlaps_and_overflows():
    with pytest.raises(ValueError, match="named twice"):
        Layout("t", [Block("a", 2), Block("a", 1)])
    with pytest.raises(ValueError, match="do not fit"):
        Layout("t", [Block("a", 2), Block("b", 3)], size=4)
    with pytest.raises(ValueError, match="size 0"):
        Layout("t", [Block("a", 0)])
    lay = Layout("t", [Block("a", 2), Block("b", 3, components=("x", "y", "z"))], size=8)
    assert (lay.at("b"), lay.span("b"), lay.used, lay.size) == (2, slice(2, 5), 5, 8)
    assert lay.columns() == ["a_0", "a_1", "b_x", "b_y", "b_z"]
