"""The local error estimate (BE, Milne's device as in timeint.py) of every step of a finished run,
computed afterwards from its phi frames in fields.h5 -- also for runs whose dt came from Newton
counts, which estimate nothing while they run.  Usage:

    ./run.sh exec python results/speed/implied_error.py RUN_DIR [RUN_DIR ...]

Prints per run: steps, the estimate's median / 90th percentile / max and their sum.
"""
import sys

import h5py
import numpy as np

from dolfinx_pearl import timeint


def frames(run_dir):
    with h5py.File(f"{run_dir}/fields.h5", "r") as f:
        group = f["Function/phi"]
        keyed = sorted((float(k.replace("_", ".")), k) for k in group)
        return [(t, np.asarray(group[k]).ravel()) for t, k in keyed]


def estimates(run_dir):
    """(t, dt, estimate) of every step with two earlier frames."""
    fr = frames(run_dir)
    out = []
    for (t2, p2), (t1, p1), (t0, p0) in zip(fr, fr[1:], fr[2:]):
        h, h1 = t0 - t1, t1 - t2
        predicted = sum(w * p for w, p in zip(timeint.predictor_weights([h, h1]), (p1, p2)))
        out.append((t0, h, timeint.milne_constant("be", (h, h1)) * float(np.max(np.abs(p0 - predicted)))))
    return out


def main():
    for run_dir in sys.argv[1:]:
        e = np.array([x[2] for x in estimates(run_dir)])
        print(f"{run_dir}: {len(e)} steps, estimate median {np.median(e):.3g}, p90 {np.percentile(e, 90):.3g}, "
              f"max {e.max():.3g}, sum {e.sum():.3g}")


if __name__ == "__main__":
    main()
