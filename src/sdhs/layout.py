"""Layouts of sdhs's flat float64 arrays: one registry per array, written once.

Every flat array a compiled kernel shares with another (a state vector, a parameter block, a
telemetry row, a datagram's values) has one :class:`Layout`: its blocks in order, each with a
name, a size, a unit, a frame and a description. Offsets are computed from it (blocks follow
each other, no gaps unless a block says so), so they cannot overlap; the module constants the
kernels index with are read from it (``XA_P = EXACT_STATE.at("p_NA_N")``) and the
documentation tables are made from it (:meth:`Layout.markdown`). The idea is MuJoCo's ``mjxmacro.h``: a layout is data.

Pure: no numba, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

AXES = ("x", "y", "z")
QUAT = ("w", "x", "y", "z")


@dataclass(frozen=True)
class Block:
    """A named run of ``size`` slots. ``components``: the name suffix of each slot where the block
    is a vector written out as columns (``("x", "y", "z")`` gives ``name_x``, ...); default: the
    block's own name for one slot, ``name_0`` .. ``name_{n-1}`` for several."""

    name: str
    size: int = 1
    unit: str = "-"
    frame: str = ""
    doc: str = ""
    components: tuple[str, ...] | None = None

    def component_names(self) -> list[str]:
        """The column name of each slot (``size`` names); ValueError if ``components`` does not have ``size`` entries."""
        if self.components is not None:
            if len(self.components) != self.size:
                raise ValueError(f"block {self.name}: {len(self.components)} components for size {self.size}")
            return [f"{self.name}_{c}" for c in self.components]
        if self.size == 1:
            return [self.name]
        return [f"{self.name}_{i}" for i in range(self.size)]


def vec3(name: str, unit: str, frame: str, doc: str) -> Block:
    """A 3-vector block, columns ``name_x``, ``name_y``, ``name_z``."""
    return Block(name, 3, unit, frame, doc, AXES)


def quat(name: str, doc: str) -> Block:
    """A unit quaternion block (scalar first), columns ``name_w`` .. ``name_z``."""
    return Block(name, 4, "-", "", doc, QUAT)


def mat3(name: str, frame: str, doc: str) -> Block:
    """A 3x3 matrix block, row-major."""
    return Block(name, 9, "-", frame, doc + " (3x3, row-major)", tuple(f"{i}{j}" for i in range(3) for j in range(3)))


def scalar(name: str, unit: str = "-", doc: str = "", frame: str = "") -> Block:
    """A one-slot block, column ``name``."""
    return Block(name, 1, unit, frame, doc)


class Layout:
    """The layout of one flat array: blocks at consecutive offsets.

    ``Layout("name", [Block(...), ...], size=N)``: ``size`` (optional) is the array's length
    when it is longer than its blocks (room left free, e.g. a fixed-size slot region several
    layouts share); it must not be shorter. Names are unique.
    """

    def __init__(self, name: str, blocks, size: int | None = None, doc: str = ""):
        self.name = name
        self.doc = doc
        self.blocks: tuple[Block, ...] = tuple(blocks)
        self._offset: dict[str, int] = {}
        off = 0
        for b in self.blocks:
            if b.size < 1:
                raise ValueError(f"layout {name}: block {b.name} has size {b.size}")
            if b.name in self._offset:
                raise ValueError(f"layout {name}: block {b.name} named twice")
            self._offset[b.name] = off
            off += b.size
        self.used = off
        if size is not None and size < off:
            raise ValueError(f"layout {name}: {off} slots do not fit in size {size}")
        self.size = off if size is None else size

    def at(self, name: str) -> int:
        """The offset of block ``name``."""
        try:
            return self._offset[name]
        except KeyError:
            raise KeyError(f"layout {self.name}: no block {name!r}") from None

    def __getitem__(self, name: str) -> int:
        return self.at(name)

    def __contains__(self, name: str) -> bool:
        return name in self._offset

    def block(self, name: str) -> Block:
        return self.blocks[list(self._offset).index(name)]

    def span(self, name: str) -> slice:
        """``slice(offset, offset + size)`` of block ``name`` (for Python-side code)."""
        o = self.at(name)
        return slice(o, o + self.block(name).size)

    def names(self) -> list[str]:
        return [b.name for b in self.blocks]

    def columns(self) -> list[str]:
        """One name per used slot, in order (a vector's slots named by its components)."""
        out: list[str] = []
        for b in self.blocks:
            out += b.component_names()
        return out

    def column_docs(self) -> list[tuple[str, str, str, str]]:
        """(column, unit, frame, description) per used slot."""
        out = []
        for b in self.blocks:
            for c in b.component_names():
                out.append((c, b.unit, b.frame, b.doc))
        return out

    def markdown(self) -> str:
        """A markdown table of the blocks (offset, name, size, unit, frame, description)."""
        rows = ["| offset | name | size | unit | frame | description |", "| --- | --- | --- | --- | --- | --- |"]
        for b in self.blocks:
            rows.append(f"| {self.at(b.name)} | `{b.name}` | {b.size} | {b.unit} | {b.frame} | {b.doc} |")
        return "\n".join(rows)

    def check_fits(self, size: int) -> None:
        """Raise if the used slots do not fit into an array of ``size``."""
        if self.used > size:
            raise ValueError(f"layout {self.name}: {self.used} slots do not fit in {size}")

    def __repr__(self) -> str:
        return f"Layout({self.name!r}, {len(self.blocks)} blocks, size {self.size})"


def concat(name: str, *parts: tuple[str, Layout], doc: str = "") -> Layout:
    """A layout made of other layouts' blocks in turn, each block name prefixed with the part's
    prefix (an empty prefix keeps the names)."""
    blocks = []
    for prefix, lay in parts:
        for b in lay.blocks:
            blocks.append(Block(prefix + b.name, b.size, b.unit, b.frame, b.doc, b.components))
        if lay.size > lay.used:
            blocks.append(Block(f"{prefix}_free", lay.size - lay.used, "-", "", "unused"))
    return Layout(name, blocks, doc=doc)
