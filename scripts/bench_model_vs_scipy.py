#!/usr/bin/env python3
"""scipy's RK45 on a 116-state system of the model's own size and stiffness, for the ratio
`cargo bench --bench simulate` prints beside the model's time.

The bench writes the system: the model's Jacobian A (116 x 116, by central differences of
its right-hand side at a state on the arc of the bench's run) and b = f(x0), so
dx/dt = b + A (x - x0) has the model's eigenvalues (its fastest modes set every explicit
solver's step) and starts where the model was. scipy integrates it over the same 120 s with
the model's tolerances (rtol, one atol per state) and 50 Hz outputs. Its right-hand side is
one numpy matrix-vector product (`numpy`, the cheapest a Python model of this size could
be), or the same product as a Python loop over A's non-zero entries (`loops`, what a model
written as plain Python loops costs at the least: one multiply-add per coupling, where the
model's own right-hand side does ten thousand floating-point operations). Either ratio is a
lower bound on what a Python port of the model would show.

usage: bench_model_vs_scipy.py SYSTEM.json REPEATS [numpy|loops]  -> prints one JSON line:
  {"seconds": median integration time, "runs": [...], "nfev": ..., "nonzeros": ...}
"""
import json
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp


def main():
    spec = json.load(open(sys.argv[1]))
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    a = np.array(spec["a"], dtype=float)
    b = np.array(spec["b"], dtype=float)
    x0 = np.array(spec["x0"], dtype=float)
    atol = np.array(spec["atol"], dtype=float)
    t_end, rate = float(spec["t_end_s"]), float(spec["rate_hz"])
    c = b - a @ x0
    mode = sys.argv[3] if len(sys.argv) > 3 else "numpy"
    rows, cols = np.nonzero(a)
    entries = list(zip(rows.tolist(), cols.tolist(), a[rows, cols].tolist()))
    c_list = c.tolist()

    def f_numpy(t, x):
        return a @ x + c

    def f_loops(t, x):
        out = list(c_list)
        xs = x.tolist()
        for i, j, v in entries:
            out[i] += v * xs[j]
        return np.array(out)

    f = {"numpy": f_numpy, "loops": f_loops}[mode]

    t_eval = np.arange(0.0, t_end + 0.5 / rate, 1.0 / rate)
    runs, sol = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        sol = solve_ivp(f, (0.0, t_end), x0, method="RK45", rtol=spec["rtol"], atol=atol,
                        t_eval=t_eval)
        runs.append(time.perf_counter() - t0)
        if not sol.success:
            sys.exit(f"scipy: {sol.message}")
    print(json.dumps({"mode": mode, "seconds": sorted(runs)[len(runs) // 2], "runs": runs,
                      "nfev": int(sol.nfev), "nonzeros": len(entries),
                      "max_abs_state": float(np.abs(sol.y).max())}))


if __name__ == "__main__":
    main()
