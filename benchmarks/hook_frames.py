"""Cost of the hook by check number and by frame: first / second / later checks of a shape, and a
moving grain given in world coordinates (a new shape at every pose) vs body frame + pose=.

    python benchmarks/hook_frames.py

Default resolution (128 elements, grid 24), 2 mm 10-vertex grains under two contacts; medians and
minima over 10 grains (10 poses). Wall-clock: on a shared 2-core machine read the ratios.
"""
import math
import time
import warnings

import numpy as np

import granbreak as gb


def grain(seed):
    r = np.random.default_rng(seed)
    th = np.linspace(0, 2 * np.pi, 10, endpoint=False) + r.uniform(0, 0.3, 10)
    return 1e-3 * np.column_stack([np.cos(th), np.sin(th)]) * r.uniform(0.8, 1, (10, 1))


def contacts(v):
    return [gb.Contact(v[k], -v[k] / np.linalg.norm(v[k])) for k in (0, 5)]


def timed(f):
    t0 = time.perf_counter()
    f()
    return 1e3 * (time.perf_counter() - t0)


def main():
    warnings.simplefilter("ignore", gb.GranbreakWarning)
    mat = gb.Material(nu=0.2, eps=1.0)
    gb.BreakageModel(mat).check(grain(99), contacts(grain(99)), eps=1e-3)          # compile the kernels
    print("| verdict | 1st check [ms] | 2nd | 3rd | 4th |  (median / min over 10 grains)")
    for name, eps in (("holds", 1e12), ("breaks", 1e-3)):
        model = gb.BreakageModel(mat)
        t = np.array([[timed(lambda: model.check(v, c, eps=eps)) for _ in range(4)]
                      for v, c in ((grain(s), contacts(grain(s))) for s in range(10))])
        print(f"| {name} | " + " | ".join(f"{np.median(x):.2f} / {x.min():.2f}" for x in t.T) + " |")
    model = gb.BreakageModel(mat)
    v, c = grain(1), contacts(grain(1))
    model.check(v, c, eps=1e12)
    model.check(v, c, eps=1e12)
    before = model.shapes.budget
    world, posed = [], []
    for k in range(10):
        a, x = 0.1 * k, np.array([0.01 * k, 0.002])
        R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        cw = [gb.Contact(np.asarray(q.point) @ R.T + x, np.asarray(q.force) @ R.T) for q in c]
        posed.append(timed(lambda: model.check(v, cw, eps=1e12, pose=(x, a))))
        world.append(timed(lambda: model.check(v @ R.T + x, cw, eps=1e12)))
    print(f"world-frame vertices, new pose each check: {np.median(world):.1f} ms (min {min(world):.1f}), "
          f"cache budget +{(model.shapes.budget - before) / 10 / 1e6:.1f} MB per pose")
    print(f"body-frame vertices + pose=:               {np.median(posed):.2f} ms (min {min(posed):.2f})")


if __name__ == "__main__":
    main()
