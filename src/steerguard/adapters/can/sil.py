"""Sensor / EPS side of the bus, for software in the loop (SIL) and tests.

:class:`CanSensorPublisher` plays the car: it publishes what the simulator's sensors
measure (an :class:`~steerguard.state.Observation`) as the DBC's sensor frames, and reads
back the torque-overlay command the EPS would apply. It only talks to a python-can bus, so
the same code drives a node on python-can's ``virtual`` interface in one process or on
``socketcan`` across machines.

Two ways to put a simulation through the bus:

- per actuator step Ts (the faithful loop): ``pub.publish(obs); node.step(t);
  cmd = pub.read_command(); tau_c = pub.applied_torque`` -- the simulator applies
  ``tau_c`` until the next step;
- :class:`CanControllerProxy`, a :class:`~steerguard.control.base.Controller` that does
  the above for one solve period per ``step(obs)``, so a simulator written against the
  controller protocol runs through CAN unchanged.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

import can
import numpy as np

from ...state import Command, Observation, StepInfo
from .codec import CanCodec, E2EReceiver
from .frames import N_SLOTS, sensor_signals

__all__ = ["CommandFrame", "CanSensorPublisher", "CanControllerProxy", "FAULT_KINDS"]

FAULT_KINDS = ("crc", "repeat", "drop")
"""Faults :meth:`CanSensorPublisher.publish` can inject per message: a corrupted checksum,
a repeated (not incremented) counter, or a frame not sent at all."""


@dataclass(frozen=True)
class CommandFrame:
    """One accepted SG_TorqueCmd frame."""

    torque: float
    """Commanded corrective torque [Nm]."""
    enable: bool
    """Whether the EPS may apply it."""
    counter: int
    """Rolling counter [-]."""


class CanSensorPublisher:
    """Publish sensor frames from observations; read back torque commands.

    Parameters
    ----------
    bus : can.BusABC
        The sensor/EPS side's bus (with ``virtual``, a second Bus on the node's channel).
    codec : CanCodec, optional
        Defaults to the shipped DBC.
    lane_width : float
        Lane width w_lane sent in SG_LaneRoad [m].
    lanes_left, lanes_right : int
        Lanes left / right of the EV's starting lane [-].
    max_range : float
        Object-sensor range [m]; farther TVs are not sent.
    """

    def __init__(self, bus: can.BusABC, codec: CanCodec | None = None, *,
                 lane_width: float = 3.4, lanes_left: int = 1, lanes_right: int = 0,
                 max_range: float = 300.0) -> None:
        self.bus = bus
        self.codec = codec if codec is not None else CanCodec()
        self.lane_width = lane_width
        self.lanes_left = lanes_left
        self.lanes_right = lanes_right
        self.max_range = max_range
        self._counter: dict[str, int] = {}
        self.receiver = E2EReceiver(self.codec, accept={"SG_TorqueCmd", "SG_Status"},
                                    resync_after=float("inf"))
        self.last_command: CommandFrame | None = None
        """Last accepted command (None before the first)."""
        self.last_status: dict | None = None
        """Signals of the last accepted SG_Status."""

    def send(self, name: str, values: dict, *, fault: str | None = None) -> bool:
        """Encode and send one frame with the next counter of its message.

        Parameters
        ----------
        name : str
            Message name.
        values : dict
            Signal values except CRC and Counter (physical units).
        fault : {"crc", "repeat", "drop"}, optional
            Inject a fault into this frame.

        Returns
        -------
        bool
            Whether a frame was sent.

        Raises
        ------
        CanEncodeError
            If a value is outside its signal's DBC range.
        """
        if fault is not None and fault not in FAULT_KINDS:
            raise ValueError(f"fault = {fault!r}: expected one of {FAULT_KINDS}")
        c = self._counter.get(name, 0)
        if fault == "drop":
            self._counter[name] = (c + 1) % 16  # a lost frame still consumed its counter
            return False
        # A repeated frame reuses the previous counter, as a stuck sender would.
        counter = (c - 1) % 16 if fault == "repeat" else c
        frame = self.codec.encode(name, values, counter)
        if fault == "crc":
            data = bytearray(frame.data)
            data[0] ^= 0x5A
            frame.data = data
        if fault != "repeat":
            self._counter[name] = (c + 1) % 16
        self.bus.send(frame)
        return True

    def publish(self, obs: Observation, faults: Mapping[str, str] | None = None) -> list[str]:
        """Send every sensor message describing ``obs`` (see
        :func:`~.frames.sensor_signals`).

        Parameters
        ----------
        obs : Observation
            The measurement; ``active`` is the driver's switch, a finite ``tau_applied``
            is sent as SG_EpsStatus.
        faults : mapping, optional
            Message name (or ``"*"`` for all) -> fault kind of :data:`FAULT_KINDS`.

        Returns
        -------
        list of str
            Names of the messages sent.
        """
        faults = dict(faults or {})
        sig = sensor_signals(obs, lane_width=self.lane_width, lanes_left=self.lanes_left,
                             lanes_right=self.lanes_right, max_range=self.max_range,
                             n_slots=N_SLOTS)
        sent = []
        for name, values in sig.items():
            if self.send(name, values, fault=faults.get(name, faults.get("*"))):
                sent.append(name)
        return sent

    def read_command(self, now: float = 0.0) -> CommandFrame | None:
        """Read everything waiting; return the newest accepted command, or None when no
        new one arrived. Frames failing their E2E checks are dropped (as an EPS would).

        Parameters
        ----------
        now : float
            Receipt time for the counter check [s].
        """
        newest = None
        while (frame := self.bus.recv(timeout=0.0)) is not None:
            dec = self.receiver.check(frame, now)
            if dec is None:
                continue
            if dec.name == "SG_TorqueCmd":
                newest = CommandFrame(float(dec.values["Torque"]), bool(dec.values["Enable"]),
                                      dec.counter)
                self.last_command = newest
            else:
                self.last_status = dec.values
        return newest

    @property
    def applied_torque(self) -> float:
        """Torque the EPS applies: the last command if enabled, else 0 [Nm]."""
        c = self.last_command
        return c.torque if c is not None and c.enable else 0.0


class CanControllerProxy:
    """A controller (the :class:`~steerguard.control.base.Controller` protocol) that runs
    a :class:`~.node.CanNode` through the bus, for simulators written against the protocol.

    Each ``step(obs)`` covers one solve period: for k = 0 .. moves_per_solve - 1 it
    publishes ``obs`` (with ``t`` advanced by k Ts; the node solves only at k = 0, so
    later frames keep the inputs fresh without changing the plan), steps the node at that
    time and reads back the command. The returned moves are the torques the EPS applies.

    Parameters
    ----------
    node : CanNode
        The node under test (its bus on the same channel as ``publisher``'s).
    publisher : CanSensorPublisher
    faults : callable, optional
        ``faults(t) -> mapping`` of faults to inject into the frames published at time t
        [s] (see :meth:`CanSensorPublisher.publish`), to exercise rejection and timeouts.
    """

    def __init__(self, node, publisher: CanSensorPublisher,
                 faults: Callable[[float], Mapping[str, str] | None] | None = None) -> None:
        self.node = node
        self.publisher = publisher
        self.faults = faults
        self.mpc = node.mpc
        self.history: list = []
        """NodeStatus of every tick since the last reset."""

    def reset(self) -> None:
        """Reset the node (and through it the controller, validator and monitor)."""
        self.node.reset()
        self.history.clear()

    def step(self, obs: Observation) -> Command:
        """Run one solve period through the bus; return the torques the EPS applied."""
        Ts = self.mpc.Ts
        moves = []
        for k in range(self.mpc.moves_per_solve):
            t = obs.t + k * Ts
            o = obs if k == 0 else replace(obs, t=t)
            self.publisher.publish(o, self.faults(t) if self.faults else None)
            st = self.node.step(t)
            if st is not None:
                self.history.append(st)
            self.publisher.read_command(t)
            moves.append(self.publisher.applied_torque)
        info = self.node.last_info if self.node.last_info is not None else StepInfo("can")
        return Command(np.asarray(moves), Ts, info)
