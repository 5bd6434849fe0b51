"""The `blade` command line: one entry point, one subcommand per job."""

import os

# One BLAS thread: the core's matrices are small (144 x 144 for the ATR), and OpenBLAS'
# threads on these 2-core machines make them 2-5x slower (bench/bench_core.py prints the
# ratio side by side). Set before numpy is imported; an explicit user setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
