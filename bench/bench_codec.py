"""Per-message CPU of the loop's wire codecs, side by side in one run (medians of alternating
repetitions): rclpy's message objects + (de)serialization against the project's flat codec
(`blade_ros.cdr.flat_encoder` / `flat_decoder`, what the nodes use), for the three messages
of the loop's critical path at the ATR default sizes (24 sensors, 24 actuators, a 216-state
estimate).

    python bench/bench_codec.py [--reps 5] [--n 5000]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def _time(fn: Callable[[], Any], n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def main() -> int:
    from rclpy.serialization import deserialize_message, serialize_message

    from blade_node_base.wire import f64
    from blade_ros import topics
    from blade_ros.cdr import flat_decoder, flat_encoder
    from blade_ros.msgdefs import full_definition

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--n", type=int, default=5000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    digest = "ab" * 32
    header = {"stamp": {"sec": 3, "nanosec": 500}, "frame_id": ""}
    cases = [
        (topics.SENSOR_VOLTAGES, {"us": rng.normal(size=24), "applied_k": 7,
                                  "applied_ua_dot": rng.normal(size=24)}),
        (topics.MODAL_ESTIMATE, {"x_hat": rng.normal(size=216), "innovation_norm": 0.5,
                                 "covariance_trace": 2.0}),
        (topics.ACTUATOR_COMMAND, {"ua_dot": rng.normal(size=24), "ua": rng.normal(size=24)}),
    ]
    print(f"µs per message, medians of {args.reps} alternating repetitions of {args.n}")
    print(f"{'message':<18} {'rclpy build+ser':>15} {'flat enc':>9} {'rclpy deser':>11} "
          f"{'flat dec':>9}")
    for spec, fields in cases:
        cls = topics.message_class(spec.type_name)
        definition = full_definition(spec.type_name)
        enc, dec = flat_encoder(definition), flat_decoder(definition)
        assert enc is not None
        assert dec is not None
        msg = {"header": header, "k": 41, **fields, "design": digest}

        def build(cls: Any = cls, fields: dict[str, Any] = fields) -> bytes:
            m = cls()
            m.header.stamp.sec, m.header.stamp.nanosec, m.k, m.design = 3, 500, 41, digest
            for name, value in fields.items():
                setattr(m, name, f64(value) if isinstance(value, np.ndarray) else value)
            return serialize_message(m)

        data = enc(msg)
        runs: dict[str, list[float]] = {}
        for _ in range(args.reps):
            for name, fn in (("build", build), ("enc", lambda m=msg, e=enc: e(m)),
                             ("deser", lambda c=cls, d=data: deserialize_message(d, c)),
                             ("dec", lambda d=data, f=dec: f(d))):
                runs.setdefault(name, []).append(_time(fn, args.n))
        med = {k: statistics.median(v) for k, v in runs.items()}
        print(f"{spec.name:<18} {med['build']:>15.1f} {med['enc']:>9.1f} {med['deser']:>11.1f} "
              f"{med['dec']:>9.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
