"""psplat: end-to-end panoptic Gaussian splatting (PanopticSplatting, Xie et al.).

Importing psplat never touches CUDA; the gsplat backend is imported lazily.
"""

import os


def _openmp_wait_policy() -> None:
    """How long torch's idle OpenMP workers (libgomp) spin before sleeping, chosen once.

    libgomp's default spins ~3 ms after every parallel op.  On a busy machine that is
    ruinous: a spinning thread burns the timeslice its descheduled partner needs (2-thread
    training step 3.4 s instead of 0.15 s with the workers passive, docs/performance.md), so
    there they sleep at once (OMP_WAIT_POLICY=PASSIVE).  On an idle one waking a sleeping
    worker for each op costs more than it saves (step 180 vs 140 ms), so a short spin
    (GOMP_SPINCOUNT=30000, ~0.3 ms) keeps back-to-back ops fast and frees the core for the
    compiled kernels' own threads soon after.  Read by libgomp when torch loads, so this
    only acts when psplat is imported first (train.py does); an explicit OMP_WAIT_POLICY
    or GOMP_SPINCOUNT is left alone.
    """
    if "OMP_WAIT_POLICY" in os.environ or "GOMP_SPINCOUNT" in os.environ:
        return
    try:
        busy = os.getloadavg()[0] >= 0.75 * (os.cpu_count() or 1)
    except (OSError, AttributeError):  # no load average here (Windows has no getloadavg)
        busy = False
    if busy:
        os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
    else:
        os.environ["GOMP_SPINCOUNT"] = "30000"


_openmp_wait_policy()

__version__ = "0.1.0"
