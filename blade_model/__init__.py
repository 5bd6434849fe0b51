"""Physics core: Hodges' intrinsic beam equations for a moving, actively strained blade.

Pure numerics (numpy/scipy), no I/O beyond reading a blade file. Every equation of the
paper (Traugott, Patil & Holzapfel, *Nonlinear dynamics and control of integrally actuated
helicopter blades*) lives in one function whose docstring carries the equation number.
"""

from __future__ import annotations

from .provenance import version as _version

__version__ = _version()
