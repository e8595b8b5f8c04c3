#!/usr/bin/env python3
"""Peer vectors for the ISO/TS 18571 rating: signal pairs rated by the TU Graz PyPI package
`objective-rating-metrics` (pip install objective-rating-metrics==1.3), written as JSON that
`compare/tests/iso18571_peer.rs` checks our implementation against.

    python3 scripts/peer_iso18571.py > compare/tests/data/peers/iso18571.json
"""
import json
import numpy as np
from objective_rating_metrics.rating import ISO18571


def pairs():
    rng = np.random.default_rng(18571)
    t = np.arange(600) * 1e-4
    w = 2 * np.pi * 25
    yield "sine_delayed_scaled", np.sin(w * t), 0.9 * np.sin(w * (t - 0.0012))
    yield "sine_leading", np.sin(w * t) + 0.2, np.sin(w * (t + 0.002)) + 0.2
    d = np.exp(-40 * t) * np.sin(2 * w * t)
    yield "damped_noisy", d, d + 0.05 * rng.standard_normal(t.size)
    ramp = 10.0 - 2.5 * np.clip((t - 0.01) / 0.03, 0, 1)
    yield "gap_transition_offset", ramp, ramp + 0.3 + 0.02 * rng.standard_normal(t.size)
    step = 1.0 - np.exp(-np.clip(t - 0.005, 0, None) / 0.004)
    slow = 1.0 - np.exp(-np.clip(t - 0.005, 0, None) / 0.009)
    yield "step_slower", step, slow
    yield "poor", np.sin(w * t), 0.3 * np.cos(3 * w * t) - 0.5
    u = np.arange(150) * 1e-4
    yield "short_triangle", np.abs((u * 1e4 % 50) - 25.0), np.abs(((u * 1e4 + 3) % 50) - 25.0) * 1.1


out = []
for name, ref, cmp in pairs():
    tt = np.arange(ref.size) * 1e-4
    iso = ISO18571(np.column_stack([tt, ref]), np.column_stack([tt, cmp]))
    out.append({
        "name": name,
        "reference": ref.tolist(),
        "comparison": cmp.tolist(),
        "corridor": iso.corridor_rating(-1),
        "phase": iso.phase_rating(-1),
        "magnitude": iso.magnitude_rating(-1),
        "slope": iso.slope_rating(-1),
        "overall": iso.overall_rating(-1),
        "shift_samples_abs": int(iso._n_eps),
    })
print(json.dumps({"tool": "objective-rating-metrics 1.3 (TU Graz, PyPI)", "pairs": out}))
