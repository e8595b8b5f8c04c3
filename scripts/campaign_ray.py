#!/usr/bin/env python3
"""A campaign on a Ray cluster: one Ray task per log, each running `guidance validate`, then
`guidance campaign --reduce` on the folder they filled.

    python3 scripts/campaign_ray.py LOG|FOLDER... --out DIR [--guidance PATH] [--cpus-per-task N]
        [--address ADDR] [-- VALIDATE FLAGS...]

The jobs are the ones `guidance campaign --plan` prints (so each run folder is what
`guidance campaign` would write, and `--reduce` gives the same tables); every log is validated
(the driver does not skip unchanged runs: `guidance campaign` does). DIR must be on a
filesystem every Ray worker sees, and `--guidance` a binary every worker can run (default:
`guidance` on the PATH). Without `--address` Ray starts on this machine. Exit: a task's error
code (64-74) if one failed so, else the reduce's (0 pass, 1 a run failed, 2 a drift).
Needs `pip install ray` (tested with ray 2.60.0: scripts/test_campaign_ray.sh).
"""

import argparse
import json
import subprocess
import sys


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("logs", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--guidance", default="guidance")
    ap.add_argument("--cpus-per-task", type=float, default=1.0)
    ap.add_argument("--address", default=None)
    argv = sys.argv[1:]
    extra = []
    if "--" in argv:
        k = argv.index("--")
        argv, extra = argv[:k], argv[k + 1 :]
    a = ap.parse_args(argv)

    plan = subprocess.run(
        [a.guidance, "campaign", *a.logs, "--out", a.out, "--plan", *extra],
        capture_output=True,
        text=True,
    )
    if plan.returncode != 0:
        sys.stderr.write(plan.stderr)
        return plan.returncode
    jobs = [json.loads(line) for line in plan.stdout.splitlines() if line.strip()]

    import ray

    ray.init(address=a.address, include_dashboard=False, log_to_driver=False)

    @ray.remote(num_cpus=a.cpus_per_task)
    def validate(command):
        r = subprocess.run(command, capture_output=True, text=True)
        return r.returncode, r.stderr[-2000:]

    futures = []
    for j in jobs:
        command = [a.guidance, *j["command"][1:]]
        futures.append((j, validate.remote(command)))
    worst = 0
    for j, f in futures:
        code, err = ray.get(f)
        print(f"{j['out']}: validate exit {code}", file=sys.stderr)
        if code not in (0, 1):
            sys.stderr.write(err)
            worst = worst or code
    ray.shutdown()

    reduce = subprocess.run([a.guidance, "campaign", "--reduce", a.out, *extra_reduce(extra)])
    return worst or reduce.returncode


def extra_reduce(extra):
    """The flags --reduce reads: the thresholds file (the drift rule)."""
    out = []
    for k, v in enumerate(extra):
        if v == "--thresholds" and k + 1 < len(extra):
            out += [v, extra[k + 1]]
        elif v.startswith("--thresholds="):
            out.append(v)
    return out


if __name__ == "__main__":
    sys.exit(main())
