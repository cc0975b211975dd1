"""CAN bus integration (extra ``can``: python-can and cantools).

- :mod:`.codec`: DBC loading, encoding/decoding with AUTOSAR E2E profile-2 CRC and
  rolling counter, the receiver that counts and drops bad frames;
- :mod:`.frames`: Observation <-> signal values;
- :mod:`.node`: :class:`CanNode`, the controller behind validation and the safety monitor
  on a bus;
- :mod:`.sil`: :class:`CanSensorPublisher` (sensors and EPS side) and
  :class:`CanControllerProxy` for software in the loop, :func:`can_in_the_loop` for
  a whole scenario through the bus;
- :mod:`.cli`: ``steerguard can-node`` (importable without the extra).

Names are loaded lazily, so ``import steerguard.adapters.can`` works without the extra
and the error, if any, comes when a name is used.
"""

from __future__ import annotations

import importlib

__all__ = [
    "DBC_PATH", "load_dbc", "CanCodec", "CanEncodeError", "E2EReceiver", "Decoded",
    "CanNode", "NodeStatus", "CanSensorPublisher", "CanControllerProxy", "CommandFrame",
    "sensor_signals", "add_can_node_parser", "main_can_node",
    "can_in_the_loop", "open_bus", "CanBusError",
]

_WHERE = {
    "DBC_PATH": "codec", "load_dbc": "codec", "CanCodec": "codec", "CanEncodeError": "codec",
    "E2EReceiver": "codec", "Decoded": "codec",
    "CanNode": "node", "NodeStatus": "node",
    "CanSensorPublisher": "sil", "CanControllerProxy": "sil", "CommandFrame": "sil",
    "can_in_the_loop": "sil", "open_bus": "sil", "CanBusError": "sil",
    "sensor_signals": "frames",
    "add_can_node_parser": "cli", "main_can_node": "cli",
}


def __getattr__(name: str):
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    try:
        m = importlib.import_module(f".{mod}", __name__)
    except ImportError as e:
        raise ImportError(
            f"steerguard.adapters.can.{name} needs the 'can' extra: "
            f"pip install 'steerguard[can]' ({e})"
        ) from e
    return getattr(m, name)
