"""Faults the plant can be told to suffer from a given time on (`Fault`, `parse_fault`): what a
robustness study or a damping monitor is tested against, applied in the plant step so that
the nodes, the direct-call loop and recordings share them.

Specs (channels 0-based, as the blade's actuator and sensor order: channel ``4 s + j`` of
station ``s``; ``A-B`` a range, ``A,B`` a list; time in seconds of the run):

- ``actuator:dead:CH@T``: the channels' amplifiers are off — their voltage goes to 0 V and
  stays there, whatever is commanded;
- ``actuator:stuck:CH@T``: the channels keep the voltage they had — zero rate;
- ``sensor:dead:CH@T``: the sensor channels read 0 V (their noise included);
- ``controller:off@T``: every command is ignored — zero rate on every channel (the loop is
  open from T on);
- ``gain:G@T``: every applied rate is scaled by G (e.g. 0.5: the actuators lost half their
  authority).

The loop does not know: the plant still reports the rate it was commanded as the one it
applied, as a real rig would.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from .checks import FloatArray

__all__ = ["FAULT_KINDS", "Fault", "FaultError", "fault_onset", "parse_fault"]

#: The kinds of fault, as their specs start.
FAULT_KINDS = ("actuator:dead", "actuator:stuck", "sensor:dead", "controller:off", "gain")


class FaultError(ValueError):
    """A fault spec that is not one (the message names it and what was expected)."""


@dataclasses.dataclass(frozen=True)
class Fault:
    """One fault (see the module docstring).

    Attributes:
        kind: one of `FAULT_KINDS`.
        channels: 0-based channels (actuators or sensors; empty: every one).
        at: onset time (s).
        gain: the rate scale of a ``gain`` fault.
    """

    kind: str
    channels: tuple[int, ...] = ()
    at: float = 0.0
    gain: float = 1.0

    def spec(self) -> str:
        """The fault as a spec (what `parse_fault` reads)."""
        ch = ",".join(map(str, self.channels))
        if self.kind == "gain":
            return f"gain:{self.gain:g}@{self.at:g}"
        if self.kind == "controller:off":
            return f"controller:off@{self.at:g}"
        return f"{self.kind}:{ch}@{self.at:g}"

    def onset(self, dt: float) -> int:
        """The first step the fault acts on."""
        return max(round(self.at / dt), 0)

    def applied(self, k: int, dt: float, rate: FloatArray, ua: FloatArray) -> FloatArray:
        """The rate the actuators apply at step ``k`` for the commanded ``rate`` (voltages
        ``ua`` now)."""
        if k < self.onset(dt) or self.kind == "sensor:dead":
            return rate
        if self.kind == "controller:off":
            return np.zeros_like(rate)
        if self.kind == "gain":
            return rate * self.gain
        out = rate.copy()
        ch = list(self.channels)
        out[ch] = -ua[ch] / dt if self.kind == "actuator:dead" else 0.0
        return out

    def measured(self, k: int, dt: float, us: FloatArray) -> FloatArray:
        """The sensor voltages read at step ``k`` for the plant's ``us``."""
        if self.kind != "sensor:dead" or k < self.onset(dt):
            return us
        out = us.copy()
        out[list(self.channels)] = 0.0
        return out


def _channels(text: str, count: int, what: str, spec: str) -> tuple[int, ...]:
    out: list[int] = []
    for part in text.split(","):
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part.strip())
        if m is None:
            msg = f"fault {spec!r}: {what} channels {text!r}: expected N, A-B or a list of them"
            raise FaultError(msg)
        lo, hi = int(m[1]), int(m[2] or m[1])
        if lo > hi or hi >= count:
            msg = f"fault {spec!r}: {what} channels {lo}-{hi} outside 0..{count - 1}"
            raise FaultError(msg)
        out.extend(range(lo, hi + 1))
    return tuple(dict.fromkeys(out))


def fault_onset(spec: str) -> float:
    """The onset time (s) of a fault ``spec``: its ``@T``.

    Raises:
        FaultError: no ``@T`` with a finite T >= 0 (one line naming the spec).
    """
    at_sep, at = spec.strip().rpartition("@")[1:]
    try:
        onset = float(at)
    except ValueError:
        onset = float("nan")
    if not at_sep or not np.isfinite(onset) or onset < 0:
        msg = (f"fault {spec!r}: expected KIND[:ARGS]@T with T >= 0 s (kinds: "
               f"{', '.join(FAULT_KINDS)}; e.g. actuator:dead:4-7@20, gain:0.5@10)")
        raise FaultError(msg)
    return onset


def parse_fault(spec: str, n_actuators: int, n_sensors: int) -> Fault:
    """The fault of ``spec`` (see the module docstring) for a plant of ``n_actuators``
    actuator and ``n_sensors`` sensor channels.

    Raises:
        FaultError: not a fault spec (one line naming it and what is expected).
    """
    body = spec.strip().rpartition("@")[0]
    onset = fault_onset(spec)
    if body == "controller:off":
        return Fault("controller:off", (), onset)
    if body.startswith("gain:"):
        try:
            gain = float(body[5:])
        except ValueError:
            gain = float("nan")
        if not np.isfinite(gain) or gain < 0:
            msg = f"fault {spec!r}: gain {body[5:]!r}: expected a number >= 0"
            raise FaultError(msg)
        return Fault("gain", (), onset, gain)
    for kind, count, what in (("actuator:dead", n_actuators, "actuator"),
                              ("actuator:stuck", n_actuators, "actuator"),
                              ("sensor:dead", n_sensors, "sensor")):
        if body.startswith(kind + ":"):
            return Fault(kind, _channels(body[len(kind) + 1:], count, what, spec), onset)
    msg = f"fault {spec!r}: unknown kind (expected one of {', '.join(FAULT_KINDS)})"
    raise FaultError(msg)
