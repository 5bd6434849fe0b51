"""Where node 6's internal forces come from: RMS ratios and spectra.

The paper's Fig. 10 shows the closed loop lowering the RMS of node 6's |F| and |M| about 3x
or more against the open loop over 1 s at ζs = 0. This script prints, for designs keeping
13 modes (the paper's) and more, over several seeds:

1. the open/closed RMS ratios of |F| and |M| at node 6 (``run_direct``: the same classes and
   numbers as the in-process nodes, bit for bit) on the full-order plant, with the design's
   spillover on it (worst damping ratio, spectral radius of the discrete closed loop), and on
   the reduced plant (the design's own modes: ``plant:=reduced``, the design model as plant);
2. for seed 1, the share of each component's open-loop power per frequency band, open and
   closed (closed as a share of the open-loop total), and the plant modes above the loop's
   Nyquist frequency with the frequency they alias to at the loop rate.

    python bench/bench_node6.py [--modes 13,20,24] [--seeds 5]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from blade_loop.direct import run_direct
from blade_model.blade import load_blade
from blade_model.control import DesignParameters, design, spillover
from blade_model.modal import compute_modes
from blade_model.noise import NoiseSpec
from blade_model.plant import build_plant

#: the plant node's default noise (blade_sim_node parameters)
NOISE = NoiseSpec(0.01, None, None, (1, 2, 3), 10.0, 1e-3)
BANDS_HZ = ((0, 40), (40, 70), (70, 150), (150, 200), (200, 300), (300, 400), (400, 501))
COMPONENTS = ("F1", "F2", "F3", "M1", "M2", "M3")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--modes", default="13,20,24", help="design mode counts (comma list)")
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    plant = build_plant(load_blade("atr"))
    steps, seeds = 1000, range(1, args.seeds + 1)
    print(f"1. node-6 RMS ratio open/closed, 1 s, zeta_s = 0, noise {NOISE}")
    spectra = {}
    for n_modes in (int(m) for m in args.modes.split(",")):
        des = design(plant, DesignParameters(structural_damping=0.0, modes=n_modes))
        sp = spillover(des, plant)
        for kind in ("linear", "reduced"):
            ratios = []
            for seed in seeds:
                o = run_direct(plant, des, steps, seed, open_loop=True, noise=NOISE,
                               plant_kind=kind)
                c = run_direct(plant, des, steps, seed, noise=NOISE, plant_kind=kind)
                ro, rc = o.rms_node(), c.rms_node()
                ratios.append([float(np.linalg.norm(ro[k]) / np.linalg.norm(rc[k]))
                               for k in ("F", "M")])
                if seed == 1 and kind == "linear":
                    spectra[n_modes] = (o.node_states[:, 0, :6], c.node_states[:, 0, :6])
            r = np.asarray(ratios)
            tail = (f"   spillover worst zeta {sp.worst_damping_ratio:.2e} at "
                    f"{sp.worst_damping_frequency_hz:.1f} Hz, spectral radius "
                    f"{sp.spectral_radius:.6f}"
                    if kind == "linear" else "")
            label = "full-order plant" if kind == "linear" else "reduced plant"
            print(f"  {n_modes:>2} modes, {label:<16}: |F| "
                  + " ".join(f"{v:.2f}" for v in r[:, 0]) + f" (min {r[:, 0].min():.2f})   |M| "
                  + " ".join(f"{v:.2f}" for v in r[:, 1]) + f" (min {r[:, 1].min():.2f})"
                  + tail)
    f = np.fft.rfftfreq(steps, 1e-3)
    print("\n2. share of the open-loop power per band (Hz), seed 1: open / closed")
    for n_modes, (xo, xc) in spectra.items():
        print(f"  {n_modes} modes")
        for j, name in enumerate(COMPONENTS):
            po, pc = np.abs(np.fft.rfft(xo[:, j])) ** 2, np.abs(np.fft.rfft(xc[:, j])) ** 2
            cells = []
            for lo, hi in BANDS_HZ:
                band = (f >= lo) & (f < hi)
                cells.append(f"{lo}-{hi}: {po[band].sum() / po.sum():.3f}/"
                             f"{pc[band].sum() / po.sum():.3f}")
            print(f"    {name} (RMS {xo[:, j].std():.3g} -> {xc[:, j].std():.3g}): "
                  + "  ".join(cells))
    modes = compute_modes(plant.linear, 30)
    nyq = 500.0
    print(f"\n   plant modes above the {nyq:g} Hz Nyquist frequency (first 30 modes) and their "
          "alias at 1 kHz:")
    for cls, fhz, z in zip(modes.classes, modes.frequency_hz, modes.damping_ratio, strict=True):
        if nyq < fhz < 1500:
            alias = abs(fhz - 1000.0 * round(fhz / 1000.0))
            print(f"    {cls:<6} {fhz:7.1f} Hz -> {alias:6.1f} Hz (uncorrected zeta {z:.1e})")


if __name__ == "__main__":
    main()
