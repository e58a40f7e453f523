"""PX4's parameter store (``src/lib/parameters``) and its MAVLink protocol (``MavlinkParametersManager``,
``src/modules/mavlink/mavlink_parameters.cpp``).

* :class:`ParamStore`: names of at most 16 characters, INT32 or REAL32 (the only types PX4 uses), in a
  fixed order (the index), with PX4's bytewise encoding of INT32 values in PARAM_VALUE.param_value
  (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE) and REAL32 values stored as float32. Modules that
  cache a parameter subscribe to its changes (:meth:`ParamStore.subscribe`), as PX4 modules re-read
  their parameters on ``parameter_update``.
* :class:`MavlinkParametersManager`: PARAM_REQUEST_LIST (every parameter), PARAM_REQUEST_READ (by
  index, by name, and ``_HASH_CHECK``), PARAM_SET (echoed with the stored value; unknown names answered
  by a STATUSTEXT ``[pm] unknown param``; a non-finite REAL32 keeps the old value). Messages not
  addressed to this system and component (or MAV_COMP_ID_ALL) are ignored.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Callable, Iterable
from typing import Any

from .mavlink_main import INT32, NAN, REAL32, MavlinkOutput, mavlink, target_ok_component, to_float
from .px4_parameters import PX4_PARAMS, ParamDef

__all__ = ["MavlinkParametersManager", "ParamStore", "float_bits_from_int", "int_from_float_bits"]


def float_bits_from_int(v: int) -> float:
    """PX4's bytewise encoding: the int32's bytes reinterpreted as the float field."""
    return struct.unpack("<f", struct.pack("<i", int(v)))[0]


def int_from_float_bits(f: float) -> int:
    return struct.unpack("<i", struct.pack("<f", f))[0]


class ParamStore:
    """The emulator's parameters (names <= 16 chars, INT32 or REAL32), in a fixed order (the index).

    Values are Python floats for REAL32 and ints for INT32. :meth:`wire_value` gives the float that
    goes into PARAM_VALUE.param_value (bytewise for INT32, as PX4 does).
    """

    def __init__(self, defaults: Iterable[ParamDef] = PX4_PARAMS) -> None:
        self._names: list[str] = []
        self._types: dict[str, int] = {}
        self._values: dict[str, float | int] = {}
        self._subscribers: dict[str, list[Callable[[str, float | int], None]]] = {}
        for name, typ, default in defaults:
            self.add(name, typ, default)

    def add(self, name: str, typ: int, value: float) -> None:
        """Declare a parameter (appended to the index)."""
        if name in self._types:
            raise ValueError(f"parameter {name} declared twice")
        if len(name) > 16:
            raise ValueError(f"parameter name {name!r} longer than 16 characters")
        if typ not in (INT32, REAL32):
            raise ValueError(f"parameter {name}: type {typ!r} is neither MAV_PARAM_TYPE_INT32 nor REAL32")
        self._names.append(name)
        self._types[name] = typ
        self._values[name] = int(value) if typ == INT32 else float(value)

    def subscribe(self, names: Iterable[str], callback: Callable[[str, float | int], None]) -> None:
        """Call ``callback(name, new_value)`` after each change of one of ``names`` (by :meth:`set` or
        :meth:`set_from_wire`). A callback that raises rejects the value: the old value is restored
        and the error propagates (PARAM_SET then echoes the old value for a ValueError)."""
        for n in names:
            if n not in self._types:
                raise KeyError(n)
            self._subscribers.setdefault(n, []).append(callback)

    @property
    def values(self) -> dict[str, float | int]:
        """The live name -> value mapping (read-only use: fast access from the control loop)."""
        return self._values

    def __contains__(self, name: object) -> bool:
        return name in self._types

    def __getitem__(self, name: str) -> float | int:
        return self._values[name]

    def get(self, name: str, default: float = NAN) -> float:
        v = self._values.get(name)
        return default if v is None else v

    def _store(self, name: str, value: float | int) -> None:
        old = self._values[name]
        self._values[name] = value
        subs = self._subscribers.get(name)
        if subs:
            try:
                for cb in subs:
                    cb(name, value)
            except Exception:
                self._values[name] = old
                raise

    def set(self, name: str, value: float) -> None:
        """Set by Python value (int params are rounded). Raises KeyError / ValueError."""
        if name not in self._types:
            raise KeyError(name)
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"{name}: value must be finite, got {value!r}")
        self._store(name, int(round(v)) if self._types[name] == INT32 else v)

    @property
    def names(self) -> list[str]:
        return list(self._names)

    def index(self, name: str) -> int:
        return self._names.index(name)

    def type(self, name: str) -> int:
        return self._types[name]

    def wire_value(self, name: str) -> float:
        v = self._values[name]
        return float_bits_from_int(int(v)) if self._types[name] == INT32 else float(v)

    def set_from_wire(self, name: str, wire: float) -> None:
        """Set from a PARAM_SET float, decoded by the parameter's own type (bytewise for INT32, as
        PX4 does: a client sending 5.0 as a C-cast float sets 1084227584)."""
        if self._types[name] == INT32:
            self._store(name, int_from_float_bits(float(wire)))
        else:
            v = float(wire)
            if not math.isfinite(v):
                raise ValueError(f"{name}: non-finite value")
            # round-trip through float32 like PX4's storage
            self._store(name, struct.unpack("<f", struct.pack("<f", v))[0])

    def __len__(self) -> int:
        return len(self._names)

    def hash(self) -> int:
        """A 32-bit hash of names and values (PX4's _HASH_CHECK is a CRC32 of the same idea)."""
        crc = 0
        for n in self._names:
            crc = zlib.crc32(n.encode() + struct.pack("<f", self.wire_value(n)), crc)
        return crc & 0xFFFFFFFF


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()


class MavlinkParametersManager:
    """The parameter protocol on one :class:`ParamStore`, replying through a :class:`MavlinkOutput`."""

    def __init__(self, params: ParamStore, out: MavlinkOutput) -> None:
        self.params = params
        self.out = out

    def _param_value(self, name: str) -> None:
        ps = self.params
        self.out.send(self.out.mav.param_value_encode(name.encode("ascii"), ps.wire_value(name), ps.type(name),
                                                      len(ps), ps.index(name)))

    def on_param_request_list(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if not target_ok_component(msg.target_system, msg.target_component):
            return
        for name in self.params.names:
            self._param_value(name)

    def on_param_request_read(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if not target_ok_component(msg.target_system, msg.target_component):
            return
        idx = int(msg.param_index)
        if idx >= 0:
            names = self.params.names
            if idx < len(names):
                self._param_value(names[idx])
            return
        name = _param_name(msg.param_id)
        if name == "_HASH_CHECK":
            self.out.send(self.out.mav.param_value_encode(b"_HASH_CHECK", float_bits_from_int(
                struct.unpack("<i", struct.pack("<I", self.params.hash()))[0]), mavlink.MAV_PARAM_TYPE_UINT32,
                len(self.params), 0xFFFF))
        elif name in self.params:
            self._param_value(name)
        else:
            self.out.statustext(f"[pm] unknown param: {name}", mavlink.MAV_SEVERITY_WARNING)

    def on_param_set(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if not target_ok_component(msg.target_system, msg.target_component):
            return
        name = _param_name(msg.param_id)
        if name not in self.params:
            self.out.statustext(f"[pm] unknown param: {name}", mavlink.MAV_SEVERITY_WARNING)
            return
        try:
            self.params.set_from_wire(name, to_float(msg.param_value))
        except ValueError:
            pass  # non-finite float or a value the owning module refuses: keep the old value, echo it
        self._param_value(name)
