"""Closed sets of names shared by the core, the nodes and the CLI. Importing this module loads
nothing else, so argument parsers can offer the choices without importing the numerics."""

from __future__ import annotations

__all__ = ["DIRECTIONS", "PLANT_KINDS", "TOPOLOGIES"]

#: Components of an element load w, in the order of its 6-vector (force f, moment m; b frame).
DIRECTIONS = ("f1", "f2", "f3", "m1", "m2", "m3")

#: The sim loop's plants: the full-order linear model (exact ZOH), the design's modes only
#: (the design model as the plant), the nonlinear intrinsic equations (generalized-α).
PLANT_KINDS = ("linear", "reduced", "nonlinear")

#: The loop's node sets: ``three-node``, plant, estimator and LQR nodes (the set our user
#: designed); ``fused``, the plant and the fused controller (the LQR node running the
#: estimator's stream by a direct call, ``topology:=fused``).
TOPOLOGIES = ("three-node", "fused")
