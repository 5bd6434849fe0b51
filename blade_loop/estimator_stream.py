"""The estimator's work on the sensor stream: `EstimatorStream`.

For sensor step k the design's Kalman filter (:class:`blade_model.feedback.KalmanEstimator`)
predicts with the command the plant applied over [k-1, k) — the plant names it in the sensor
message itself (``applied_k`` and its rate), so the estimator needs no command input and
never waits for one — then updates with us_k.

- Missing sensor steps (a gap in k, e.g. a best-effort loss in realtime) are bridged by
  predict-only steps (counted) with the command that was due then (step m-1-d) if known —
  from earlier sensor messages or, in the fused controller, its own commands — else the
  nearest older one.
- A gap beyond the sequence's ``max_jump`` whose stamps agree (the plant went on while the
  estimator heard nothing: a cut link) restarts the filter at the new step instead of
  rejecting every later message (:class:`blade_loop.sequence.StepSequence`).
- Malformed steps (wrong length, NaN/Inf in ``us`` or the applied rate, a step from the past,
  a step ahead of its stamps) are rejected and counted per reason.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from blade_model.feedback import KalmanEstimator

from .checks import FloatArray, check_vector
from .sequence import StepOrder, StepSequence

__all__ = ["EstimatorStream"]

_KEEP = 8  # commands kept below the newest applied one (bridging uses the nearest older)


class EstimatorStream:
    """The Kalman filter over the sensor stream (see the module docstring).

    Args:
        kf: the design's filter.
        delay_steps: the loop delay d of the design (the command applied over [m-1, m) is
            command m-1-d).
        sequence: the order check of the sensor topic, whose rejections count malformed
            steps too (None: only `update`, for steps the caller checked itself, as the
            direct-call loop does).

    Attributes:
        last_k: the newest sensor step filtered (None before the first).
        x: the newest estimate x̂_{k|k}.
        estimates: steps filtered.
    """

    def __init__(self, kf: KalmanEstimator, delay_steps: int,
                 sequence: StepSequence | None = None) -> None:
        self.kf = kf
        self.n_s, self.n_act = kf.C.shape[0], kf.Bd.shape[1]
        self.d = int(delay_steps)
        self.sequence = sequence
        self.known: dict[int, FloatArray] = {}  # command index -> the rate applied / sent
        self.zero = np.zeros(self.n_act)
        self.last_k: int | None = None
        self.x: FloatArray = kf.x
        self.estimates = 0

    @property
    def innovation_norm(self) -> float:
        """|ν_k| of the newest step filtered."""
        return self.kf.innovation_norm

    def note_command(self, j: int, rate: FloatArray) -> None:
        """Remember command ``j`` (the fused controller's own commands, for bridging)."""
        self.known[j] = rate

    def _command(self, j: int) -> FloatArray:
        got = self.known.get(j)
        if got is not None or j < 0:
            return self.zero if got is None else got
        older = [i for i in self.known if i < j]
        return self.known[max(older)] if older else self.zero

    def repeats(self, k: int) -> bool:
        """Whether step ``k`` is the step filtered last (the plant re-sends the step it waits
        for; the caller answers with the same estimate)."""
        return self.last_k is not None and k == self.last_k

    def accept(self, k: int, stamp: int, us: Any, applied: int, applied_rate: Any
               ) -> int | None:
        """Check sensor step ``k`` (stamped ``stamp`` ns) from the wire and filter it: its
        step, or None when it is rejected (counted). After a resynchronisation the filter
        restarts at k."""
        seq = self.sequence
        if seq is None:
            msg = "EstimatorStream.accept needs the sensor topic's StepSequence"
            raise TypeError(msg)
        values, reason, detail = check_vector(us, self.n_s, "us")
        if values is None:
            seq.rejections.reject(reason, f"{seq.topic} k={k}: {detail}")
            return None
        rate, reason, detail = check_vector(applied_rate, self.n_act, "applied_ua_dot")
        if rate is None:
            seq.rejections.reject(reason, f"{seq.topic} k={k}: {detail}")
            return None
        order = seq.check(k, stamp)
        if order is StepOrder.REJECTED:
            return None
        if order is StepOrder.RESYNC:
            self.kf.restart()
            self.known.clear()
            self.last_k = None
        self.update(k, values, int(applied), rate)
        return k

    def update(self, k: int, us: FloatArray, applied: int, rate: FloatArray) -> FloatArray:
        """Filter sensor step ``k`` (checked): bridge a gap, predict with ``rate`` (command
        ``applied``, -1: none), update with ``us``; the estimate x̂_{k|k}."""
        if applied >= 0:
            self.known[applied] = rate
        if self.last_k is not None:
            for m in range(self.last_k + 1, k):  # missing steps: predict only
                self.kf.step(None, self._command(m - 1 - self.d))
        self.x = self.kf.step(us, rate)
        self.last_k = k
        self.estimates += 1
        if len(self.known) > 4 * _KEEP:
            newest = max(self.known)
            for old in [i for i in self.known if i < newest - _KEEP]:
                del self.known[old]
        return self.x

    def counters(self) -> dict[str, Any]:
        """The filter's counters."""
        return {"estimates": self.estimates, "last_step": self.last_k,
                "predict_only": self.kf.predict_only, "restarts": self.kf.restarts,
                "innovation_norm": self.kf.innovation_norm}
