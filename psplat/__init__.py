"""psplat: end-to-end panoptic Gaussian splatting (PanopticSplatting, Xie et al.).

Importing psplat never touches CUDA; the gsplat backend is imported lazily.
"""

import os

# torch's OpenMP workers (libgomp) spin ~3 ms after every parallel op by default.  The
# compiled kernels run on numba's own thread pool, so a spinning torch worker takes half of
# a 2-core CPU from them, and on a loaded machine spinning threads wait for descheduled ones
# (the 2-thread training step measured 3.4 s instead of 0.16 s).  Passive workers sleep at
# once.  Read by libgomp when torch loads, so only effective when psplat is imported first
# (train.py does); an explicit OMP_WAIT_POLICY or GOMP_SPINCOUNT wins.  docs/performance.md
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
